"""The trainer's CPU thread policy (``tpmvs.recon.threads``): free cores, at least one."""

from __future__ import annotations

import os

import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.recon import threads


@pytest.mark.parametrize(
    ("cores", "busy", "want"),
    [(2, 0.0, 2), (2, 0.4, 2), (2, 0.6, 1), (2, 2.0, 1), (2, 5.0, 1), (8, 3.2, 5), (1, 0.0, 1)],
)
def test_auto_threads_is_the_free_cores_rounded_at_least_one(cores, busy, want):
    assert threads.auto_threads(cores=cores, busy=busy) == want


def test_busy_cores_is_the_sampled_share_not_the_lagging_load(monkeypatch):
    samples = iter([(100.0, 400.0), (160.0, 480.0)])  # 60 of 80 jiffies busy: 75 %
    monkeypatch.setattr(threads, "_cpu_times", lambda: next(samples))
    monkeypatch.setattr(os, "getloadavg", lambda: (1.7, 0.0, 0.0))  # a job that just ended
    assert threads.busy_cores(sample_s=0.0) == pytest.approx(0.75 * os.cpu_count())
    monkeypatch.setattr(threads, "_cpu_times", lambda: None)  # no /proc/stat: the load
    assert threads.busy_cores(sample_s=0.0) == pytest.approx(1.7)


def test_governor_follows_the_cores_other_processes_use(monkeypatch):
    clock = iter([0.0, 20.0, 20.0, 40.0, 40.0])  # init; then (check, probe) per update
    stat = iter([0.0, 3000.0, 3000.0 + 800.0])  # all CPUs' busy jiffies (100 per s)
    own = iter([0.0, 10.0, 18.0])  # this process's CPU seconds
    monkeypatch.setattr(threads.time, "monotonic", lambda: next(clock))
    monkeypatch.setattr(threads, "_cpu_times", lambda: (next(stat), 0.0))
    monkeypatch.setattr(threads, "_own_cpu_s", lambda: next(own))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        gov = threads.ThreadGovernor(check_s=10.0, cores=2)
        gov.tick = 100.0
        # 0-20 s: 30 CPU s in all, 10 ours -> others 1.0 core -> 1 thread
        assert gov.update() == 1 and torch.get_num_threads() == 1
        # 20-40 s: 8 CPU s in all, all ours (our one thread + system) -> others 0 -> 2
        assert gov.update() == 2 and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert threads.governor_for(3) is None
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert threads.governor_for(None) is None


def test_proc_stat_times_are_monotonic():
    a = threads._cpu_times()
    if a is None:
        pytest.skip("no /proc/stat on this platform")
    b = threads._cpu_times()
    assert 0 <= a[0] <= a[1] and b[0] >= a[0] and b[1] >= a[1]


def test_set_cpu_threads(monkeypatch):
    before = torch.get_num_threads()
    try:
        assert threads.set_cpu_threads(1) == 1 and torch.get_num_threads() == 1
        monkeypatch.setenv("OMP_NUM_THREADS", "3")  # a scheduler's choice is kept
        assert threads.set_cpu_threads(None) == torch.get_num_threads() == 1
        monkeypatch.delenv("OMP_NUM_THREADS")
        monkeypatch.setattr(threads, "auto_threads", lambda: 2)
        assert threads.set_cpu_threads(None) == torch.get_num_threads() == 2
        with pytest.raises(InputError, match="cpu_threads"):
            threads.set_cpu_threads(0)
    finally:
        torch.set_num_threads(before)
