"""The README's Python examples run as written and print what the README says they print; its
``train.py`` and ``eval.py`` commands compose their configs."""

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from explore.contract import FREE

README = Path(__file__).resolve().parents[1] / "README.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def example(marker: str) -> str:
    """The one example that contains ``marker``."""
    (code,) = [code for code in EXAMPLES if marker in code]
    return code


def run_example(marker: str) -> tuple[str, dict]:
    """Run :func:`example` ``marker``; return what it printed and the names it defined."""
    code = example(marker)
    namespace = {"__name__": "readme_example"}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, str(README), "exec"), namespace)
    return printed.getvalue(), namespace


def printed_numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"\d+\.\d+", text)]


def final_coverage(namespace: dict) -> torch.Tensor:
    """``[B]`` coverage at the last step, recounted from the rollout's beliefs: known free cells
    over the free cells of each row's map component (``MapSet.component_free_cells``)."""
    rollout, env = namespace["rollout"], namespace["env"]
    maps = getattr(env, "base_env", env).maps
    known_free = (rollout["next", "belief"][:, -1] == FREE).sum((-1, -2))
    return known_free / maps.component_free_cells[rollout["next", "map_index"][:, -1, 0]]


def check_shapes_match_the_comment(marker: str) -> None:
    """The example prints tensor shapes; its closing comment says which."""
    printed, namespace = run_example(marker)
    comment = example(marker).strip().splitlines()[-1].split("#")[1]
    claimed = re.findall(r"\[[\d, ]+\]", comment)
    shapes = re.findall(r"torch\.Size\((\[[\d, ]*\])\)", printed)
    assert shapes == claimed
    batch, steps = namespace["rollout"].shape
    assert all(s.startswith(f"[{batch}, {steps}, ") for s in shapes)


def test_every_example_is_checked_by_one_test_below():
    markers = [
        "procedural_mapset(16",
        "APFRewardTransform(",
        "load_policy",
        "MapSet.from_grids(",
        "SB3VecEnv(envs)",
    ]
    assert [sum(m in code for m in markers) for code in EXAMPLES] == [1] * len(EXAMPLES)


def test_simulator_example_prints_the_mean_final_coverage():
    printed, namespace = run_example("procedural_mapset(16")
    coverage = final_coverage(namespace)
    assert printed_numbers(printed) == pytest.approx([coverage.mean().item()], abs=5e-5)
    assert (coverage > 0).all() and (coverage < 1).all()


def test_transforms_example_prints_the_shapes_it_claims():
    check_shapes_match_the_comment("APFRewardTransform(")


def test_shipped_policy_example_prints_each_rows_final_coverage():
    printed, namespace = run_example("load_policy")
    coverage = final_coverage(namespace)
    assert printed_numbers(printed) == pytest.approx(coverage.tolist(), abs=5e-5)
    assert namespace["rollout"].shape == (2, 50)


@pytest.mark.slow
def test_stable_baselines3_example_trains_on_the_vector_env():
    printed, namespace = run_example("SB3VecEnv(envs)")
    claimed = example("SB3VecEnv(envs)").strip().splitlines()[-1].split("# ")[1]
    assert printed.strip() == claimed
    assert namespace["model"].num_timesteps >= 2048


def test_own_maps_example_explores_the_png_plan(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the example writes plan.png where it runs
    printed, namespace = run_example("MapSet.from_grids(")
    assert (tmp_path / "plan.png").is_file()
    grid, maps = namespace["grid"], namespace["maps"]
    assert (grid == FREE).sum() == 78 * 118 - 78 + 20  # floor less the wall, plus the doorway
    assert list(maps.names) == ["my_plan"]
    coverage = final_coverage(namespace)
    assert printed_numbers(printed) == pytest.approx(coverage.tolist(), abs=5e-5)
    assert (coverage > 0).all()


def readme_commands() -> list[tuple[str, str, list[str]]]:
    """Every ``train.py`` / ``eval.py`` command of the README's shell blocks: (its text, the
    config it composes, its ``key=value`` overrides)."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            scripts = [i for i, w in enumerate(words) if w in ("train.py", "eval.py")]
            if not scripts:
                continue
            args = words[scripts[0] + 1 :]
            name = "eval" if words[scripts[0]] == "eval.py" else "train"
            if "--config-name" in args:
                at = args.index("--config-name")
                name = args[at + 1]
                del args[at : at + 2]
            placeholder = re.compile(r"<[^>]+>")  # outputs/<run>/...: the user's own path
            commands.append((line.strip(), name, [placeholder.sub("X", a) for a in args]))
    return commands


def test_the_readme_shows_training_and_evaluation_commands():
    names = {name for _, name, _ in readme_commands()}
    assert {"train", "eval", "smoke", "hinted"} <= names


@pytest.mark.parametrize("command", readme_commands(), ids=lambda c: c[0][:80])
def test_every_readme_command_composes_its_config(command):
    """A renamed or misspelt key, a wrong type or a missing config fails Hydra's compose."""
    _, name, overrides = command
    with initialize_config_dir(config_dir=str(README.parent / "configs"), version_base="1.3"):
        cfg = compose(config_name=name, overrides=overrides)
    assert cfg.env is not None


def inline_overrides() -> list[str]:
    """The ``key=value`` settings the README's prose names with a literal value (not a
    placeholder such as ``PATH`` or ``<policy>``)."""
    prose = re.sub(r"```.*?```", "", README.read_text(), flags=re.S)
    found = re.findall(r"`(\+?[a-z_][a-z_.]*=[a-z0-9_.\-]+)`", prose)
    return sorted(set(found))


def composes(name: str, override: str) -> bool:
    with initialize_config_dir(config_dir=str(README.parent / "configs"), version_base="1.3"):
        try:
            compose(config_name=name, overrides=[override])
        except Exception:
            return False
    return True


def test_the_readme_names_settings_in_its_prose():
    assert {"model.action_mask=true", "env.planner_hint.enabled=true"} <= set(inline_overrides())


@pytest.mark.parametrize("override", inline_overrides())
def test_every_setting_the_readme_names_exists(override):
    assert any(composes(name, override) for name in ("train", "eval", "train_goal"))
