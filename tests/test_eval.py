"""eval.py end to end: a tiny evaluation on procedural maps through Hydra's compose API."""

import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from explore.evaluation.runner import run_evaluation
from explore.pipeline import make_env, make_maps
from explore.training.learner import make_learner, save_learner

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")


def write_checkpoint(path: Path) -> Path:
    """An untrained Q-network saved by train.py's own checkpoint writer."""
    overrides = ["env.num_maps=2", "env.num_envs=2", f"checkpoint.dir={path.parent}"]
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides)
    torch.manual_seed(0)
    learner = make_learner(cfg, make_env(cfg.env, make_maps(cfg.env)))
    return save_learner(learner, cfg, path.name)


def tiny_eval(tmp_path: Path, name: str, policies: list[str], *extra: str) -> dict:
    overrides = [
        *extra,
        "maps.num_maps=3",
        "steps=30",
        "batch_size=2",  # two batches: 2 maps, then 1
        "threads=1",
        f"policies=[{','.join(policies)}]",
        "gif.map=2",
        "gif.policy=nearest_frontier",
    ]
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=overrides)
    return run_evaluation(cfg, tmp_path / name)


def test_same_seed_gives_the_same_table_and_every_report_file(tmp_path):
    checkpoint = str(write_checkpoint(tmp_path / "last.pt"))
    policies = ["random", "nearest_frontier", "info_gain_frontier", checkpoint]
    first = tiny_eval(tmp_path, "a", policies)
    second = tiny_eval(tmp_path, "b", policies)
    assert first["table"] == second["table"]
    assert first["summary"] == second["summary"]
    out = tmp_path / "a"
    for name in ("per_map.csv", "per_map.json", "summary.csv", "summary.json", "summary.md"):
        assert (out / name).stat().st_size > 0
    assert (out / "coverage.png").read_bytes()[:4] == b"\x89PNG"
    gifs = list(out.glob("episode_nearest_frontier_*.gif"))
    assert len(gifs) == 1 and gifs[0].read_bytes()[:3] == b"GIF"
    rows = json.loads((out / "per_map.json").read_text())
    assert len(rows) == 3 * len(policies)
    assert {r["size"] for r in rows} == {"small", "medium", "large"}
    summary = first["summary"]
    assert set(summary) == set(policies)
    assert list(summary["random"]) == ["all", "small", "medium", "large"]
    frontier = summary["nearest_frontier"]["all"]["coverage_25"]["mean"]
    assert frontier > summary["random"]["all"]["coverage_25"]["mean"]
    assert "| nearest_frontier | 3 |" in first["table"]


def test_every_policy_sees_the_same_starts(tmp_path):
    result = tiny_eval(tmp_path, "c", ["random", "nearest_frontier"], "compare_to=random")
    curves = json.loads((tmp_path / "c" / "curves.json").read_text())
    for name in curves["random"]:
        first_scan = {p: curves[p][name]["coverage"][0] for p in curves}
        assert len(set(first_scan.values())) == 1  # same map, start pose and first scan
    assert result["seconds"].keys() == {"random", "nearest_frontier"}
    paired = json.loads((tmp_path / "c" / "paired.json").read_text())
    assert list(paired) == ["nearest_frontier"]  # against random, map by map
    assert paired["nearest_frontier"]["all"]["auc"]["maps"] == 3
    assert "minus **random**" in (tmp_path / "c" / "paired.md").read_text()


def test_a_checkpoint_path_can_be_the_gif_policy(tmp_path):
    (tmp_path / "run").mkdir()
    checkpoint = str(write_checkpoint(tmp_path / "run" / "last.pt"))
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose(
            config_name="eval",
            overrides=[
                "maps.num_maps=2",
                "steps=5",
                "threads=1",
                f"policies=[{checkpoint}]",
                f"gif.policy={checkpoint}",
            ],
        )
    run_evaluation(cfg, tmp_path / "out")
    assert (tmp_path / "out" / "summary.md").exists()
    assert len(list((tmp_path / "out").glob("episode_*last.pt*.gif"))) == 1


def test_several_starts_average_each_maps_figures_over_them(tmp_path):
    policies = ["nearest_frontier", "info_gain_frontier"]  # deterministic: runs compare
    both = tiny_eval(tmp_path, "both", policies, "starts=2")
    for k in (0, 1):
        tiny_eval(tmp_path, f"s{k}", policies, f"start_seed={k}")
    rows = {
        run: {
            (r["policy"], r["map"]): r
            for r in json.loads((tmp_path / run / "per_map.json").read_text())
        }
        for run in ("both", "s0", "s1")
    }
    assert rows["both"].keys() == rows["s0"].keys() and len(rows["both"]) == 3 * len(policies)
    for key, row in rows["both"].items():
        for metric in ("auc", "coverage_25", "steps_to_90", "collisions"):
            expected = (rows["s0"][key][metric] + rows["s1"][key][metric]) / 2
            assert row[metric] == pytest.approx(expected, abs=1e-6)
    assert any(rows["s0"][k]["auc"] != rows["s1"][k]["auc"] for k in rows["s0"])
    assert both["summary"]["nearest_frontier"]["all"]["maps"] == 3
    assert (tmp_path / "both" / "coverage.png").stat().st_size > 0
