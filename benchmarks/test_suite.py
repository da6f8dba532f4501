"""How long the test suite takes, and where the time goes.

Runs the README's test command (``python -m pytest -q``, so two xdist workers and a fresh, cold
compilation cache: tests/conftest.py) from the repository root, with a JUnit report and a plugin
that logs JAX's compile events (``benchmarks/_compile_log.py``), then prints: the machine, the load
average before and after (a loaded machine makes every number here larger), wall and CPU time,
the test counts, the ten slowest tests, the slowest files and how much of the test processes' time
went to tracing, lowering and XLA compiling.  The compile log covers the pytest processes only;
CLI subprocesses and notebook kernels compile on their own.

Usage (from the repository root, in the venv of ``pip install -e ".[test]"``)::

    python benchmarks/test_suite.py                  # the whole suite, as the README runs it
    python benchmarks/test_suite.py --json t.json    # also keep the numbers
    python benchmarks/test_suite.py -- -n 0 tests/test_physics.py   # extra pytest arguments
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import banner  # found through the sys.path entry above

ROOT = Path(__file__).resolve().parent.parent


def _tests(junit: Path) -> list[dict]:
    rows = []
    for case in ET.parse(junit).iter("testcase"):
        outcome = "passed"
        for child in case:
            if child.tag in ("failure", "error"):
                outcome = "failed"
            elif child.tag == "skipped":
                outcome = "skipped"
        parts = case.get("classname", "").split(".")  # tests.test_x, or tests.test_x.TestClass
        module = [p for p in parts if not p[:1].isupper()]
        test = "::".join(parts[len(module):] + [case.get("name", "")])
        rows.append({"id": f"{'/'.join(module)}.py::{test}", "file": module[-1] + ".py",
                     "seconds": float(case.get("time", 0.0)), "outcome": outcome})
    return rows


def _compile_events(folder: Path) -> list[list]:
    rows = []
    for path in sorted(folder.glob("*.json")):
        rows += json.loads(path.read_text())
    return rows


def summarise(tests: list[dict], events: list[list], top: int = 10) -> dict:
    """The report's numbers from the JUnit rows and the compile log (tests/test_suite_timing.py)."""
    counts = collections.Counter(t["outcome"] for t in tests)
    files = collections.defaultdict(float)
    for t in tests:
        files[t["file"]] += t["seconds"]
    per_kind = collections.defaultdict(float)
    per_test = collections.defaultdict(float)
    for test, kind, _, seconds in events:
        per_kind[kind] += seconds
        if kind != "cache read":
            per_test[test] += seconds
    return {
        "counts": dict(counts),
        "test_seconds": sum(t["seconds"] for t in tests),
        "slowest": [(t["id"], t["seconds"]) for t in sorted(tests, key=lambda t: -t["seconds"])[:top]],
        "files": sorted(files.items(), key=lambda kv: -kv[1]),
        "compile_seconds": dict(per_kind),
        "compile_by_test": sorted(per_test.items(), key=lambda kv: -kv[1])[:top],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    parser.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = parser.parse_args(argv)

    print(banner())
    print("load average before:", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    with tempfile.TemporaryDirectory(prefix="mubot-test-suite-") as tmp:
        junit, log = Path(tmp) / "junit.xml", Path(tmp) / "compile"
        log.mkdir()
        cmd = [sys.executable, "-m", "pytest", "-q", f"--junitxml={junit}", "-p", "_compile_log", *args.pytest_args]
        env = dict(os.environ, MUBOT_COMPILE_LOG_DIR=str(log),
                   PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT / "benchmarks"), os.environ.get("PYTHONPATH")])))
        print("command:", " ".join(cmd[1:]), flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env=env, check=False, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        tail = proc.stdout.strip().splitlines()[-1:] if proc.stdout.strip() else []
        if not junit.exists():
            print(proc.stdout[-4000:], proc.stderr[-4000:], sep="\n")
            return proc.returncode or 1
        report = summarise(_tests(junit), _compile_events(log))
    print("load average after: ", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    report.update(wall_seconds=wall, user_seconds=usage.ru_utime, system_seconds=usage.ru_stime,
                  returncode=proc.returncode, pytest_summary=tail[0] if tail else "")
    print(f"pytest: {report['pytest_summary']} (exit {proc.returncode})")
    print(f"wall {wall / 60:.1f} min ({wall:.0f} s); CPU user {usage.ru_utime:.0f} s, system {usage.ru_stime:.0f} s; "
          f"sum of the tests' own times {report['test_seconds']:.0f} s over the workers")
    print("\nten slowest tests (setup + call + teardown, s):")
    for name, seconds in report["slowest"]:
        print(f"  {seconds:7.1f}  {name}")
    print("\nslowest files (sum of their tests, s):")
    for name, seconds in report["files"][:12]:
        print(f"  {seconds:7.1f}  {name}")
    c = report["compile_seconds"]
    print(f"\nin the pytest processes: tracing {c.get('trace', 0):.0f} s, lowering {c.get('lower', 0):.0f} s, "
          f"XLA compiling {c.get('compile', 0):.0f} s, cache reads {c.get('cache read', 0):.0f} s")
    print("tests with the most trace + lower + compile (s):")
    for name, seconds in report["compile_by_test"]:
        print(f"  {seconds:7.1f}  {name}")
    if proc.returncode:
        print("\n" + proc.stdout[-3000:])
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
