"""How many CPU threads a training run uses: the cores that other jobs leave free.

Torch's default is one OpenMP thread per core. Every parallel operation then ends
in a barrier that waits for all of its threads, and the waiting threads spin; on
a machine whose cores are busy with other jobs one of them is usually
descheduled, so each of the thousands of small operations of a training step
waits for the scheduler to come back to it, while the spinning burns the CPU
time the other jobs need. On a 2-core box with two other jobs that made a
``fast`` step 2.7× slower than one thread, while on the idle box two threads are
1.7× faster than one (``benchmarks/results/scale.md``, ``bench_threads.py``).
So the default counts the cores that are not busy, at the start and again every
:data:`CHECK_S` seconds of the run (:class:`ThreadGovernor`), and never uses
more threads than cores are free.
"""

from __future__ import annotations

import os
import time

import torch

SAMPLE_S = 0.25
"""Seconds over which the CPU's busy share is sampled at the start (``/proc/stat``)."""
CHECK_S = 10.0
"""Seconds of training between two re-counts of the free cores."""


def available_cores() -> int:
    """Cores this process may run on (its affinity mask; ``os.cpu_count()`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _cpu_times() -> tuple[float, float] | None:
    """(busy, total) jiffies of all CPUs from ``/proc/stat``; None where it is absent."""
    try:
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle + iowait
    total = sum(fields[:8])  # without guest times, already counted in user
    return total - idle, total


def busy_cores(sample_s: float = SAMPLE_S) -> float:
    """How many cores other processes keep busy now, in cores.

    The busy share of all CPUs over ``sample_s`` seconds, while this process
    sleeps (so it does not count itself). Where ``/proc/stat`` is missing, the
    1-minute load average (which lags: it still counts a job that ended a minute
    ago, which is why it is not used where the sample is possible).
    """
    a = _cpu_times()
    if a is not None:
        time.sleep(sample_s)
        b = _cpu_times()
        if b is not None and b[1] > a[1]:
            return (b[0] - a[0]) / (b[1] - a[1]) * (os.cpu_count() or 1)
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


def auto_threads(cores: int | None = None, busy: float | None = None) -> int:
    """The default thread count: the free cores, at least 1.

    Args:
        cores: cores available to this process (default :func:`available_cores`).
        busy: cores busy with other work (default :func:`busy_cores`).

    Returns:
        ``clamp(round(cores - busy), 1, cores)``.
    """
    cores = available_cores() if cores is None else int(cores)
    busy = busy_cores() if busy is None else float(busy)
    return int(min(cores, max(1, round(cores - busy))))


def set_cpu_threads(requested: int | None) -> int:
    """Set torch's intra-op CPU threads for a run and return the count in use.

    Args:
        requested: a thread count (≥ 1), or None for the default policy: the
            count of ``OMP_NUM_THREADS`` when that is set (the user's or a job
            scheduler's choice, e.g. Ray sets it to a task's ``num_cpus``), else
            :func:`auto_threads`.
    """
    if requested is None:
        if os.environ.get("OMP_NUM_THREADS", "").strip():
            return torch.get_num_threads()
        requested = auto_threads()
    requested = int(requested)
    if requested < 1:
        from tpmvs.errors import InputError

        raise InputError("cpu_threads", f"must be at least 1 (or None), got {requested}")
    if torch.get_num_threads() != requested:
        torch.set_num_threads(requested)
    return requested


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


class ThreadGovernor:
    """Follows the free cores during a run (the default, ``cpu_threads=None``).

    :meth:`update` is called after every step; every ``check_s`` seconds it
    counts the cores other processes used since the last check (all CPUs' busy
    time minus this process's own CPU time) and sets torch's threads to the
    cores left, at least 1. Returns the new count when it changed, else None.
    """

    def __init__(self, check_s: float = CHECK_S, cores: int | None = None) -> None:
        self.check_s = check_s
        self.cores = available_cores() if cores is None else cores
        self.tick = float(os.sysconf("SC_CLK_TCK")) if hasattr(os, "sysconf") else 100.0
        self._last = self._probe()

    def _probe(self) -> tuple[float, float | None, float]:
        t = _cpu_times()
        return time.monotonic(), None if t is None else t[0], _own_cpu_s()

    def others_busy(self) -> float | None:
        """Cores used by other processes since the last probe (None: unknown)."""
        (t0, b0, c0), (t1, b1, c1) = self._last, self._probe()
        self._last = (t1, b1, c1)
        if b0 is None or b1 is None or t1 <= t0:
            return None
        return max(0.0, ((b1 - b0) / self.tick - (c1 - c0)) / (t1 - t0))

    def update(self) -> int | None:
        if time.monotonic() - self._last[0] < self.check_s:
            return None
        busy = self.others_busy()
        if busy is None:
            return None
        n = auto_threads(self.cores, busy)
        if n == torch.get_num_threads():
            return None
        torch.set_num_threads(n)
        return n


def governor_for(requested: int | None) -> ThreadGovernor | None:
    """A :class:`ThreadGovernor` when the thread count is the default policy's to
    choose (``requested`` None and no ``OMP_NUM_THREADS``), else None."""
    if requested is not None or os.environ.get("OMP_NUM_THREADS", "").strip():
        return None
    return ThreadGovernor()
