"""What a run shows while it trains (the :class:`Progress` bar) and what it logs
(:func:`log_figures`: scalars against frames, TorchRL's loggers)."""

from collections import deque
from pathlib import Path

from tensordict import TensorDictBase
from torchrl.record.loggers import CSVLogger, Logger
from tqdm import tqdm

from explore.contract import COVERAGE_KEY


class Progress:
    """The training bar: one frame rate (the mean since the run started, so the ETA does not
    swing), coverage of the last :attr:`EPISODES` episodes (blank until one ends), the loss
    and epsilon, and the phase (``train``, ``refill`` after a resume, ``evaluating``)."""

    EPISODES = 100

    def __init__(self, total: int, initial: int) -> None:
        self.bar = tqdm(
            total=total,
            initial=initial,
            unit="frame",
            desc="train",
            smoothing=0,
            dynamic_ncols=True,
        )
        self.coverage: deque[float] = deque(maxlen=self.EPISODES)
        self.current = "train"
        """the phase shown"""

    def phase(self, name: str) -> None:
        """Show ``name`` before the bar (redrawn at once: an evaluation blocks the bar)."""
        if name != self.current:
            self.current = name
            self.bar.set_description(name, refresh=True)

    def update(self, data: TensorDictBase, figures: dict[str, float]) -> None:
        """Advance by the collected batch ``data`` and show its episodes and ``figures``."""
        done = data["next", "done"].squeeze(-1)
        self.coverage.extend(data["next", COVERAGE_KEY][done].reshape(-1).tolist())
        postfix = {"cov": f"{sum(self.coverage) / len(self.coverage):.2f}" if self.coverage else ""}
        if "train/loss" in figures:
            postfix["loss"] = f"{figures['train/loss']:.3g}"
        postfix["eps"] = f"{figures['train/epsilon']:.2f}"
        self.bar.set_postfix(postfix, refresh=False)
        self.bar.update(data.numel())

    def close(self) -> None:
        self.bar.close()


def log_figures(logger: Logger, figures: dict[str, float], frames: int, run_dir: Path) -> None:
    """Log ``figures`` at ``frames``; a CSV log file gets a ``frames,<name>`` header first."""
    for name, value in figures.items():
        if isinstance(logger, CSVLogger):
            path = run_dir / logger.exp_name / "scalars" / f"{name}.csv"
            if not path.is_file():
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(f"frames,{name}\n")
        logger.log_scalar(name, value, step=frames)
