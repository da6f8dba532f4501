"""Run the notebooks of notebooks/ as a reader would, and keep their committed outputs current.

    python tests/notebook_runner.py --write            # re-execute every notebook at the small size
    python tests/notebook_runner.py --write quickstart.ipynb

The notebooks are committed *with* the outputs of the small size (``MUBOT_NOTEBOOK_SIZE=small``:
short swims, tiny grids), so that a reader on GitHub sees every table and figure; the full size is
what a user runs.  Each notebook records in its metadata (``mubot_jax.code_sha256``) the digest of
the code its outputs came from: ``tests/test_notebooks.py`` re-executes each one, fails on a cell
error, and fails when the committed outputs are stale (code edited since, or a cell whose kinds of
output — figures, tables — differ from what the code now produces).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
SIZE = "small"
CELL_TIMEOUT_S = 600
FIGURE_DPI = 72
#: the metadata key under which a notebook records what its outputs were made from
META_KEY = "mubot_jax"


def code_digest(nb) -> str:
    """sha256 of the notebook's code cells' sources, in order (what the outputs depend on)."""
    sources = [c.source for c in nb.cells if c.cell_type == "code"]
    return hashlib.sha256(json.dumps(sources).encode()).hexdigest()


def output_kinds(nb) -> list:
    """Per code cell, the sorted kinds of its rich outputs (``execute_result``/``display_data`` with
    their MIME types, and errors): what a stale notebook would show differently.  Streams are left
    out: their text holds numbers of the machine that ran it."""
    kinds = []
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        k = set()
        for o in c.outputs:
            if o.output_type in ("execute_result", "display_data"):
                k |= {f"{o.output_type}:{m}" for m in o.get("data", {})}
            elif o.output_type == "error":
                k.add("error")
        kinds.append(sorted(k))
    return kinds


def check_kernel() -> str | None:
    """None when the ``python3`` kernel starts this interpreter, else why not."""
    from jupyter_client.manager import AsyncKernelManager

    cmd = AsyncKernelManager(kernel_name="python3").format_kernel_cmd()
    if cmd and os.path.realpath(cmd[0]) == os.path.realpath(sys.executable):
        return None
    return (f"the python3 kernel would start {cmd[:1]}, not this interpreter {sys.executable}; "
            "a user-level kernelspec shadows the one ipykernel installs here")


def execute(name: str, workdir: Path):
    """Notebook ``name`` (a file of notebooks/) with its outputs cleared and re-executed at the
    small size in ``workdir``: a fresh ``python3`` kernel of this interpreter, JAX's default
    float32, matplotlib's inline backend.  Raises ``nbclient``'s ``CellExecutionError`` on the
    first failing cell."""
    import nbclient
    import nbformat

    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for c in nb.cells:
        if c.cell_type == "code":
            c.outputs, c.execution_count = [], None
    saved = {k: os.environ.get(k) for k in ("MUBOT_NOTEBOOK_SIZE", "MPLBACKEND", "JAX_ENABLE_X64", "MATPLOTLIBRC")}
    os.environ["MUBOT_NOTEBOOK_SIZE"] = SIZE
    os.environ.pop("MPLBACKEND", None)  # the test process's Agg is not a reader's backend
    os.environ.pop("JAX_ENABLE_X64", None)
    # figures at 72 dpi (matplotlib's default is 100): the committed outputs stay about half as large
    rc = Path(workdir) / "matplotlibrc"
    rc.write_text(f"figure.dpi: {FIGURE_DPI}\n")
    os.environ["MATPLOTLIBRC"] = str(rc)
    try:
        # the client owns its kernel manager, so it shuts the kernel down when the notebook ends
        client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                         resources={"metadata": {"path": str(workdir)}})
        client.execute()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return nb


def finish(nb):
    """``nb`` as committed: the run's timings dropped (they change every run), what the outputs
    were made from recorded."""
    for c in nb.cells:
        c.metadata.pop("execution", None)
    nb.metadata[META_KEY] = {"size": SIZE, "code_sha256": code_digest(nb)}
    return nb


def main(argv=None) -> int:
    import nbformat

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--write", action="store_true", help="re-execute and write the notebooks back")
    parser.add_argument("names", nargs="*", help="notebook file names (default: all)")
    args = parser.parse_args(argv)
    if not args.write:
        parser.error("nothing to do: give --write")
    why = check_kernel()
    if why:
        print(why, file=sys.stderr)
        return 2
    names = args.names or sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            nb = finish(execute(name, Path(tmp)))
        nbformat.write(nb, NOTEBOOKS / name)
        size = (NOTEBOOKS / name).stat().st_size
        print(f"wrote notebooks/{name} ({size / 1024:.0f} KiB)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
