"""The test-suite report of benchmarks/test_suite.py: counts, the slowest tests and files, and the
compile seconds per kind and per test (a persistent-cache read is not compile work of the test)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "test_suite.py"
_spec = importlib.util.spec_from_file_location("test_suite_benchmark", _PATH)
ts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ts)


def _row(test, seconds, outcome="passed"):
    return {"id": f"tests/{test}", "file": test.split("::")[0], "seconds": seconds, "outcome": outcome}


def test_summary_ranks_tests_and_files_and_splits_compile_time_by_kind():
    tests = [_row("test_a.py::x", 3.0), _row("test_a.py::y", 1.0), _row("test_b.py::z", 2.5, "skipped"),
             _row("test_b.py::w", 0.5, "failed")]
    events = [["tests/test_a.py::x", "trace", "jit(f)", 0.5], ["tests/test_a.py::x", "compile", "jit(f)", 2.0],
              ["tests/test_b.py::z", "cache read", "jit(f)", 0.25], ["tests/test_b.py::z", "lower", "jit(f)", 0.125]]
    r = ts.summarise(tests, events, top=2)
    assert r["counts"] == {"passed": 2, "skipped": 1, "failed": 1}
    assert r["test_seconds"] == pytest.approx(7.0)
    assert r["slowest"] == [("tests/test_a.py::x", 3.0), ("tests/test_b.py::z", 2.5)]
    assert r["files"] == [("test_a.py", 4.0), ("test_b.py", 3.0)]
    assert r["compile_seconds"] == {"trace": 0.5, "compile": 2.0, "cache read": 0.25, "lower": 0.125}
    assert r["compile_by_test"] == [("tests/test_a.py::x", 2.5), ("tests/test_b.py::z", 0.125)]


def test_junit_rows_carry_outcome_and_file(tmp_path):
    junit = tmp_path / "j.xml"
    junit.write_text('<testsuites><testsuite><testcase classname="tests.test_a" name="t1" time="1.5"/>'
                     '<testcase classname="tests.test_a" name="t2" time="0.5"><skipped/></testcase>'
                     '<testcase classname="tests.test_b" name="t3" time="2"><failure/></testcase>'
                     '<testcase classname="tests.test_b.TestK" name="t4[x]" time="1"/></testsuite></testsuites>')
    rows = ts._tests(junit)
    assert [(r["id"], r["file"], r["seconds"], r["outcome"]) for r in rows] == [
        ("tests/test_a.py::t1", "test_a.py", 1.5, "passed"), ("tests/test_a.py::t2", "test_a.py", 0.5, "skipped"),
        ("tests/test_b.py::t3", "test_b.py", 2.0, "failed"), ("tests/test_b.py::TestK::t4[x]", "test_b.py", 1.0, "passed")]
