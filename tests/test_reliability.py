"""The fault and bad-input audit as tests: every bad input gets one line and its exit code before
any work; every damaged file read back is named with what is wrong; a second run on a folder is
refused while the first holds it; a full disk keeps the last good checkpoint and the rerun resumes
to the same result; a SIGKILL at any instant resumes bit-identically; an all-diverged sweep says
so and fails.  The inputs are data (``tests/fault_catalogue.py``), shared with the script that
writes ``docs/reliability.md``."""

from __future__ import annotations

import csv
import errno
import math
import os
import io
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fault_catalogue import (CLI_CASES, STATE_EDITS, TINY_SWEEP, api_cases, make_edit_folders, prepare_inputs,
                             rewrite_npz, run_state_edit, tiny_settings)
from mubot_jax.cli import is_compile_notice
from mubot_jax.cli import main as _main
from mubot_jax.io import LOCK_NAME, DamagedFile, FolderBusy, folder_lock
from mubot_jax.study.sweep import SweepSettings, run_sweep

TINY = tiny_settings()


def main(argv) -> int:
    """The CLI in-process, with argparse's exits as exit codes (as the console script returns them)."""
    try:
        return _main(argv)
    except SystemExit as exc:
        return exc.code


def _one_line(err: str) -> str:
    """The one line of a refusal (the CLI's compile notices, which precede a refusal after work,
    left out)."""
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not is_compile_notice(ln)]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ---- bad input: one line, exit 2, before any work --------------------------------------------


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inputs")
    prepare_inputs(folder)
    return folder


@pytest.mark.parametrize("what,argv,code,fragment", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_bad_cli_input_is_one_line_before_any_work(what, argv, code, fragment, inputs, monkeypatch, capsys):
    monkeypatch.chdir(inputs)
    before = sorted(p.name for p in inputs.iterdir())
    t0 = time.perf_counter()
    assert main(list(argv)) == code, capsys.readouterr()
    line = _one_line(capsys.readouterr().err)
    assert fragment in line and line.startswith("mubot-jax"), line
    assert time.perf_counter() - t0 < 30, "refused only after doing work"
    assert sorted(p.name for p in inputs.iterdir()) == before  # nothing written


API = api_cases()


@pytest.mark.parametrize("what,call,fragment", API, ids=[c[0] for c in API])
def test_bad_api_call_raises_value_error_naming_the_argument(what, call, fragment):
    with pytest.raises(ValueError) as info:
        call()
    assert fragment in str(info.value), str(info.value)


def test_make_model_accepts_the_hm_number_the_docs_promise():
    import mubot_jax as mj

    assert float(mj.make_model(noa=2, hm=3).ca) == float(mj.make_model(noa=2, hm="HM-3").ca)


def test_numpy_integers_are_accepted_where_python_ints_are_and_gaits_stack():
    import mubot_jax as mj
    from mubot_jax.optimise import ephe

    cfg = ephe.EPHEConfig(noa=np.int64(2), rollouts=np.int32(4), elite=np.int64(2))
    assert cfg == ephe.EPHEConfig(noa=2, rollouts=4, elite=2) and type(cfg.noa) is int  # hashed as the int config
    g = mj.stack_gaits([mj.travelling_wave_gait(2), mj.make_gait([1.0, 2.0], [0.0, 0.5], 1.5)])
    assert np.shape(g.amplitude) == (2, 2) and np.asarray(g.frequency).tolist() == [2.0, 1.5]
    assert np.asarray(g.amplitude)[1].tolist() == [1.0, 2.0] and np.asarray(g.phase)[1].tolist() == [0.0, 0.5]


# ---- damaged state ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A tiny sweep stopped after 1 of 3 updates, and the same sweep run to the end."""
    base = tmp_path_factory.mktemp("interrupted")
    part, full = base / "part", base / "full"
    assert not run_sweep(TINY, part, progress=False, stop_after_updates=1, log=None)["complete"]
    assert run_sweep(TINY, full, progress=False, log=None)["complete"]
    return part, full


def _arrays(path):
    with np.load(path) as z:
        return {k: z[k].copy() for k in z.files}


def _journals(folder):
    """The bytes of the checkpoints' journals (``checkpoints/noa<N>.json``) of a results folder."""
    return {p.name: p.read_bytes() for p in (folder / "checkpoints").glob("noa*.json") if p.stem[3:].isdigit()}


def _flip_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x40
    path.write_bytes(bytes(data))


def _as_folder(path):
    path.unlink()
    path.mkdir()


def _nan_mean(m):
    m = m.copy()
    m[0, 0] = np.nan
    return m


CORRUPTIONS = {
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "cannot be read"),
    "empty": (lambda p: p.write_bytes(b""), "cannot be read"),
    "bit-flipped": (_flip_byte, "checkpoint"),  # caught by the zip CRC or by the checks after it
    "a folder in its place": (_as_folder, "is not a file"),
    "incomplete (a key missing)": (lambda p: rewrite_npz(p, curve_max_reward=None), "lacks curve_max_reward"),
    "impossible shape": (lambda p: rewrite_npz(p, state_mean=lambda m: m[:, :1]), "shape"),
    "wrong update count": (lambda p: rewrite_npz(p, updates_done=np.asarray(2)), "updates were done"),
    "update count beyond the settings": (lambda p: rewrite_npz(p, updates_done=np.asarray(7)), "outside"),
    "NaN means": (lambda p: rewrite_npz(p, state_mean=_nan_mean), "non-finite"),
    "short learning curves": (lambda p: rewrite_npz(p, curve_mean_reward=lambda c: c[:2]), "shape"),
    "curves edited beyond the update count": (
        lambda p: rewrite_npz(p, curve_max_reward=lambda c: np.where(np.isnan(c), 0.05, c)), "beyond"),
    "invalid counts that disagree": (lambda p: rewrite_npz(p, state_n_invalid=lambda n: n + 1), "disagree"),
}


