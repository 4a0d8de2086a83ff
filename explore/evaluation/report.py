"""Reports of an evaluation: JSON and CSV tables, a markdown summary, a coverage plot, a GIF.

Files written by :func:`write_report` into the output folder:

* ``per_map.csv`` / ``per_map.json``: one row per (policy, map) with every metric of
  :func:`explore.evaluation.metrics.per_map_metrics`, the map name, its free area (m^2) and
  size tercile;
* ``curves.json``: per policy and map, the coverage, explored area (m^2) and collision curves;
* ``summary.csv`` / ``summary.json``: per policy and group (``all``, ``small``, ``medium``,
  ``large``) the mean, std and median of every metric;
* ``summary.md``: the markdown table :func:`markdown_table` prints;
* ``coverage.png``: mean coverage against steps, one line per policy, interquartile band.
"""

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from PIL import Image, ImageDraw, ImageFont

from explore.evaluation.metrics import COVERAGE_STEPS, THRESHOLDS
from explore.evaluation.protocol import EpisodeCurves
from explore.sim.render import COLOURS


def per_map_rows(
    metrics: Mapping[str, Mapping[str, torch.Tensor]],
    names: Sequence[str],
    free_area_m2: torch.Tensor,
    terciles: Sequence[str],
) -> list[dict]:
    """One flat dict per (policy, map) for ``per_map.csv``."""
    rows = []
    for policy, values in metrics.items():
        for i, name in enumerate(names):
            row = {"policy": policy, "map": name, "free_area_m2": round(float(free_area_m2[i]), 3)}
            row["size"] = terciles[i]
            row.update({k: _plain(v[i]) for k, v in values.items()})
            rows.append(row)
    return rows


def _collision_curve(collisions: torch.Tensor) -> list[float] | list[int]:
    """``[T]`` collisions of one map as ``curves.json`` holds them: 0 / 1 per step, or the
    share of the starts whose step collided (a mean over starts)."""
    if collisions.dtype == torch.bool:
        return collisions.to(torch.int64).tolist()
    return [round(x, 4) for x in collisions.tolist()]


def _plain(value: torch.Tensor) -> float | int:
    return int(value) if value.dtype == torch.int64 else round(float(value), 6)


def summary_rows(summaries: Mapping[str, Mapping[str, Mapping]]) -> list[dict]:
    """One flat dict per (policy, group) for ``summary.csv``: ``<metric>_<mean|std|median>``."""
    rows = []
    for policy, groups in summaries.items():
        for group, stats in groups.items():
            row = {"policy": policy, "group": group, "maps": stats["maps"]}
            for metric, values in stats.items():
                if metric != "maps":
                    row.update({f"{metric}_{k}": round(v, 6) for k, v in values.items()})
            rows.append(row)
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def markdown_table(summaries: Mapping[str, Mapping[str, Mapping]], group: str = "all") -> str:
    """Markdown summary of one group: coverage at the report steps (mean ± std), AUC, share of
    maps reaching 90 / 95 %, median steps to 90 / 95 % (budget + 1 = not reached by most) and
    collisions per episode."""
    some = next(iter(summaries.values()))[group]
    steps = [t for t in COVERAGE_STEPS if f"coverage_{t}" in some]
    pcts = [round(100 * x) for x in THRESHOLDS]
    head = ["policy", "maps", *[f"cov@{t}" for t in steps], "AUC"]
    head += [f"reach {p}%" for p in pcts] + [f"steps to {p}% (median)" for p in pcts]
    head.append("collisions/ep")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for policy, groups in summaries.items():
        s = groups[group]
        cells = [policy, str(s["maps"])]
        cells += [
            f"{s[f'coverage_{t}']['mean']:.3f} ± {s[f'coverage_{t}']['std']:.3f}" for t in steps
        ]
        cells.append(f"{s['auc']['mean']:.3f}")
        cells += [f"{s[f'reached_{p}']['mean']:.2f}" for p in pcts]
        cells += [f"{s[f'steps_to_{p}']['median']:g}" for p in pcts]
        cells.append(f"{s['collisions']['mean']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: line styles and markers cycled over the policies of :func:`plot_coverage`, so that curves
#: lying on top of each other stay visible
LINE_STYLES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v", "x", "P", "*")


def plot_coverage(curves: Mapping[str, EpisodeCurves], path: Path) -> None:
    """Mean coverage against steps per policy with the interquartile band (PNG, Agg: a bare
    :class:`~matplotlib.figure.Figure`, no pyplot state). Each policy has its own line style
    and markers, placed at steps offset per policy, so identical curves remain distinguishable."""
    fig = Figure(figsize=(7, 4.5), dpi=120)
    ax = fig.subplots()
    every = 20
    for k, (policy, c) in enumerate(curves.items()):
        coverage = c.coverage.numpy()
        steps = np.arange(coverage.shape[1])
        (line,) = ax.plot(
            steps,
            coverage.mean(0),
            label=policy,
            linestyle=LINE_STYLES[k % len(LINE_STYLES)],
            marker=MARKERS[k % len(MARKERS)],
            markevery=(k * every // max(len(curves), 1) % every, every),
            markersize=5,
            markerfacecolor="none",
        )
        low, high = np.percentile(coverage, [25, 75], axis=0)
        ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.15, linewidth=0)
    ax.set_xlabel("step")
    ax.set_ylabel("coverage (mean, interquartile band)")
    ax.set_ylim(0, 1)
    ax.set_xlim(0, max(c.coverage.shape[1] - 1 for c in curves.values()))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)


