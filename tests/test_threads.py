"""The entry points' thread setting: sets torch's threads, logs them, warns on a busy machine."""

import logging

import pytest
import torch

from explore import threads


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize(("load", "warned"), [(0.0, False), (8.0, True)])
def test_use_threads_sets_torch_and_warns_only_when_other_work_holds_the_cores(
    monkeypatch, caplog, restore_threads, load, warned
):
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(threads, "load_average", lambda: load)
    with caplog.at_level(logging.INFO, logger=threads.__name__):
        threads.use_threads(2)
    assert torch.get_num_threads() == 2
    assert any("torch threads 2" in r.getMessage() for r in caplog.records)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert bool(warnings) == warned
    if warned:
        assert "load average is 8.0 on 2 cores" in warnings[0].getMessage()


def test_one_thread_is_never_warned_about(monkeypatch, caplog, restore_threads):
    monkeypatch.setattr(threads, "load_average", lambda: 99.0)
    with caplog.at_level(logging.INFO, logger=threads.__name__):
        threads.use_threads(1)
    assert torch.get_num_threads() == 1
    assert not [r for r in caplog.records if r.levelno == logging.WARNING]
