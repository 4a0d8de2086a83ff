"""Supervised training of the :class:`~explore.prediction.model.MapPredictor` on cached pairs.

Each step draws ``batch_size`` pairs, cuts a random ``crop_px`` square from each (centred, up to
the edge, on a random pixel near a frontier when there is one), flips and rotates it at random
(floor plans have no preferred orientation), and takes an Adam step on the weighted BCE

    loss = sum_p w_p BCE(logit_p, free_p / c^2) / sum_p w_p,
    w_p = unknown_p * (1 if p is within laser reach of a frontier pixel else far_weight),

``unknown_p`` the pixel's fraction of unknown cells: known pixels teach nothing, and the region
a planner looks at (within the laser's reach of the frontiers) counts most. Every
``eval_interval`` steps the same loss over the validation pairs (whole images) is logged and the
best weights so far are kept (``best.pt``); ``last.pt`` (weights, optimiser, sampling generator,
step, elapsed time, log) is written every ``checkpoint_minutes`` and at the end, and the same
call resumes from it exactly.
"""

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from explore.prediction.dataset import CoarsePairs
from explore.prediction.encoding import input_features, near_frontier_pixels, unknown_fraction
from explore.prediction.model import MapPredictor, PredictorSettings


@dataclass
class TrainSettings:
    """Optimisation settings of :func:`train`.

    Attributes:
        steps: gradient steps in all.
        max_minutes: stop (and checkpoint) after this much training time, summed over resumes.
        batch_size: pairs per step.
        crop_px: side of the training crops, pixels (a multiple of the net's stride).
        lr: Adam's learning rate (cosine decay to ``lr / 20`` over ``steps``).
        weight_decay: Adam's L2 weight decay.
        far_weight: loss weight of unknown pixels beyond the laser's reach of every frontier.
        reach_px: the laser's reach in pixels (2 m / 0.25 m = 8 at the ``houseexpo`` preset).
        eval_interval: steps between validation losses.
        val_pairs: validation pairs the loss is computed on (evenly spaced over the set).
        checkpoint_minutes: minutes between checkpoints.
        seed: the initial weights and the sampling generator.
    """

    steps: int = 20_000
    max_minutes: float = 120.0
    batch_size: int = 32
    crop_px: int = 48
    lr: float = 2e-3
    weight_decay: float = 0.0
    far_weight: float = 0.1
    reach_px: int = 8
    eval_interval: int = 500
    val_pairs: int = 400
    checkpoint_minutes: float = 3.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "crop_px", "eval_interval", "reach_px", "val_pairs"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainSettings.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("max_minutes", "lr", "checkpoint_minutes"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TrainSettings.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.far_weight <= 1.0:
            raise ValueError(f"TrainSettings.far_weight must be in [0, 1], got {self.far_weight}")


def loss_weights(counts: torch.Tensor, cells_per_pixel: int, settings: TrainSettings):
    """``[B, 3, h, w] uint8`` pixel counts -> ``[B, h, w] float32`` loss weights (module
    docstring)."""
    near = near_frontier_pixels(counts, settings.reach_px)
    scale = torch.where(near, 1.0, settings.far_weight)
    return unknown_fraction(counts, cells_per_pixel) * scale


def weighted_bce(
    model: MapPredictor, counts: torch.Tensor, target: torch.Tensor, settings: TrainSettings
) -> torch.Tensor:
    """The loss of the module docstring on ``counts [B, 3, h, w]``, ``target [B, h, w]`` uint8."""
    c = model.settings.cells_per_pixel
    features = input_features(counts, c).contiguous(memory_format=torch.channels_last)
    logits = model(features)[:, 0]
    weights = loss_weights(counts, c, settings)
    bce = F.binary_cross_entropy_with_logits(logits, target.float() / c**2, reduction="none")
    return (bce * weights).sum() / weights.sum().clamp(min=1e-6)


def _crop_corners(
    counts: torch.Tensor, crop: int, reach_px: int, generator: torch.Generator
) -> torch.Tensor:
    """``[B, 2]`` int64 top-left corners of ``crop``-pixel squares, each centred (clamped to
    the image) on a random pixel near a frontier, or anywhere when there is none."""
    num, _, height, width = counts.shape
    near = near_frontier_pixels(counts, reach_px).view(num, -1).float() + 1e-6
    centre = torch.multinomial(near, 1, generator=generator)[:, 0]
    rows, cols = centre // width, centre % width
    top = (rows - crop // 2).clamp(0, height - crop)
    left = (cols - crop // 2).clamp(0, width - crop)
    return torch.stack([top, left], 1)


def sample_batch(
    pairs: CoarsePairs, settings: TrainSettings, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """A training batch: ``counts [B, 3, s, s]`` and ``target [B, s, s]`` uint8 crops
    (``s = crop_px``), randomly flipped and rotated (module docstring)."""
    index = torch.randint(pairs.counts.shape[0], (settings.batch_size,), generator=generator)
    counts, target = pairs.counts[index], pairs.target[index]
    crop = settings.crop_px
    if min(counts.shape[-2:]) < crop:
        raise ValueError(
            f"TrainSettings.crop_px={crop} is larger than the pairs' images "
            f"({tuple(counts.shape[-2:])} pixels)"
        )
    corner = _crop_corners(counts, crop, settings.reach_px, generator)
    span = torch.arange(crop)
    rows = (corner[:, 0, None] + span)[:, :, None]
    cols = (corner[:, 1, None] + span)[:, None, :]
    batch = torch.arange(settings.batch_size)[:, None, None]
    counts = counts.permute(0, 2, 3, 1)[batch, rows, cols].permute(0, 3, 1, 2)
    target = target[batch, rows, cols]
    turns = int(torch.randint(4, (1,), generator=generator))
    flip = bool(torch.randint(2, (1,), generator=generator))
    counts, target = counts.rot90(turns, (-2, -1)), target.rot90(turns, (-2, -1))
    if flip:
        counts, target = counts.flip(-1), target.flip(-1)
    return counts.contiguous(), target.contiguous()


@torch.no_grad()
def validation_loss(
    model: MapPredictor, pairs: CoarsePairs, settings: TrainSettings, batch_size: int = 64
) -> float:
    """The weighted BCE over whole validation images (padded to the net's stride with
    occupied pixels), each pixel weighted as in training."""
    model.eval()
    total, weight = 0.0, 0.0
    c = model.settings.cells_per_pixel
    for first in range(0, pairs.counts.shape[0], batch_size):
        counts = pairs.counts[first : first + batch_size]
        target = pairs.target[first : first + batch_size]
        counts, target = _pad_to_stride(counts, target, model.stride, c)
        w = loss_weights(counts, c, settings)
        features = input_features(counts, c).contiguous(memory_format=torch.channels_last)
        logits = model(features)[:, 0]
        bce = F.binary_cross_entropy_with_logits(logits, target.float() / c**2, reduction="none")
        total += float((bce * w).sum())
        weight += float(w.sum())
    model.train()
    return total / max(weight, 1e-6)


def _pad_to_stride(counts, target, stride: int, cells_per_pixel: int):
    """Pad pixel counts and targets at the bottom and right to multiples of ``stride``, as
    occupied pixels (what :func:`~explore.prediction.encoding.pad_grid` does to cells)."""
    height, width = counts.shape[-2:]
    pad = (0, -width % stride, 0, -height % stride)
    if not any(pad):
        return counts, target
    area = cells_per_pixel**2
    counts = torch.stack(
        [F.pad(counts[:, 0], pad), F.pad(counts[:, 1], pad, value=area), F.pad(counts[:, 2], pad)],
        1,
    )
    return counts, F.pad(target, pad)


def _lr_at(step: int, settings: TrainSettings) -> float:
    """Cosine decay from ``lr`` to ``lr / 20`` over ``steps``."""
    low = settings.lr / 20
    return low + 0.5 * (settings.lr - low) * (1 + math.cos(math.pi * step / settings.steps))


class Checkpoint:
    """``last.pt`` / ``best.pt`` of a run directory (module docstring)."""

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.last = self.run_dir / "last.pt"
        self.best = self.run_dir / "best.pt"

    def save(self, path: Path, state: dict) -> None:
        tmp = path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(path)


def _initial_state(model_settings: PredictorSettings, settings: TrainSettings) -> dict:
    torch.manual_seed(settings.seed)
    model = MapPredictor(model_settings)
    optimiser = torch.optim.AdamW(
        model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay
    )
    generator = torch.Generator().manual_seed(settings.seed)
    return {
        "model": model,
        "optimiser": optimiser,
        "generator": generator,
        "step": 0,
        "elapsed_s": 0.0,
        "best_val": math.inf,
        "log": [],
    }


def _restore(state: dict, saved: dict) -> dict:
    state["model"].load_state_dict(saved["state_dict"])
    state["optimiser"].load_state_dict(saved["optimiser"])
    state["generator"].set_state(saved["generator"])
    state |= {k: saved[k] for k in ("step", "elapsed_s", "best_val", "log")}
    return state


def _checkpoint_state(state: dict, settings: TrainSettings) -> dict:
    return {
        **state["model"].export(),
        "optimiser": state["optimiser"].state_dict(),
        "generator": state["generator"].get_state(),
        "train_settings": asdict(settings),
        **{k: state[k] for k in ("step", "elapsed_s", "best_val", "log")},
    }


def train(
    train_pairs: CoarsePairs,
    val_pairs: CoarsePairs,
    model_settings: PredictorSettings,
    settings: TrainSettings,
    run_dir: str | Path,
    progress: bool = True,
    stop_at: int | None = None,
) -> dict:
    """Train (or resume from ``run_dir/last.pt``) until ``steps`` or ``max_minutes``, or
    until step ``stop_at`` (a checkpointed stop, as an interruption would be).

    Returns:
        the final state: ``model`` (the last weights), ``step``, ``elapsed_s``, ``best_val``
        and ``log`` (one ``{"step", "train_loss", "val_loss", "elapsed_s"}`` per evaluation).
    """
    checkpoint = Checkpoint(run_dir)
    state = _initial_state(model_settings, settings)
    if checkpoint.last.is_file():
        saved = torch.load(checkpoint.last, map_location="cpu", weights_only=True)
        if PredictorSettings(**saved["settings"]) != model_settings:
            raise ValueError(
                f"{checkpoint.last} was trained with {saved['settings']}, not "
                f"{asdict(model_settings)}; use another run directory"
            )
        state = _restore(state, saved)
    model, optimiser, generator = state["model"], state["optimiser"], state["generator"]
    val_pairs = _evenly_spaced(val_pairs, settings.val_pairs)
    model.train()
    started, last_save = time.monotonic(), time.monotonic()
    elapsed_before, running = state["elapsed_s"], []
    bar = tqdm(total=settings.steps, initial=state["step"], desc="train", disable=not progress)
    last_step = settings.steps if stop_at is None else min(stop_at, settings.steps)
    while state["step"] < last_step:
        if elapsed_before + time.monotonic() - started > settings.max_minutes * 60:
            break
        counts, target = sample_batch(train_pairs, settings, generator)
        for group in optimiser.param_groups:
            group["lr"] = _lr_at(state["step"], settings)
        loss = weighted_bce(model, counts, target, settings)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        state["step"] += 1
        running.append(float(loss.detach()))
        bar.update()
        state["elapsed_s"] = elapsed_before + time.monotonic() - started
        if state["step"] % settings.eval_interval == 0 or state["step"] == settings.steps:
            _evaluate(state, val_pairs, settings, running, checkpoint)
            bar.set_postfix(train=state["log"][-1]["train_loss"], val=state["log"][-1]["val_loss"])
            running = []
        if time.monotonic() - last_save > settings.checkpoint_minutes * 60:
            checkpoint.save(checkpoint.last, _checkpoint_state(state, settings))
            last_save = time.monotonic()
    bar.close()
    checkpoint.save(checkpoint.last, _checkpoint_state(state, settings))
    (checkpoint.run_dir / "log.json").write_text(json.dumps(state["log"], indent=1))
    return state


def _evenly_spaced(pairs: CoarsePairs, count: int) -> CoarsePairs:
    """``count`` pairs evenly spaced over ``pairs`` (all of them when there are fewer)."""
    total = pairs.counts.shape[0]
    if total <= count:
        return pairs
    index = torch.linspace(0, total - 1, count).round().long()
    return CoarsePairs(pairs.counts[index], pairs.target[index])


def _evaluate(state, val_pairs, settings, running, checkpoint) -> None:
    """Log the validation loss and keep the best weights (``best.pt``)."""
    val = validation_loss(state["model"], val_pairs, settings)
    entry = {
        "step": state["step"],
        "train_loss": sum(running) / max(len(running), 1),
        "val_loss": val,
        "elapsed_s": round(state["elapsed_s"], 1),
    }
    state["log"].append(entry)
    if val < state["best_val"]:
        state["best_val"] = val
        checkpoint.save(
            checkpoint.best, {**state["model"].export(), "step": state["step"], "val_loss": val}
        )
