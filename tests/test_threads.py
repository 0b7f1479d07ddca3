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


def test_busy_cores_is_the_larger_of_load_and_sampled_share(monkeypatch):
    samples = iter([(100.0, 400.0), (160.0, 480.0)])  # 60 of 80 jiffies busy: 75 %
    monkeypatch.setattr(threads, "_cpu_times", lambda: next(samples))
    monkeypatch.setattr(os, "getloadavg", lambda: (0.5, 0.0, 0.0))
    n = os.cpu_count()
    assert threads.busy_cores(sample_s=0.0) == pytest.approx(max(0.5, 0.75 * n))
    samples = iter([(100.0, 400.0), (100.0, 480.0)])  # idle now, busy a minute ago
    monkeypatch.setattr(os, "getloadavg", lambda: (1.7, 0.0, 0.0))
    assert threads.busy_cores(sample_s=0.0) == pytest.approx(1.7)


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