#: legend entries of an episode GIF: (label, key of :data:`explore.sim.render.COLOURS`)
GIF_LEGEND = (
    ("unseen free", "unknown_free"),
    ("unseen wall", "unknown_wall"),
    ("free", "free"),
    ("wall", "wall"),
    ("frontier", "frontier"),
    ("laser", "laser"),
    ("robot", "robot"),
)


def _rows(widths: Sequence[int], width: int) -> list[list[int]]:
    """Indices of items of ``widths`` px laid out left to right in rows at most ``width`` px
    wide (an item wider than a row gets a row of its own)."""
    rows: list[list[int]] = [[]]
    used = 0
    for k, item in enumerate(widths):
        if rows[-1] and used + item > width:
            rows.append([])
            used = 0
        rows[-1].append(k)
        used += item
    return rows


def _gif_panel(width: int, font: ImageFont.ImageFont, caption: Sequence[str]) -> Image.Image:
    """The strip under each GIF frame, ``width`` px wide: the ``caption`` parts, then the colour
    legend, each wrapped onto as many rows as the width needs."""
    line = round(font.size * 1.5)
    swatch = font.size
    text_widths = [round(font.getlength(part)) + 12 for part in caption]
    legend = [(label, COLOURS[key]) for label, key in GIF_LEGEND]
    legend_widths = [swatch + 4 + round(font.getlength(label)) + 12 for label, _ in legend]
    text_rows, legend_rows = _rows(text_widths, width - 4), _rows(legend_widths, width - 4)
    panel = Image.new("RGB", (width, line * (len(text_rows) + len(legend_rows)) + 4), "white")
    draw = ImageDraw.Draw(panel)
    for r, row in enumerate(text_rows):
        x = 4
        for k in row:
            draw.text((x, line * r + 2), caption[k], fill=(0, 0, 0), font=font)
            x += text_widths[k]
    for r, row in enumerate(legend_rows, start=len(text_rows)):
        x, y = 4, line * r + 2
        for k in row:
            label, colour = legend[k]
            draw.rectangle([x, y, x + swatch, y + swatch], fill=colour, outline=(0, 0, 0))
            draw.text((x + swatch + 4, y), label, fill=(0, 0, 0), font=font)
            x += legend_widths[k]
    return panel


def write_gif(
    frames: Sequence[np.ndarray],
    path: Path,
    fps: float = 8.0,
    scale: int = 2,
    coverage: Sequence[float] | None = None,
    min_side_px: int = 480,
) -> Path:
    """Animated GIF of an episode, readable on its own: every frame shows the step, the coverage
    (when given) and a legend of the colours (:data:`GIF_LEGEND`).

    Args:
        frames: ``[h, w, 3]`` uint8 pictures after reset and after each step
            (:func:`explore.sim.render.render_frame`).
        scale: pixels per cell, raised until the longer side is at least ``min_side_px``.
        coverage: coverage after reset and after each step, one per frame.
    """
    height, width = frames[0].shape[:2]
    scale = max(scale, -(-min_side_px // max(height, width)))
    font = ImageFont.load_default(size=max(12, min(18, width * scale // 32)))
    panels = []
    for step, frame in enumerate(frames):
        picture = Image.fromarray(np.kron(frame, np.ones((scale, scale, 1), dtype=np.uint8)))
        caption = [f"step {step}/{len(frames) - 1}"]
        if coverage is not None:
            caption.append(f"coverage {coverage[step]:.2f}")
        panels.append((picture, _gif_panel(picture.width, font, caption)))
    height = max(picture.height + panel.height for picture, panel in panels)
    images = []
    for picture, panel in panels:  # one size for every frame, whatever its caption's rows
        image = Image.new("RGB", (picture.width, height), "white")
        image.paste(picture, (0, 0))
        image.paste(panel, (0, picture.height))
        images.append(image)
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
    )
    return path


def write_report(
    out_dir: Path,
    curves: Mapping[str, EpisodeCurves],
    metrics: Mapping[str, Mapping[str, torch.Tensor]],
    summaries: Mapping[str, Mapping],
    names: Sequence[str],
    free_area_m2: torch.Tensor,
    terciles: Sequence[str],
    meta: Mapping,
) -> str:
    """Write every file of the module docstring into ``out_dir``; returns the markdown table."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = per_map_rows(metrics, names, free_area_m2, terciles)
    _write_csv(out_dir / "per_map.csv", rows)
    (out_dir / "per_map.json").write_text(json.dumps(rows, indent=1))
    curve_dump = {
        policy: {
            name: {
                "coverage": [round(x, 5) for x in c.coverage[i].tolist()],
                "area_m2": [round(x, 4) for x in c.area_m2[i].tolist()],
                "collisions": _collision_curve(c.collisions[i]),
            }
            for i, name in enumerate(names)
        }
        for policy, c in curves.items()
    }
    (out_dir / "curves.json").write_text(json.dumps(curve_dump))
    _write_csv(out_dir / "summary.csv", summary_rows(summaries))
    (out_dir / "summary.json").write_text(json.dumps({"meta": dict(meta), **summaries}, indent=1))
    table = markdown_table(summaries)
    by_size = "\n\n".join(
        f"**{group}** houses\n\n" + markdown_table(summaries, group)
        for group in next(iter(summaries.values()))
        if group != "all"
    )
    (out_dir / "summary.md").write_text(table + "\n\n" + by_size + "\n")
    plot_coverage(curves, out_dir / "coverage.png")
    return table
