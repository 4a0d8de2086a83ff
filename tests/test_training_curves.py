"""The ablation report: training curves of several runs, grouped by label over seeds."""

import numpy as np
import pytest

from explore.evaluation.training_curves import (
    largest_drop,
    main,
    markdown_at,
    read_curve,
    summarise_runs,
    value_at,
)


def fake_run(root, name, values, metric="coverage_auc"):
    path = root / name / "dqn" / "scalars" / "eval"
    path.mkdir(parents=True)
    rows = "".join(f"{25_000 * (i + 1)},{v}\n" for i, v in enumerate(values))
    (path / f"{metric}.csv").write_text(rows)
    (path / "coverage_200.csv").write_text(rows)
    return str(root / name)


def test_seeds_are_grouped_final_and_best_are_their_mean(tmp_path):
    a0 = fake_run(tmp_path, "a0", [0.1, 0.5, 0.3])
    a1 = fake_run(tmp_path, "a1", [0.2, 0.4, 0.5])
    b0 = fake_run(tmp_path, "b0", [0.3, 0.6])
    rows = summarise_runs({"A": [a0, a1], "B": [b0]}, "coverage_auc")
    assert rows[0]["seeds"] == 2 and rows[0]["frames"] == 75_000
    assert rows[0]["final_mean"] == pytest.approx(0.4)
    assert rows[0]["best_mean"] == pytest.approx(0.5)  # (0.5 + 0.5) / 2
    assert rows[1]["final_mean"] == pytest.approx(0.6) and rows[1]["final_std"] == 0
    assert rows[0]["drop_mean"] == pytest.approx(0.1)  # a0 fell 0.5 -> 0.3, a1 never fell


def test_the_table_at_frame_counts_takes_each_seeds_latest_evaluation(tmp_path):
    a0 = fake_run(tmp_path, "a0", [0.1, 0.5, 0.3])  # 25k, 50k, 75k
    a1 = fake_run(tmp_path, "a1", [0.2, 0.4])  # stopped at 50k
    table = markdown_at({"A": [a0, a1]}, "coverage_auc", [30_000, 75_000, 100_000])
    row = table.splitlines()[2]
    assert row == "| A | 0.150 ± 0.050 | 0.300 ± 0.000 (1 of 2) | - |"
    batches = np.array([[50_176 * k, k] for k in range(1, 6)], dtype=float)  # "every 50k"
    assert value_at(batches, 250_000) == 5 and np.isnan(value_at(batches, 300_000))
    main(["--out", str(tmp_path / "abl"), f"A={a0},{a1}", "--at", "30000"])
    assert "0.150 ± 0.050" in (tmp_path / "abl_coverage_auc.md").read_text()


def test_the_largest_drop_counts_from_the_first_evaluation_at_the_level():
    curve = np.array([[1, 0.30], [2, 0.20], [3, 0.60], [4, 0.55], [5, 0.70], [6, 0.62]])
    assert largest_drop(curve) == pytest.approx(0.10)  # 0.30 -> 0.20
    assert largest_drop(curve, level=0.5) == pytest.approx(0.08)  # 0.70 -> 0.62
    assert largest_drop(curve[:3], level=0.5) == 0.0
    assert np.isnan(largest_drop(curve, level=0.9))  # never reached


def test_cli_writes_plots_and_tables(tmp_path, capsys):
    a0 = fake_run(tmp_path, "a0", [0.1, 0.5])
    main(["--out", str(tmp_path / "out" / "abl"), f"A={a0}", "--level", "coverage_auc=0.3"])
    assert (tmp_path / "out" / "abl_coverage_auc.png").stat().st_size > 0
    assert "| A | 1 | 50,000 | 0.500" in (tmp_path / "out" / "abl_coverage_200.md").read_text()
    train = tmp_path / "a0" / "dqn" / "scalars" / "train"
    train.mkdir()
    (train / "q_taken.csv").write_text("frames,train/q_taken\n1024,0.5\n2048,1.5\n")
    main(["--out", str(tmp_path / "out" / "q"), "--also", "train/q_taken", f"A={a0}"])
    assert (tmp_path / "out" / "q_train_q_taken.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit, match="METRIC=VALUE"):
        main(["--out", str(tmp_path / "x"), f"A={a0}", "--level", "auc=0.3"])


def test_a_run_without_evaluations_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="no evaluation log at .*nothing"):
        read_curve(tmp_path / "nothing", "coverage_auc")


def test_a_resumed_run_joins_its_segments(tmp_path):
    first = fake_run(tmp_path, "a", [0.1, 0.2])  # 25k, 50k
    path = tmp_path / "a_resumed" / "dqn" / "scalars" / "eval"
    path.mkdir(parents=True)
    (path / "coverage_auc.csv").write_text("50000,0.3\n75000,0.4\n")
    curve = read_curve(f"{first}+{tmp_path / 'a_resumed'}", "coverage_auc")
    assert curve.tolist() == [[25_000, 0.1], [50_000, 0.3], [75_000, 0.4]]


def test_a_run_before_its_first_evaluation_says_so(tmp_path):
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / "dqn" / "scalars" / "train").mkdir(parents=True)
    with pytest.raises(SystemExit, match="nothing to plot: .*not reached its first evaluation"):
        main(["--out", str(tmp_path / "out"), str(run)])
    assert not (tmp_path / "out_coverage_auc.png").exists()


def test_a_bare_run_directory_with_headed_logs_is_read(tmp_path):
    run = fake_run(tmp_path, "run", [0.2, 0.4])
    for name in ("coverage_auc", "coverage_200"):
        path = tmp_path / "run" / "dqn" / "scalars" / "eval" / f"{name}.csv"
        path.write_text(f"frames,eval/{name}\n" + path.read_text())
    main(["--out", str(tmp_path / "abl"), run])
    assert "| run | 1 | 50,000 | 0.400" in (tmp_path / "abl_coverage_auc.md").read_text()
