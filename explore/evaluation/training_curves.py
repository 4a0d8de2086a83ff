"""Training curves of several runs side by side: the reference paper's ablation (its Fig. 6).

``train.py`` logs a greedy evaluation on held-out maps every ``eval.interval_frames``
(``eval/coverage_auc``: mean coverage over the episode; ``eval/coverage_200``: coverage at its
end) through TorchRL's CSV logger, under ``<run>/<experiment>/scalars/eval/<name>.csv`` as
``frames,value`` rows after a ``frames,<name>`` header. This module groups runs by label (one
run per seed), plots each label's mean over seeds against frames with the seeds' range as a
band, and tabulates, per label, the final and the best evaluation and the largest drop below the
running best (:func:`largest_drop`; counted from the first evaluation at a ``--level``, e.g. the
planner's figure), each as mean and standard deviation over seeds; with ``--at``, also the
mean and standard deviation over seeds at chosen frame counts (:func:`markdown_at`).

    python -m explore.evaluation.training_curves --out docs/results/ablation \\
        Baseline=runs/base_s0,runs/base_s1 "+ global observation"=runs/glob_s0 ...
    python -m explore.evaluation.training_curves outputs/2026-01-01/00-00-00 --out curves \\
        --level coverage_auc=0.744 --at 250000,500000,1000000
"""

import argparse
import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

METRICS = {"coverage_auc": "AUC (mean coverage over 200 steps)", "coverage_200": "coverage@200"}


def read_curve(
    run_dir: str | Path, metric: str, experiment: str = "dqn", max_frames: float = np.inf
) -> np.ndarray:
    """``[K, 2]`` float64 ``(frames, value)`` rows of one run's ``eval/<metric>`` log (or of
    ``<group>/<name>`` for a ``metric`` with a slash, e.g. ``train/q_taken``).

    ``run_dir`` is a run's directory (a resumed run continues in its own directory). Runs
    resumed into another directory join them with ``+`` (``runs/a+runs/a_resumed``): their
    rows are merged, the later one winning a frame count.
    Rows past ``max_frames`` are left out (to compare runs at one budget).

    Raises:
        FileNotFoundError: the run has no such log (names the path looked at).
    """
    rows = []
    for part in str(run_dir).split("+"):
        name = metric if "/" in metric else f"eval/{metric}"
        path = Path(part) / experiment / "scalars" / f"{name}.csv"
        if not path.is_file():
            if (Path(part) / ".hydra").is_dir() or (Path(part) / experiment).is_dir():
                raise FileNotFoundError(
                    f"{part} has not reached its first evaluation yet (train.py evaluates "
                    f"every eval.interval_frames; no {path})"
                )
            raise FileNotFoundError(f"no evaluation log at {path} (is {part} a train.py run?)")
        with path.open() as f:
            rows += [
                (float(frames), float(value))
                for frames, value in csv.reader(f)
                if frames and frames != "frames"  # the header train.py writes
            ]
    rows = [(frames, value) for frames, value in rows if frames <= max_frames]
    curve = np.array(sorted(dict(rows).items()))  # one value per frame count (the last logged)
    if curve.size == 0:
        raise ValueError(f"{run_dir} holds no evaluation yet")
    return curve


