"""The notebooks in notebooks/ run top to bottom.

Each notebook is executed with nbclient in a fresh ``python3`` kernel of this interpreter, at
``MUBOT_NOTEBOOK_SIZE=small`` (short swims, tiny grids and batches), in a temporary working
directory; any cell error fails the test. The kernel is a separate process: it runs in JAX's
default float32, not in the float64 that ``conftest.py`` sets for this process, and with
matplotlib's inline backend as for a user.

The notebooks take a minute or so each, mostly compiling, so they are split over two files, which
the test run's two workers can run at the same time (``--dist loadfile``): this one runs the two
forward notebooks, ``test_notebooks_gradient.py`` the two whose gradients are the slowest to
compile.  The small size swims NoA 1 where a notebook's NoA is free (its gradient compiles about
30 % faster than NoA 2's) and draws its animations at 10 frames per second.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
from jupyter_client.manager import AsyncKernelManager  # noqa: E402  (installed with nbclient)

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
FORWARD = ("quickstart.ipynb", "ca_cp_sensitivity.ipynb")
GRADIENT = ("differentiable_gaits.ipynb", "codesign.ipynb")  # run by test_notebooks_gradient.py
CELL_TIMEOUT_S = 600


def _check_kernel() -> None:
    """The ``python3`` kernel must start this very interpreter."""
    cmd = AsyncKernelManager(kernel_name="python3").format_kernel_cmd()
    if not (cmd and os.path.realpath(cmd[0]) == os.path.realpath(sys.executable)):
        pytest.fail(f"the python3 kernel would start {cmd[:1]}, not this interpreter {sys.executable}; "
                    "a user-level kernelspec shadows the one ipykernel installs here")


def test_every_notebook_is_tested():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(FORWARD + GRADIENT)


def run_small(name, tmp_path, monkeypatch):
    """Run notebook ``name`` at the small size in ``tmp_path``; fail on any cell error."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in nb.cells:  # committed without outputs (no bulky outputs in git)
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{name}: commit it with outputs cleared"
    monkeypatch.setenv("MUBOT_NOTEBOOK_SIZE", "small")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # conftest sets Agg for this process only
    monkeypatch.delenv("JAX_ENABLE_X64", raising=False)
    monkeypatch.chdir(tmp_path)
    _check_kernel()
    # the client owns its kernel manager, so it shuts the kernel down when the notebook ends (a
    # manager passed in is left running: four idle kernels of ~1.2 GB each by the last notebook)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors


@pytest.mark.slow
@pytest.mark.parametrize("name", FORWARD)
def test_notebook_runs_small(name, tmp_path, monkeypatch):
    run_small(name, tmp_path, monkeypatch)