@pytest.mark.parametrize("kind", list(CORRUPTIONS))
def test_a_damaged_checkpoint_is_refused_naming_the_file(kind, interrupted, tmp_path, capsys):
    part, _ = interrupted
    out = tmp_path / "run"
    shutil.copytree(part, out)
    ckpt = out / "checkpoints" / "noa1.npz"
    damage, fragment = CORRUPTIONS[kind]
    damage(ckpt)
    with pytest.raises(DamagedFile) as info:
        run_sweep(TINY, out, progress=False, log=None)
    msg = str(info.value)
    assert str(ckpt) in msg and fragment in msg and "delete it" in msg, msg
    # through the CLI: one line, exit 2, the file named
    args = ["sweep", *TINY_SWEEP, "--out", str(out)]
    assert main(args) == 2
    assert str(ckpt) in _one_line(capsys.readouterr().err)


def test_deleting_a_damaged_checkpoint_recomputes_it_identically(interrupted, tmp_path):
    part, full = interrupted
    out = tmp_path / "run"
    shutil.copytree(part, out)
    _flip_byte(out / "checkpoints" / "noa1.npz")
    (out / "checkpoints" / "noa1.npz").unlink()  # what the message says to do
    assert run_sweep(TINY, out, progress=False, log=None)["complete"]
    assert (out / "results.csv").read_bytes() == (full / "results.csv").read_bytes()
    for f in (full / "cases").iterdir():
        assert (out / "cases" / f.name).read_bytes() == f.read_bytes()


@pytest.mark.parametrize("content,fragment", [(b"", "is empty"), (b"{not json", "not valid JSON"),
                                              (b"[]", "does not hold"), (b"\xff\xfe", "cannot read")])
