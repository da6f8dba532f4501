"""What made a results folder: the package, JAX, NumPy and Python versions, and the commit.

Every study writes :func:`software` into its folder — into ``settings.json`` when it creates the
folder and into ``finished.json`` when it analyses it — and ``summary.md`` ends with
:func:`software_markdown`, so that a number can be traced to the code that computed it.  The versions
come from the installed distributions (nothing is imported: this module loads without JAX); the
commit is read from git when the package runs from a git checkout, with ``modified`` when tracked
files differ from it, and is absent otherwise (an installed wheel, or no git on the path).

The record is kept apart from the settings and their digest: a folder started by one version and
continued by another is still the same study (the digests of the settings decide that).
"""

from __future__ import annotations

import functools
import json
import platform
import subprocess
from importlib import metadata
from pathlib import Path

#: the distributions whose versions a record lists, in this order
DISTRIBUTIONS = ("mubot-jax", "jax", "jaxlib", "numpy")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git(root: Path, *args: str) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def commit(root: Path | None = None) -> dict | None:
    """``{"commit": sha, "modified": bool}`` of the git checkout the package (or ``root``) lies
    in, or None when it lies in none."""
    root = Path(__file__).resolve().parent.parent if root is None else Path(root)
    top = _git(root, "rev-parse", "--show-toplevel")
    # only the package's own checkout: a wheel installed inside some other repository is not it
    if top is None or not (Path(top) / "mubot_jax" / "provenance.py").is_file():
        return None
    sha = _git(root, "rev-parse", "HEAD")
    if not sha:
        return None
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    return {"commit": sha, "modified": bool(status)}


@functools.cache
def _software() -> tuple:
    rec = {dist.replace("-", "_"): _version(dist) for dist in DISTRIBUTIONS}
    rec["python"] = platform.python_version()
    rec.update(commit() or {})
    return tuple(rec.items())


def software() -> dict:
    """This process's record (a new dict each call; git is asked once per process):
    ``{"mubot_jax": "0.1.0", "jax": …, "jaxlib": …, "numpy": …, "python": "3.11.7",
    "commit": sha, "modified": bool}``, the commit's keys only when known."""
    return dict(_software())


def software_line(rec: dict | None) -> str:
    """The record as text: ``mubot-jax 0.1.0 (commit 1a2b3c4d5e, modified), JAX 0.10.2, jaxlib
    0.10.2, NumPy 2.4.6, Python 3.11.7``; "not recorded" for a folder from before records."""
    if not isinstance(rec, dict) or not rec:
        return "not recorded (the folder predates the record)"
    sha = rec.get("commit")
    where = f" (commit {str(sha)[:10]}{', modified' if rec.get('modified') else ''})" if sha else ""
    parts = [f"mubot-jax {rec.get('mubot_jax') or '?'}{where}"]
    parts += [f"{name} {rec[key]}" for key, name in (("jax", "JAX"), ("jaxlib", "jaxlib"), ("numpy", "NumPy"),
                                                    ("python", "Python")) if rec.get(key)]
    return ", ".join(parts)


def folder_software(out) -> dict | None:
    """The record of the software that created results folder ``out`` (its ``settings.json``), or
    None when the folder has none."""
    try:
        rec = json.loads((Path(out) / "settings.json").read_text()).get("software")
    except (OSError, ValueError, AttributeError):
        return None
    return rec if isinstance(rec, dict) else None


def software_markdown(out) -> list[str]:
    """The last section of a folder's ``summary.md``: what created the folder and what drew it."""
    return ["## Software", "",
            f"Folder created with {software_line(folder_software(out))}; this report drawn with "
            f"{software_line(software())} (`settings.json` and `finished.json` keep the records).", ""]


__all__ = ["DISTRIBUTIONS", "commit", "folder_software", "software", "software_line", "software_markdown"]
