"""How many CPU threads a training run uses: the cores that other jobs leave free.

Torch's default is one OpenMP thread per core. Every parallel operation then ends
in a barrier that waits for all of its threads; on a machine whose cores are busy
with other jobs one of them is usually descheduled, so each of the thousands of
small operations of a training step waits for the scheduler to come back to it.
On a 2-core box running two other jobs that made a step ~7× slower than with one
thread (measurements: ``benchmarks/results/scale.md``, ``benchmarks/bench_threads.py``).
So the default counts the cores that are not busy, and never uses more threads
than cores are free.
"""

from __future__ import annotations

import os
import time

import torch

SAMPLE_S = 0.2
"""Seconds over which the CPU's busy share is sampled (``/proc/stat``)."""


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
    """How many cores other processes keep busy now, in cores (0 when unknown).

    The larger of the 1-minute load average (slow to follow a new job) and the
    busy share of all CPUs over ``sample_s`` seconds (this process sleeps
    meanwhile, so it does not count itself).
    """
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = 0.0
    a = _cpu_times()
    if a is None:
        return load
    time.sleep(sample_s)
    b = _cpu_times()
    if b is None or b[1] <= a[1]:
        return load
    share = (b[0] - a[0]) / (b[1] - a[1])
    return max(load, share * (os.cpu_count() or 1))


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
