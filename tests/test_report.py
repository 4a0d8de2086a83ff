"""Episode GIFs are readable on their own: big enough, with a caption and a legend."""

import numpy as np
import torch
from PIL import Image

from explore.evaluation.report import write_gif
from explore.sim.render import COLOURS


def test_gif_frames_are_readable_and_carry_a_legend(tmp_path):
    frames = [np.full((30, 70, 3), 255, dtype=np.uint8) for _ in range(3)]
    path = write_gif(frames, tmp_path / "episode.gif", coverage=[0.1, 0.2, 0.3])
    with Image.open(path) as gif:
        assert gif.n_frames == 3
        assert gif.width >= 480  # the longer side, at any map size
        assert gif.height > 30 * gif.width // 70  # a panel under the map
        panel = np.asarray(gif.convert("RGB"))[30 * gif.width // 70 :]
    colours = {tuple(c) for c in panel.reshape(-1, 3)}
    # every legend swatch is drawn (GIF palettes keep these exact colours)
    assert {COLOURS[k] for k in ("frontier", "laser", "robot", "wall")} <= colours


def test_demo_writes_a_readable_gif(tmp_path):
    from explore.demo import main

    coverage = main(["--robots", "2", "--steps", "3", "--gif", str(tmp_path / "demo.gif")])
    assert 0 < coverage < 1
    with Image.open(tmp_path / "demo.gif") as gif:
        assert gif.n_frames == 4 and max(gif.size) >= 480


def test_a_narrow_map_wraps_its_caption_instead_of_cutting_it(tmp_path):
    from PIL import ImageFont

    from explore.evaluation.report import _gif_panel

    font = ImageFont.load_default(size=12)
    caption = ["step 200/200", "coverage 0.95"]
    narrow = _gif_panel(154, font, caption)
    wide = _gif_panel(648, font, caption)
    assert narrow.height > wide.height  # more rows, not clipped text
    ink = np.asarray(narrow.convert("L")) < 128
    assert not ink[:, -3:].any()  # nothing drawn up to the right edge


def test_coinciding_policies_get_their_own_line_style(tmp_path):
    from matplotlib.figure import Figure

    from explore.evaluation import report
    from explore.evaluation.protocol import EpisodeCurves

    coverage = torch.linspace(0, 1, 50).repeat(3, 1)
    same = EpisodeCurves(coverage, coverage, coverage < 0, torch.arange(3))
    drawn = []
    original = Figure.savefig
    try:
        Figure.savefig = lambda fig, path: drawn.extend(fig.axes[0].get_lines())
        report.plot_coverage({"a": same, "b": same}, tmp_path / "coverage.png")
    finally:
        Figure.savefig = original
    styles = {(line.get_linestyle(), line.get_marker()) for line in drawn}
    assert len(styles) == 2
