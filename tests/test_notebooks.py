"""The notebooks in notebooks/ run top to bottom, and their committed outputs are current.

Each notebook is committed with the outputs of the small size (``MUBOT_NOTEBOOK_SIZE=small``: short
swims, tiny grids and batches), written by ``python tests/notebook_runner.py --write``.  The test
re-executes it the same way (``tests/notebook_runner.py``: nbclient, a fresh ``python3`` kernel of
this interpreter, JAX's default float32 rather than the float64 ``conftest.py`` sets for this
process, matplotlib's inline backend as for a user; compiled without XLA's backend optimisation,
as the test processes are), fails on any cell error, and fails when the
committed outputs are stale: the code changed since they were made (the digest in the notebook's
metadata), or a cell now shows other kinds of output (a figure, a table) than the committed one.

The notebooks take a minute or so each, mostly compiling, so they are split over two files, which
the test run's two workers can run at the same time (``--dist loadfile``): this one runs the two
forward notebooks, ``test_notebooks_gradient.py`` the two whose gradients are the slowest to
compile.  The small size swims NoA 1 where a notebook's NoA is free (its gradient compiles about
30 % faster than NoA 2's) and draws its animations at 10 frames per second.
"""

from __future__ import annotations

import os

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

from conftest import suite_xla_flags  # noqa: E402
from notebook_runner import META_KEY, NOTEBOOKS, SIZE, check_kernel, code_digest, execute, output_kinds  # noqa: E402

FORWARD = ("quickstart.ipynb", "ca_cp_sensitivity.ipynb")
GRADIENT = ("differentiable_gaits.ipynb", "codesign.ipynb")  # run by test_notebooks_gradient.py
REFRESH = "rerun `python tests/notebook_runner.py --write {name}` and commit the result"


def test_every_notebook_is_tested():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(FORWARD + GRADIENT)


def test_every_notebook_is_committed_with_the_outputs_of_its_code():
    """Cheap half of the check, without a kernel: every code cell ran, in order, from this code."""
    for p in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(p, as_version=4)
        counts = [c.execution_count for c in nb.cells if c.cell_type == "code"]
        assert counts == list(range(1, len(counts) + 1)), f"{p.name}: not run top to bottom; " + REFRESH.format(name=p.name)
        made = nb.metadata.get(META_KEY, {})
        assert made.get("size") == SIZE and made.get("code_sha256") == code_digest(nb), \
            f"{p.name}: its outputs are not those of its code; " + REFRESH.format(name=p.name)
        assert any(o.output_type == "display_data" for c in nb.cells if c.cell_type == "code" for o in c.outputs), \
            f"{p.name}: no figure among its outputs"
        assert p.stat().st_size < 1_500_000, f"{p.name}: {p.stat().st_size} bytes; keep the small size small"


def run_small(name, tmp_path, monkeypatch):
    """Run notebook ``name`` at the small size in ``tmp_path``; fail on any cell error, or when
    the committed outputs are not what its code now produces."""
    why = check_kernel()
    if why:
        pytest.fail(why)
    monkeypatch.chdir(tmp_path)
    # the kernel compiles as this test process does (conftest.py: XLA's backend optimisation off,
    # the same HLO): what is checked here is that every cell runs and shows the kinds of output
    # committed, which the committed outputs (written at the users' build) do not tie to the bits
    flags = suite_xla_flags()
    if flags:
        monkeypatch.setenv("XLA_FLAGS", " ".join(filter(None, [os.environ.get("XLA_FLAGS", ""), *flags])))
    committed = nbformat.read(NOTEBOOKS / name, as_version=4)
    nb = execute(name, tmp_path)  # raises CellExecutionError on the first failing cell
    assert not [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    now, then = output_kinds(nb), output_kinds(committed)
    stale = [i for i, (a, b) in enumerate(zip(now, then)) if a != b]
    assert not stale and len(now) == len(then), \
        f"{name}: code cell(s) {stale} now show {[now[i] for i in stale]}, the committed {[then[i] for i in stale]}; " \
        + REFRESH.format(name=name)


@pytest.mark.slow
@pytest.mark.parametrize("name", FORWARD)
def test_notebook_runs_small(name, tmp_path, monkeypatch):
    run_small(name, tmp_path, monkeypatch)
