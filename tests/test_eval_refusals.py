"""eval.py checks every policy before it runs any: a bad name or file is one message, exit 2,
and nothing is written."""

import subprocess
import sys
from pathlib import Path

from explore.evaluation.lineup import lineup_problems
from explore.policies import SHIPPED

ROOT = Path(__file__).resolve().parents[1]


def truncated_policy(tmp_path: Path) -> Path:
    path = tmp_path / "truncated.pt"
    path.write_bytes(SHIPPED["dqn_houseexpo"].read_bytes()[:100_000])
    return path


def test_lineup_names_each_policy_it_cannot_evaluate(tmp_path):
    truncated = truncated_policy(tmp_path)
    names = ["nearest_frontier", "dqn_houseexpo", str(truncated), "nearest_fronteir"]
    problems = lineup_problems(names)
    assert len(problems) == 2
    assert "truncated.pt" in problems[0] and "truncated or corrupted" in problems[0]
    assert "'nearest_fronteir'" in problems[1] and "nearest_frontier" in problems[1]


def test_eval_refuses_a_bad_lineup_before_running_and_writes_nothing(tmp_path):
    truncated = truncated_policy(tmp_path)
    out = tmp_path / "out"
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "eval.py"),
            f"policies=[nearest_frontier,{truncated},nearest_fronteir]",
            f"output_dir={out}",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "nearest_fronteir" in result.stderr and "truncated.pt" in result.stderr
    assert not out.exists() and not (tmp_path / "outputs").exists()
