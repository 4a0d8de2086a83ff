"""When a run evaluates and writes ``last.pt`` (:class:`Schedule`), and how many frames its
collector gathers (:func:`collector_frames`)."""

import logging
import time

from omegaconf import DictConfig

logger = logging.getLogger(__name__)


def collector_frames(total_frames: int, frames: int, frames_per_batch: int) -> int:
    """The frames a collector gathers to take a run from ``frames`` to ``total_frames``: the
    frames left, rounded up to whole batches of ``frames_per_batch`` (a collector only hands
    out whole batches); the rounding is logged."""
    left = max(total_frames - frames, 0)
    whole = -(-left // frames_per_batch) * frames_per_batch
    if whole != left:
        logger.info(
            "total_frames=%d is not a whole number of %d-frame batches: the run collects %d "
            "batches and ends at %d frames",
            total_frames,
            frames_per_batch,
            whole // frames_per_batch,
            frames + whole,
        )
    return whole


class Schedule:
    """When the next held-out evaluation and ``last.pt`` are due: every ``eval.interval_frames``
    frames, and every ``checkpoint.interval_frames`` frames or ``checkpoint.interval_minutes``
    of wall time, whichever comes first."""

    def __init__(self, cfg: DictConfig, frames: int) -> None:
        self.eval_interval = cfg.eval.interval_frames
        self.checkpoint_interval = cfg.checkpoint.interval_frames
        self.checkpoint_minutes = cfg.checkpoint.interval_minutes
        self.next_eval = self._next(frames, self.eval_interval)
        self.next_checkpoint = self._next(frames, self.checkpoint_interval)
        self.last_save = time.perf_counter()

    @staticmethod
    def _next(frames: int, interval: int) -> int:
        return (frames // interval + 1) * interval

    def evaluation_due(self, frames: int) -> bool:
        """Whether to evaluate at ``frames`` (then the next one is scheduled)."""
        if frames < self.next_eval:
            return False
        self.next_eval += self.eval_interval
        return True

    def final_evaluation_due(self, frames: int) -> bool:
        """Whether the run ends at ``frames`` past its last evaluation."""
        return self.next_eval - self.eval_interval < frames

    def checkpoint_due(self, frames: int) -> bool:
        """Whether to write ``last.pt`` at ``frames`` (then the next one is scheduled)."""
        minutes = (time.perf_counter() - self.last_save) / 60
        if frames < self.next_checkpoint and minutes < self.checkpoint_minutes:
            return False
        self.last_save = time.perf_counter()
        self.next_checkpoint = self._next(frames, self.checkpoint_interval)
        return True