def _aligned(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Frames common to every seed's curve and ``[seeds, K]`` values there."""
    frames = sorted(set.intersection(*(set(c[:, 0]) for c in curves)))
    values = np.array([[dict(map(tuple, c))[f] for f in frames] for c in curves])
    return np.array(frames), values


def largest_drop(curve: np.ndarray, level: float = -np.inf) -> float:
    """How far a run's evaluations fell below their running best: the largest ``running best -
    value`` over the evaluations from the first one at or above ``level`` on (0 for a curve that
    never fell; ``nan`` when no evaluation reached ``level``). ``curve``: :func:`read_curve`."""
    values = curve[:, 1]
    reached = np.flatnonzero(values >= level)
    if reached.size == 0:
        return float("nan")
    tail = values[reached[0] :]
    return float((np.maximum.accumulate(tail) - tail).max())


def summarise_runs(
    runs: Mapping[str, Sequence[str | Path]],
    metric: str,
    max_frames: float = np.inf,
    level: float = -np.inf,
) -> list[dict]:
    """Per label: seeds, frames of the last evaluation, final and best values and the largest
    drop below the running best once ``level`` was reached (:func:`largest_drop`), as mean and
    std over seeds."""
    rows = []
    for label, dirs in runs.items():
        curves = [read_curve(d, metric, max_frames=max_frames) for d in dirs]
        final = np.array([c[-1, 1] for c in curves])
        best = np.array([c[:, 1].max() for c in curves])
        drop = np.array([largest_drop(c, level) for c in curves])
        rows.append(
            dict(
                label=label,
                seeds=len(curves),
                frames=int(min(c[-1, 0] for c in curves)),
                final_mean=final.mean(),
                final_std=final.std(),
                best_mean=best.mean(),
                best_std=best.std(),
                drop_mean=drop.mean(),
                drop_std=drop.std(),
            )
        )
    return rows


def markdown(rows: Sequence[dict], metric: str) -> str:
    """The table of :func:`summarise_runs` as Markdown."""
    name = METRICS.get(metric, metric)
    lines = [
        f"| run | seeds | frames | final {name} | best {name} | largest drop below best |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['seeds']} | {r['frames']:,} | "
            f"{r['final_mean']:.3f} ± {r['final_std']:.3f} | "
            f"{r['best_mean']:.3f} ± {r['best_std']:.3f} | "
            f"{r['drop_mean']:.3f} ± {r['drop_std']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def value_at(curve: np.ndarray, frames: float) -> float:
    """A run's evaluation nearest to ``frames``, or ``nan`` when none lies within half an
    evaluation interval of it (the median spacing of its evaluations; a run evaluates at
    multiples of whole batches, e.g. 50,176 frames for "every 50k"). ``curve``:
    :func:`read_curve`."""
    at = curve[:, 0]
    spacing = np.median(np.diff(at)) if len(at) > 1 else at[0]
    nearest = int(np.abs(at - frames).argmin())
    return float(curve[nearest, 1]) if abs(at[nearest] - frames) <= spacing / 2 else float("nan")


def markdown_at(runs: Mapping[str, Sequence[str | Path]], metric: str, at: Sequence[int]) -> str:
    """Per label, the mean ± std over seeds of each seed's evaluation at each frame count of
    ``at`` (:func:`value_at`), as a Markdown table; a seed without an evaluation there (its
    run stopped before) is left out of that cell (``n of seeds`` shown; ``-`` for none)."""
    name = METRICS.get(metric, metric)
    header = " | ".join(f"{frames:,}" for frames in at)
    lines = [f"| run ({name} at frames) | {header} |", "|---|" + "---|" * len(at)]
    for label, dirs in runs.items():
        curves = [read_curve(d, metric) for d in dirs]
        cells = []
        for frames in at:
            values = np.array([value_at(c, frames) for c in curves])
            values = values[~np.isnan(values)]
            if values.size == 0:
                cells.append("-")
                continue
            cell = f"{values.mean():.3f} ± {values.std():.3f}"
            if values.size < len(curves):
                cell += f" ({values.size} of {len(curves)})"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_runs(runs: Mapping[str, Sequence[str | Path]], metric: str, path: Path) -> None:
    """Mean over seeds against frames per label, the seeds' min-max as a band (PNG)."""
    fig = Figure(figsize=(7, 4.5), dpi=120)
    ax = fig.subplots()
    for label, dirs in runs.items():
        frames, values = _aligned([read_curve(d, metric) for d in dirs])
        (line,) = ax.plot(frames, values.mean(0), marker=".", label=f"{label} ({len(dirs)})")
        if len(dirs) > 1:
            ax.fill_between(
                frames, values.min(0), values.max(0), color=line.get_color(), alpha=0.2, lw=0
            )
    ax.set_xlabel("frames (env steps, all robots)")
    if metric in METRICS:
        ax.set_ylabel(f"greedy {METRICS[metric]}, held-out maps")
        ax.set_ylim(0, 1)
    else:
        ax.set_ylabel(metric)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), title="run (seeds)", fontsize=8)
    fig.savefig(path, bbox_inches="tight")  # the legend below the axes, inside the image


def _parse_runs(specs: Sequence[str]) -> dict[str, list[str]]:
    """``LABEL=RUN[,RUN...]`` specs (or a bare ``RUN``, labelled by its name) by label."""
    runs = {}
    for spec in specs:
        label, sep, dirs = spec.partition("=")
        if not sep:
            label, dirs = Path(spec.split("+")[0]).name or spec, spec
        if not dirs:
            raise SystemExit(f"expected [LABEL=]RUN_DIR[,RUN_DIR...], got {spec!r}")
        runs[label] = dirs.split(",")
    return runs


def _parse_levels(specs: Sequence[str]) -> dict[str, float]:
    """``METRIC=VALUE`` specs by metric (one of :data:`METRICS`)."""
    levels = {}
    for spec in specs:
        metric, sep, value = spec.partition("=")
        if not sep or metric not in METRICS:
            raise SystemExit(f"expected --level METRIC=VALUE, METRIC one of {list(METRICS)}")
        try:
            levels[metric] = float(value)
        except ValueError:
            raise SystemExit(f"--level {spec!r}: {value!r} is not a number") from None
    return levels


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "runs",
        nargs="+",
        help="[LABEL=]RUN[,RUN...]: a train.py run directory, or one per seed under a label",
    )
    parser.add_argument("--out", required=True, help="output prefix: <out>_<metric>.png / .md")
    parser.add_argument(
        "--max-frames", type=float, default=np.inf, help="tables: evaluations up to this budget"
    )
    parser.add_argument(
        "--level",
        action="append",
        default=[],
        metavar="METRIC=VALUE",
        help="count drops below the running best from the first evaluation at VALUE on "
        "(e.g. coverage_auc=0.744, the planner's figure); default: from the first",
    )
    parser.add_argument(
        "--at",
        type=lambda text: [int(float(f)) for f in text.split(",")],
        default=[],
        metavar="FRAMES[,FRAMES...]",
        help="also tabulate each run's mean ± std over seeds at these frame counts",
    )
    parser.add_argument(
        "--also",
        type=lambda text: text.split(","),
        action="extend",
        default=[],
        metavar="GROUP/NAME[,GROUP/NAME...]",
        help="training logs to plot as well (e.g. train/q_taken,train/td_error; repeatable): "
        "<out>_<group>_<name>.png",
    )
    args = parser.parse_args(argv)
    runs = _parse_runs(args.runs)
    levels = _parse_levels(args.level)
    out = Path(args.out)
    try:
        tables = {
            m: markdown(summarise_runs(runs, m, args.max_frames, levels.get(m, -np.inf)), m)
            + (f"\n{markdown_at(runs, m, args.at)}" if args.at else "")
            for m in METRICS
        }
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(f"nothing to plot: {error}") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    for metric, table in tables.items():
        plot_runs(runs, metric, out.with_name(f"{out.name}_{metric}.png"))
        out.with_name(f"{out.name}_{metric}.md").write_text(table)
        print(table)
    for metric in args.also:
        plot_runs(runs, metric, out.with_name(f"{out.name}_{metric.replace('/', '_')}.png"))


if __name__ == "__main__":
    main()
