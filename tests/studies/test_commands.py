"""Every study runs as ``python -m explore.studies.<name>``."""

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import explore.studies

STUDIES = sorted(
    path.stem
    for path in Path(explore.studies.__file__).parent.glob("*.py")
    if path.stem != "__init__"
)


def test_the_studies_package_holds_the_lookahead_and_the_hint_agreement():
    assert {"lookahead", "hint_agreement"} <= set(STUDIES)


@pytest.mark.parametrize("name", STUDIES)
def test_each_study_prints_its_usage(name):
    done = subprocess.run(
        [sys.executable, "-m", f"explore.studies.{name}", "--help"],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    summary = importlib.import_module(f"explore.studies.{name}").__doc__.splitlines()[0]
    assert done.stdout.startswith("usage: ")
    assert " ".join(summary.split()) in " ".join(done.stdout.split())
