"""``python -m explore.bench``: stdout is one JSON object and nothing else."""

import json
import subprocess
import sys

import pytest


def test_bench_stdout_is_json_alone(tmp_path):
    out = tmp_path / "bench.json"
    args = ["--batch-sizes", "2", "--steps", "2", "--maps", "2", "--full-env-batch", "2"]
    run = subprocess.run(
        [sys.executable, "-m", "explore.bench", *args, "--train-batches", "0", "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(run.stdout)  # fails on any log line on stdout
    assert report == json.loads(out.read_text())
    base = report["base_env"]["cpu"]["2"]
    assert base["steps_per_s"] > 0
    assert base["partial_reset_own_ms"] > 0
    assert {"full_env", "full_env_frontier_field", "full_env_planner_hint"} <= report.keys()
    assert report["full_env_map_prediction_every_10_staggered"]["cpu"]["steps_per_s"] > 0
    gym_vector = report["gym_vector"]["cpu"]  # the gymnasium vector env beside its TorchRL env
    assert gym_vector["steps_per_s"] > 0 and gym_vector["torchrl_steps_per_s"] > 0
    assert gym_vector["ratio"] == pytest.approx(
        gym_vector["torchrl_step_ms"] / gym_vector["step_ms"], abs=0.01
    )