def test_a_damaged_settings_file_is_named(content, fragment, interrupted, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(interrupted[0], out)
    (out / "settings.json").write_bytes(content)
    with pytest.raises(DamagedFile, match=fragment) as info:
        run_sweep(TINY, out, progress=False, log=None)
    assert str(out / "settings.json") in str(info.value)


def test_a_damaged_case_record_is_rebuilt_from_the_checkpoints_and_said(interrupted, tmp_path, capsys):
    full = interrupted[1]
    out = tmp_path / "run"
    shutil.copytree(full, out)
    record = out / "cases" / "noa1_H_HM-4.json"
    good = record.read_bytes()
    record.write_text('{"case": {}, "summary": {}}')
    from mubot_jax.campaign.report import write_report

    with pytest.raises(DamagedFile, match="lacks case.name"):
        write_report(out)
    res = run_sweep(TINY, out, progress=False)  # finished, but a record is damaged: re-analysed
    assert res["complete"] and res["rollouts"] == 0
    assert "re-analysing" in capsys.readouterr().err
    assert record.read_bytes() == good


def test_report_when_figures_is_a_file_is_one_line(interrupted, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(interrupted[1], out)
    shutil.rmtree(out / "figures", ignore_errors=True)
    (out / "figures").write_text("a file")
    assert main(["report", str(out)]) == 2
    assert "is a file" in _one_line(capsys.readouterr().err)


# ---- concurrent runs --------------------------------------------------------------------------


def test_a_second_run_on_a_held_folder_is_refused_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom mubot_jax.io import folder_lock\n"
         "with folder_lock(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(600)\n", str(out)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(["sweep", *TINY_SWEEP, "--out", str(out)]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"pid {holder.pid}" in line and "in use by another mubot-jax run" in line
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # the refused run wrote nothing
    finally:
        holder.kill()  # SIGKILL: the lock file stays, with the dead holder's pid in it
        holder.wait()
    assert (out / LOCK_NAME).read_text().split()[0] == str(holder.pid)
    # the kernel released the dead holder's lock: the next run takes it over and leaves no lock file
    assert run_sweep(TINY, out, progress=False, stop_after_updates=1, log=None)["complete"] is False
    assert not (out / LOCK_NAME).exists()


def test_folder_lock_is_exclusive_within_a_process_too(tmp_path):
    with folder_lock(tmp_path):
        with pytest.raises(FolderBusy, match=f"pid {os.getpid()}"):
            with folder_lock(tmp_path):
                pass
    with folder_lock(tmp_path):  # released: free again
        pass
    assert not (tmp_path / LOCK_NAME).exists()


@pytest.fixture(scope="module")
def edit_folders(tmp_path_factory):
    return make_edit_folders(tmp_path_factory.mktemp("edits"))


@pytest.mark.parametrize("case", STATE_EDITS, ids=[c[0] for c in STATE_EDITS])
def test_a_well_formed_edit_of_a_folders_files_is_refused_or_rederived_never_used(case, edit_folders, tmp_path):
    """Every file of a results folder vouches for the others (checkpoint ↔ journal ↔ settings.json;
    finished.json ↔ results.csv and the records): an edit that leaves each file plausible is refused
    in one line naming the file, or the run gives exactly the uninterrupted run's results (re-derived
    from the verified checkpoints, saying so, or continued from a consistent earlier state)."""
    outcome, line, ok = run_state_edit(case, edit_folders, tmp_path)
    assert ok, (outcome, line)


# ---- full disk --------------------------------------------------------------------------------


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd to name the file being synced")
def test_a_well_formed_checkpoint_edit_is_refused_and_a_crash_between_its_writes_is_not(interrupted, tmp_path):
    """A checkpoint that passes every structural check but is not the one its journal names — one
    entry of a search mean moved by +0.1, or a checkpoint two updates old put back — is refused in
    one line naming both files (before, the edit moved the speed with exit 0).  The checkpoint one
    update older than its journal (a crash between the journal's write and the checkpoint's) is
    continued, to the uninterrupted sweep's bytes."""
    from mubot_jax.study import engine

    half, full = interrupted
    out = tmp_path / "edit"
    shutil.copytree(full, out)
    ckpt = out / "checkpoints" / "noa1.npz"
    a = _arrays(ckpt)
    a["state_mean"] = a["state_mean"] + np.eye(*a["state_mean"].shape)[0] * 0.1  # well-formed
    buf = io.BytesIO()
    np.savez(buf, **a)
    ckpt.write_bytes(buf.getvalue())
    (out / "finished.json").unlink()  # re-analyse: the edited checkpoint would be read
    with pytest.raises(DamagedFile, match="is not the one its journal") as info:
        run_sweep(TINY, out, progress=False, log=None)
    assert str(engine.journal_path(ckpt)) in str(info.value) and "\n" not in str(info.value)
    # the crash state: the journal of update k+1 written, the checkpoint still update k's
    crash = tmp_path / "crash"
    shutil.copytree(half, crash)
    ckpt = crash / "checkpoints" / "noa1.npz"
    states, curves, done, keys = engine.load_checkpoint(ckpt, TINY.protocol, 1, 1)
    journal = json.loads(engine.journal_path(ckpt).read_text())
    fake_next = {"updates_done": done + 1, "sha256": "0" * 64,
                 "previous": {"sha256": journal["sha256"], "updates_done": done}}
    engine.journal_path(ckpt).write_text(json.dumps(fake_next))
    assert run_sweep(TINY, crash, progress=False, log=None)["complete"]
    assert (crash / "results.csv").read_bytes() == (full / "results.csv").read_bytes()
    assert _journals(crash) == _journals(full)


def test_a_full_disk_keeps_the_last_good_checkpoint_and_the_rerun_resumes_identically(
        interrupted, tmp_path, monkeypatch, capsys):
    """ENOSPC on the third checkpoint write (update 2): one line naming the file, exit 1, the
    checkpoint on disk is update 1's and no temp file is left; freeing the space and rerunning
    gives exactly the uninterrupted sweep."""
    full = interrupted[1]
    out = tmp_path / "run"
    real_fsync = os.fsync
    writes = []

    def full_disk_fsync(fd):
        target = os.readlink(f"/proc/self/fd/{fd}")
        if ".noa1.npz." in target:
            writes.append(target)
            if len(writes) == 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", full_disk_fsync)
    assert main(["sweep", *TINY_SWEEP, "--out", str(out)]) == 1
    line = _one_line(capsys.readouterr().err)
    assert "No space left on device" in line and "noa1.npz" in line and "last good state is kept" in line
    monkeypatch.setattr(os, "fsync", real_fsync)
    with np.load(out / "checkpoints" / "noa1.npz") as z:
        assert int(z["updates_done"]) == 1
    assert not [p for p in out.rglob("*.tmp")]
    assert run_sweep(TINY, out, progress=False, log=None)["complete"]
    assert (out / "results.csv").read_bytes() == (full / "results.csv").read_bytes()
    for f in (full / "checkpoints").glob("*.npz"):  # (the journals beside them: checked below)
        a, b = _arrays(f), _arrays(out / "checkpoints" / f.name)
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    assert _journals(out) == _journals(full) and _journals(full)  # the checkpoints' journals too


# ---- honest outcomes --------------------------------------------------------------------------


def test_a_sweep_where_every_rollout_diverged_says_so_and_fails(tmp_path, capsys):
    out = tmp_path / "diverged"
    args = ["sweep", *TINY_SWEEP, "--updates", "1", "--amplitude-max", "1e6", "--out", str(out)]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "none of the 1 cases has a valid result" in err
    assert not (out / "figures").exists()
    assert main(args) == 1  # the finished folder answers the same at once
    assert "none of the 1 cases" in capsys.readouterr().err


def test_a_sweep_whose_hm1_swims_diverge_at_a_large_dt_names_them_in_one_warning(tmp_path, capsys):
    """dt = 10 ms is beyond RK4's stability limit for HM-1's light caudal fin (≈ 5 ms,
    docs/convergence.md) but inside HM-4's (≈ 18 ms): every HM-1 swim diverges, no HM-4 swim does.
    The sweep still reports HM-4 and exits 0, and one warning line counts and names the diverged
    case with the dt advice; results.csv keeps the counts, and a rerun of the finished folder
    repeats the line."""
    out = tmp_path / "dt10"
    assert main(["sweep", *TINY_SWEEP, "--hm", "1,4", "--dt", "0.01", "--out", str(out)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert len(err) == 1, err
    line = err[0]
    assert "12 rollouts diverged" in line and "1 of 2 cases" in line  # 1 repeat × 3 updates × 4 rollouts
    assert "noa1_H_HM-1 (12 of 12, no valid result)" in line and "HM-4" not in line
    assert "dt=10 ms" in line and "--dt" in line
    rows = {r["hm"]: r for r in csv.DictReader((out / "results.csv").open())}
    assert int(rows["HM-1"]["n_invalid"]) == 12 and int(rows["HM-4"]["n_invalid"]) == 0
    assert math.isfinite(float(rows["HM-4"]["speed_cm_s"]))
    # rerunning the finished folder says it again (read back from results.csv)
    assert main(["sweep", *TINY_SWEEP, "--hm", "1,4", "--dt", "0.01", "--out", str(out)]) == 0
    assert [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")] == [line]


def test_the_divergence_warning_lists_the_worst_first_and_is_silent_without_divergence():
    from mubot_jax.commands.result_warnings import diverged_warning

    assert diverged_warning({}, "cases", 36, 6000, 0.004) is None
    counts = {f"c{i}": i for i in range(1, 7)}
    line = diverged_warning(counts, "points", 10, 100, 0.008, no_result=["c6"])
    assert line.startswith("warning: 21 rollouts diverged") and "6 of 10 points" in line
    assert "c6 (6 of 100, no valid result), c5 (5 of 100), c4 (4 of 100), c3 (3 of 100), and 2 more" in line
    assert "c2 (" not in line and "dt=8 ms" in line and "\n" not in line


# ---- results files as users expect ------------------------------------------------------------


def test_results_files_get_the_users_umask_not_0600(interrupted):
    for p in interrupted[1].rglob("*"):
        if p.is_file():
            mode = p.stat().st_mode & 0o777
            assert mode == 0o666 & ~_umask(), (p, oct(mode))


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# ---- kill at any instant ----------------------------------------------------------------------


def _cli(*args, **kw):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # float32, as users run it
    return subprocess.Popen([sys.executable, "-m", "mubot_jax.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


def _wait_for(cond, proc, timeout=300):
    t0 = time.time()
    while not cond():
        if proc.poll() is not None or time.time() - t0 > timeout:
            return False
        time.sleep(0.02)
    return True


def test_sigkill_at_any_instant_resumes_bit_identically(tmp_path):
    """SIGKILL during start-up/compile, right after the first update's checkpoint, mid-run, and
    during the analysis; after each the folder is consistent (every checkpoint passes the loader's
    checks) and the final rerun matches an uninterrupted run byte for byte."""
    from mubot_jax.study.engine import load_checkpoint

    args = [*TINY_SWEEP, "--noa", "1,2", "--updates", "4"]
    settings = SweepSettings(noa=(1, 2), stiffness=("H",), hm=("HM-4",), repeats=1, updates=4, rollouts=4, elite=2,
                             duration=0.4, window=0.2, refine=False)
    ref, out = tmp_path / "ref", tmp_path / "killed"
    p = _cli("sweep", *args, "--out", str(ref))
    assert p.wait(timeout=600) == 0, p.stderr.read()

    def updates_done(noa):
        try:
            with np.load(out / "checkpoints" / f"noa{noa}.npz") as z:
                return int(z["updates_done"])
        except Exception:  # noqa: BLE001 - not there yet (or being replaced: os.replace is atomic)
            return -1

    instants = [
        ("start-up", lambda: True, 1.0),
        ("after a checkpoint", lambda: updates_done(1) >= 1, 0.0),
        ("mid-run", lambda: updates_done(2) >= 1, 0.05),
        ("analysis", lambda: (out / "cases").is_dir() or (out / "results.csv").exists(), 0.0),
    ]
    killed = []
    for name, cond, delay in instants:
        p = _cli("sweep", *args, "--out", str(out))
        if _wait_for(cond, p):
            time.sleep(delay)
            p.send_signal(signal.SIGKILL)
            killed.append(name)
        p.wait(timeout=600)
        for noa in (1, 2):  # consistent: whatever is on disk loads
            path = out / "checkpoints" / f"noa{noa}.npz"
            if path.exists():
                load_checkpoint(path, settings.protocol, noa, len(settings.cases()))
    assert len(killed) >= 3, killed
    p = _cli("sweep", *args, "--out", str(out))
    assert p.wait(timeout=600) == 0, p.stderr.read()
    for f in ["results.csv", *(f"cases/{c.name}" for c in (ref / "cases").iterdir())]:
        assert (out / f).read_bytes() == (ref / f).read_bytes(), f
    for f in (ref / "checkpoints").glob("*.npz"):  # (the journals beside them: checked below)
        a, b = _arrays(f), _arrays(out / "checkpoints" / f.name)
        assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    assert _journals(out) == _journals(ref) and _journals(ref)  # however the runs were killed
    assert not (out / LOCK_NAME).exists()  # the killed runs' lock files were taken over and removed
