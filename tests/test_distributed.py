"""One study over several processes (``mubot_jax.distributed``, docs/scaling.md), on this machine:
two local CPU processes joined by JAX's multi-controller runtime (gloo collectives) run a tiny
sweep and a tiny explore and give the one-process results; a process killed mid-run ends the other
with one line within seconds, and rerunning the same launch finishes the study identically;
processes started with different settings are refused naming the process.

Each process gets one CPU device (``--xla_force_host_platform_device_count=1``), so that two
processes lay a batch out over two devices exactly as one process of the CLI does on these two
cores: the EPHE updates run the same per-device programs and the search states are identical bit
for bit; the analysis of the optimum, which process 0 runs on its own single device, agrees with
the one-process analysis (two devices) to float32 noise (:data:`RTOL`; the largest difference is
printed, docs/scaling.md quotes it).
"""

from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

TINY = ["--noa", "1", "--stiffness", "H", "--hm", "4", "--repeats", "1", "--rollouts", "4", "--elite", "2",
        "--duration", "0.4", "--window", "0.2", "--no-progress", "--no-refine"]
TINY_EXPLORE = ["--grid", "noa=1", "--grid", "stiffness=0.03125,0.0625", "--grid", "hm=HM-4", "--repeats", "1",
                "--updates", "3", "--rollouts", "4", "--elite", "2", "--duration", "0.4", "--window", "0.2",
                "--no-progress", "--no-refine"]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _env(devices: int):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != "XLA_FLAGS"}
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return env


def _launch(argv, n=2, port=None, ids=None):
    """Start ``mubot-jax ARGV`` as processes ``ids`` (default all) of an ``n``-process study."""
    port = port or _port()
    return [subprocess.Popen([sys.executable, "-m", "mubot_jax.cli", "--coordinator", f"localhost:{port}",
                              "--num-processes", str(n), "--process-id", str(i), *argv],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(1))
            for i in (ids if ids is not None else range(n))]


def _finish(procs, timeout=600):
    out = []
    for p in procs:
        o, e = p.communicate(timeout=timeout)
        out.append((p.returncode, o, e))
    return out


def _one_process(argv):
    res = subprocess.run([sys.executable, "-m", "mubot_jax.cli", *argv], capture_output=True, text=True,
                         env=_env(2), timeout=600)
    assert res.returncode == 0, res.stderr
    return res


def _files(folder, names):
    return {n: (folder / n).read_bytes() for n in names}


@pytest.fixture(scope="module")
def one_process_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("one") / "sweep"
    _one_process(["sweep", *TINY, "--updates", "3", "--out", str(out)])
    return out


SWEEP_FILES = ("results.csv", "cases/noa1_H_HM-4.json")
#: the analysis of the optimum (process 0 alone, on its own devices) agrees with the one-process
#: run's to float32 noise: a batch laid out over one device instead of two
RTOL = 1e-5


