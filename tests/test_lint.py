"""The code keeps the lint rules of pyproject.toml's ``[tool.ruff]`` (ruff finds nothing), and the test
run keeps its file order."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff") or shutil.which("ruff", path=str(Path(sys.executable).parent))
    assert ruff is not None, "ruff is not installed: pip install -e '.[test]' installs it"
    run = subprocess.run([ruff, "check", "--no-cache", "mubot_jax", "tests", "benchmarks"], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


def test_the_longest_test_files_start_first(pytestconfig):
    """conftest.py's LONGEST_FIRST names files that exist, and reaches xdist's scheduler: with
    ``--dist loadfile`` its default reorders the files by their number of tests instead."""
    from conftest import LONGEST_FIRST

    assert all((ROOT / "tests" / name).is_file() for name in LONGEST_FIRST)
    if pytestconfig.getoption("dist", "no") in ("loadfile", "loadscope"):
        assert pytestconfig.getoption("loadscopereorder") is False, "add --no-loadscope-reorder to addopts"
