"""The notebooks in notebooks/ run top to bottom.

Each notebook is executed with nbclient in a fresh ``python3`` kernel of this interpreter, at
``MUBOT_NOTEBOOK_SIZE=small`` (short swims, tiny grids and batches), in a temporary working
directory; any cell error fails the test. The kernel is a separate process: it runs in JAX's
default float32, not in the float64 that ``conftest.py`` sets for this process, and with
matplotlib's inline backend as for a user. Measured on the shared 2-core development VM:
quickstart 30 s, ca_cp_sensitivity 81 s, differentiable_gaits 74 s (compilation included);
codesign 161 s (2026-12-17, under a load of about 4).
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
NAMES = ("quickstart.ipynb", "ca_cp_sensitivity.ipynb", "differentiable_gaits.ipynb", "codesign.ipynb")
CELL_TIMEOUT_S = 600


def _kernel_manager() -> AsyncKernelManager:
    """A manager for the ``python3`` kernel, checked to start this very interpreter."""
    km = AsyncKernelManager(kernel_name="python3")
    cmd = km.format_kernel_cmd()
    if not (cmd and os.path.realpath(cmd[0]) == os.path.realpath(sys.executable)):
        pytest.fail(f"the python3 kernel would start {cmd[:1]}, not this interpreter {sys.executable}; "
                    "a user-level kernelspec shadows the one ipykernel installs here")
    return km


def test_every_notebook_is_tested():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_small(name, tmp_path, monkeypatch):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in nb.cells:  # committed without outputs (no bulky outputs in git)
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{name}: commit it with outputs cleared"
    monkeypatch.setenv("MUBOT_NOTEBOOK_SIZE", "small")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # conftest sets Agg for this process only
    monkeypatch.delenv("JAX_ENABLE_X64", raising=False)
    monkeypatch.chdir(tmp_path)
    client = nbclient.NotebookClient(nb, km=_kernel_manager(), timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
