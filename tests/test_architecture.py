"""The package is layered (docs/architecture.md): cli → commands → campaign → presentation → study →
optimise → physics → xla, trace_cache, distributed → the ground floor (defaults, checks, io, provenance, trajectory_file).
Every import of a package module must point to the same layer or one below it, the module graph
must have no cycle, EPHE must not know the simulator, and no module may use another module's
private names.  Checked on the source (imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mubot_jax"
#: the floors, bottom to top; the ground floor's modules (no JAX) may import each other
LAYERS = [("defaults", "checks", "io", "provenance", "trajectory_file"), ("xla", "trace_cache", "distributed"), ("physics",), ("optimise",), ("study",),
          ("presentation",), ("campaign",), ("commands",), ("cli",)]


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path):
    """(imported module, names, line) for every import of a mubot_jax module in ``path``."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "mubot_jax":
                continue
            names = [a.name for a in node.names]
            # "from . import x, y" imports submodules: every one of them (the rest are names of target)
            subs = [n for n in names if (ROOT.parent / (f"{target}.{n}".replace(".", "/") + ".py")).exists()
                    or (ROOT.parent / f"{target}.{n}".replace(".", "/")).is_dir()]
            for n in subs:
                yield f"{target}.{n}", [], node.lineno
            rest = [n for n in names if n not in subs]
            if rest or not subs:
                yield target, rest, node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "mubot_jax":
                    yield a.name, [], node.lineno


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return -1  # the package root (re-exports only)
    for i, floor in enumerate(LAYERS):
        if parts[1] in floor:
            return i
    raise ValueError(f"{module} is in no layer of tests/test_architecture.py's LAYERS")


MODULES = sorted(p for p in ROOT.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for p in MODULES:
        name = _module_name(p)
        if name != "mubot_jax":
            _layer(name)  # ValueError if a module sits outside the layers


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_imports_point_down_and_use_public_names(path):
    me = _module_name(path)
    for target, names, line in _imports(path):
        if me == "mubot_jax":
            continue  # the root re-exports the public API of the layers
        if target == "mubot_jax" and names == ["__version__"]:
            continue  # the version string is the root's own (the CLI's --version)
        assert target != "mubot_jax", f"{me}:{line} imports the package root (import the layer module instead)"
        assert _layer(target) <= _layer(me), f"{me}:{line} imports {target}, a layer above it"
        if target.split(".")[:2] != me.split(".")[:2] or target == me:
            private = [n for n in names if n.startswith("_") and n != "__version__"]
            assert not private, f"{me}:{line} uses private names {private} of {target}"
    if me == "mubot_jax.optimise.ephe":
        assert not [t for t, _, _ in _imports(path) if ".physics" in t], "EPHE must not import the simulator"


def test_no_import_cycle():
    graph = {_module_name(p): {t for t, _, _ in _imports(p)} for p in MODULES}
    graph.pop("mubot_jax", None)
    for deps in graph.values():
        deps.discard("mubot_jax")
    state = {}

    def visit(m, stack):
        state[m] = "open"
        for d in graph.get(m, ()):
            if d not in graph:
                continue
            if state.get(d) == "open":
                raise AssertionError("import cycle: " + " → ".join(stack + [m, d]))
            if d not in state:
                visit(d, stack + [m])
        state[m] = "done"

    for m in graph:
        if m not in state:
            visit(m, [])


def test_the_settings_and_the_ground_floor_load_without_jax():
    """The command line builds and checks a study's settings before JAX loads: the ground floor,
    the protocol and model options, and the explore grid import no JAX; nor does reading a results
    folder back (``load_study``)."""
    import subprocess
    import sys

    code = ("import sys; import mubot_jax.defaults, mubot_jax.checks, mubot_jax.io, mubot_jax.trajectory_file, "
            "mubot_jax.provenance, mubot_jax.study.settings, mubot_jax.study.grid, mubot_jax.commands.study_args; "
            "mubot_jax.load_study('tests/data/explore_quick_flat_settings', frame=False); "
            "from mubot_jax.study.settings import SearchProtocol, ModelOptions; "
            "SearchProtocol.quick(rollouts=6); ModelOptions(pressure_planes='no_nose'); "
            "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith('jax.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT.parent).stdout
    assert out.strip() == "[]", out


# ---- docs/architecture.md's import table, generated from the source ----------------------------

DOC = ROOT.parent / "docs" / "architecture.md"
TABLE_BEGIN = "<!-- import table: generated by `python tests/test_architecture.py`; do not edit by hand -->"
TABLE_END = "<!-- end of the import table -->"


def import_table() -> str:
    """The module → imports table (package modules only, imports inside functions included),
    modules in floor order, bottom first."""
    rows = []
    for p in MODULES:
        me = _module_name(p)
        if p.name == "__init__.py":
            continue
        deps = {t for t, _, _ in _imports(p) if t != me and t != "mubot_jax"}
        deps = {d for d in deps if not (ROOT.parent / d.replace(".", "/")).is_dir()}  # subpackage inits: nothing
        key = (_layer(me), me)
        shown = sorted(deps, key=lambda d: (-_layer(d), d))
        rows.append((key, f"| `{me[len('mubot_jax.'):]}` | "
                          + (", ".join(f"`{d[len('mubot_jax.'):]}`" for d in shown) or "—") + " |"))
    lines = ["| module | imports (package modules; inside functions too) |", "| --- | --- |"]
    return "\n".join([TABLE_BEGIN, *lines, *(r for _, r in sorted(rows)), TABLE_END])


def _doc_table(text: str) -> str:
    start, end = text.find(TABLE_BEGIN), text.find(TABLE_END)
    assert start >= 0 and end > start, f"{DOC} lacks the generated import table's markers"
    return text[start:end + len(TABLE_END)]


def test_the_architecture_doc_shows_the_imports_of_the_code():
    """docs/architecture.md's import table is the one the source has (regenerate it with
    ``python tests/test_architecture.py``)."""
    assert _doc_table(DOC.read_text()) == import_table(), "docs/architecture.md's import table is stale"


if __name__ == "__main__":
    text = DOC.read_text()
    DOC.write_text(text.replace(_doc_table(text), import_table()))
    print(f"wrote the import table of {DOC}")
