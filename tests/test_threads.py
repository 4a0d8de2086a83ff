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


@pytest.mark.parametrize(
    ("load", "own", "warned"),
    [
        (0.9, 0.1, False),  # a quiet 2-core machine: what a job that just ended leaves
        (1.6, 0.8, False),  # our own start-up is most of the load
        (2.5, 0.3, True),  # another process busy on both cores
        (1.2, 0.1, True),  # one on a core a second thread would use
    ],
)
def test_two_threads_on_two_cores_are_warned_about_only_beside_other_work(load, own, warned):
    message = threads.busy_warning(2, cores=2, load=load, own=own)
    assert (message is not None) == warned
    if warned:
        assert f"load average is {load:.1f} on 2 cores" in message and "threads=1" in message


def test_free_cores_absorb_other_work():
    assert threads.busy_warning(2, cores=8, load=5.5, own=0.0) is None
    assert "threads=1" in threads.busy_warning(4, cores=8, load=7.2, own=0.0)


def test_one_thread_or_no_load_average_is_never_warned_about():
    assert threads.busy_warning(1, cores=2, load=99.0, own=0.0) is None
    assert threads.busy_warning(2, cores=2, load=None, own=0.0) is None


@pytest.mark.parametrize(("load", "warned"), [(0.0, False), (8.0, True)])
def test_use_threads_sets_torch_and_logs_the_warning(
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
