"""The two gradient notebooks run top to bottom (``test_notebooks.py`` says how, and why they are a
file of their own)."""

from __future__ import annotations

import pytest

from test_notebooks import GRADIENT, run_small


@pytest.mark.slow
@pytest.mark.parametrize("name", GRADIENT)
def test_notebook_runs_small(name, tmp_path, monkeypatch):
    run_small(name, tmp_path, monkeypatch)