def _largest_difference(a, b, path="") -> float:
    """The largest relative difference between two JSON values of the same shape (AssertionError
    where their structure or a non-number differs)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        return max([_largest_difference(a[k], b[k], f"{path}.{k}") for k in a] or [0.0])
    if isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        return max([_largest_difference(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b))] or [0.0])
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        if a == b or (a != a and b != b):
            return 0.0
        return abs(a - b) / max(abs(a), abs(b))
    assert a == b, (path, a, b)
    return 0.0


def _same_study(one, two, records) -> float:
    """The EPHE checkpoints' search states identical; results.csv and the records equal to
    :data:`RTOL` (the same text where they are not numbers); returns the largest relative difference."""
    import json

    rows = [list(csv.DictReader((f / "results.csv").open())) for f in (one, two)]
    worst = _largest_difference([{k: _number(v) for k, v in r.items()} for r in rows[0]],
                                [{k: _number(v) for k, v in r.items()} for r in rows[1]])
    for ck in sorted((one / "checkpoints").glob("noa*.npz")):
        with np.load(ck) as a, np.load(two / "checkpoints" / ck.name) as b:
            for k in a.files:
                if k.startswith("state_") or k in ("updates_done", "search_keys", "curve_max_reward"):
                    assert np.array_equal(a[k], b[k], equal_nan=True), (ck.name, k)
    worst = max([worst, *(_largest_difference(json.loads((one / r).read_text()), json.loads((two / r).read_text()))
                          for r in records)])
    assert worst <= RTOL, worst
    print(f"largest relative difference of the analysed results: {worst:.2g}")
    return worst


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def test_two_processes_give_the_one_process_sweep(one_process_sweep, tmp_path):
    out = tmp_path / "two"
    runs = _finish(_launch(["sweep", *TINY, "--updates", "3", "--out", str(out)]))
    assert [r[0] for r in runs] == [0, 0], runs
    _same_study(one_process_sweep, out, ["cases/noa1_H_HM-4.json"])
    assert "Claims scorecard" in runs[0][1]  # the writer reports
    assert "process 1 of 2 done; process 0 wrote the results to" in runs[1][1]


def test_two_processes_give_the_one_process_explore(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    _one_process(["explore", *TINY_EXPLORE, "--out", str(one)])
    runs = _finish(_launch(["explore", *TINY_EXPLORE, "--out", str(two)]))
    assert [r[0] for r in runs] == [0, 0], runs
    points = sorted(p.relative_to(one).as_posix() for p in (one / "points").iterdir())
    assert points == sorted(p.relative_to(two).as_posix() for p in (two / "points").iterdir())
    _same_study(one, two, points)


def test_processes_with_other_settings_are_refused_naming_the_process(tmp_path):
    port = _port()
    a = _launch(["sweep", *TINY, "--updates", "3", "--out", str(tmp_path / "s")], port=port, ids=[0])
    b = _launch(["sweep", *TINY, "--updates", "4", "--out", str(tmp_path / "s")], port=port, ids=[1])
    runs = _finish(a + b, timeout=300)
    for code, _, err in runs:
        lines = [ln for ln in err.strip().splitlines() if "error" in ln]
        assert code == 2 and len(lines) == 1 and "process 1 runs other sweep settings than process 0" in lines[0], err
    assert not (tmp_path / "s").exists()  # refused before the writer made the folder


def test_a_killed_process_ends_the_other_at_once_and_the_rerun_finishes_identically(tmp_path):
    """SIGKILL of process 1 mid-run: process 0 ends within seconds with one line (no hang on the
    collective, no abort's stack trace); the same launch again resumes from the last checkpoint to
    the bytes of an uninterrupted two-process run."""
    argv = ["sweep", *TINY, "--updates", "40"]
    whole = tmp_path / "whole"
    assert [r[0] for r in _finish(_launch([*argv, "--out", str(whole)]))] == [0, 0]
    out = tmp_path / "killed"
    procs = _launch([*argv, "--out", str(out)])
    ckpt = out / "checkpoints" / "noa1.npz"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (ckpt.is_file() and _updates(ckpt) >= 5):
        time.sleep(0.1)
    assert procs[0].poll() is None, "the sweep ended before the kill"
    procs[1].kill()
    killed = time.monotonic()
    code, _, err = _finish(procs[:1], timeout=120)[0]
    procs[1].wait()
    assert time.monotonic() - killed < 30, "the surviving process took more than 30 s to stop"
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not ln.startswith(("compiling", "the "))]
    assert code == 1 and lines and "another process of this study stopped" in lines[-1], err
    assert "Traceback" not in err and "Check failure" not in err, err
    assert 5 <= _updates(ckpt) < 40
    runs = _finish(_launch([*argv, "--out", str(out)]))
    assert [r[0] for r in runs] == [0, 0], runs
    names = (*SWEEP_FILES, "checkpoints/noa1.npz")
    assert _files(out, names) == _files(whole, names)


def _updates(ckpt) -> int:
    try:
        with np.load(ckpt) as z:
            return int(z["updates_done"])
    except Exception:  # noqa: BLE001 - mid-write (atomic rename) or not yet there
        return 0
