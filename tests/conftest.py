"""Shared test helpers."""

from __future__ import annotations

import pytest


@pytest.fixture
def interrupt_training(monkeypatch):
    """``interrupt_training(step)``: from now on ``Run.train_step`` raises
    ``KeyboardInterrupt`` (a Ctrl-C) when a run reaches ``step``; returns a function
    that puts the real ``train_step`` back."""
    import tpmvs.recon.trainer as T

    real = T.Run.train_step

    def at(step: int):
        def interrupted(self):
            if self.step == step:
                raise KeyboardInterrupt
            return real(self)

        monkeypatch.setattr(T.Run, "train_step", interrupted)
        return lambda: monkeypatch.setattr(T.Run, "train_step", real)

    return at
