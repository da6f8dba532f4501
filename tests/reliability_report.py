"""Regenerate ``docs/reliability.md``: every bad input and fault of the reliability audit, tried now,
with what happened.

    python tests/reliability_report.py                # writes docs/reliability.md (5-20 min on 2 cores)
    python tests/reliability_report.py --out FILE.md

* CLI inputs (``fault_catalogue.CLI_CASES``): each run as a real ``mubot-jax`` process; the exit
  code, the wall time to the answer and the one line it printed.
* Python API calls (``fault_catalogue.api_cases``): the exception and its message.
* Well-formed edits of a results folder's files (``fault_catalogue.STATE_EDITS``): each on a copy
  of a tiny sweep's folder, the sweep rerun there; refused (the line) or the unedited results.
* Faults (damaged files, concurrent runs, full disk, signals, SIGKILL at any instant, all-diverged
  sweeps, crash leftovers): the tests that inflict them, run with pytest; their outcome and time.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from fault_catalogue import (CLI_CASES, STATE_EDITS, api_cases, make_edit_folders, prepare_inputs,  # noqa: E402
                             run_state_edit)

#: the fault tests and what each inflicts (pytest node id → description)
FAULT_TESTS = {
    "test_reliability.py::test_a_damaged_checkpoint_is_refused_naming_the_file":
        "checkpoint truncated, empty, bit-flipped, a folder in its place, a key missing, impossible shape, "
        "wrong or impossible update count, NaN means, short or edited learning curves, inconsistent counts",
    "test_reliability.py::test_deleting_a_damaged_checkpoint_recomputes_it_identically":
        "a damaged checkpoint deleted as the message says: the group is recomputed to the same results",
    "test_reliability.py::test_a_damaged_settings_file_is_named":
        "settings.json empty, not JSON, not an object, not UTF-8",
    "test_reliability.py::test_a_damaged_case_record_is_rebuilt_from_the_checkpoints_and_said":
        "a case record emptied: `report` names it; rerunning the finished sweep re-analyses and rewrites it",
    "test_reliability.py::test_report_when_figures_is_a_file_is_one_line": "`report` when figures/ is a file",
    "test_reliability.py::test_a_second_run_on_a_held_folder_is_refused_naming_the_holder":
        "a second sweep on a folder another process holds; then that holder SIGKILLed (stale lock taken over)",
    "test_reliability.py::test_folder_lock_is_exclusive_within_a_process_too": "the folder lock taken twice in one process",
    "test_reliability.py::test_a_full_disk_keeps_the_last_good_checkpoint_and_the_rerun_resumes_identically":
        "ENOSPC while writing a checkpoint: one line, exit 1, last good checkpoint kept, rerun identical",
    "test_reliability.py::test_a_sweep_where_every_rollout_diverged_says_so_and_fails":
        "a sweep in which every rollout diverges (1e6 V cap): says so, exit 1, also on rerun",
    "test_reliability.py::test_a_sweep_whose_hm1_swims_diverge_at_a_large_dt_names_them_in_one_warning":
        "a sweep at dt = 10 ms, beyond RK4's limit in HM-1 only: HM-4 reported, exit 0, one warning counting "
        "and naming the diverged case with the dt advice",
    "test_reliability.py::test_results_files_get_the_users_umask_not_0600": "results files' mode (umask, not 0600)",
    "test_reliability.py::test_sigkill_at_any_instant_resumes_bit_identically":
        "SIGKILL at start-up, right after a checkpoint, mid-run and in the analysis; resumed byte-identical",
    "test_cli.py::test_a_signal_ends_a_sweep_at_once_with_one_line":
        "SIGINT and SIGTERM mid-sweep: one line, exit 130/143 within seconds, rerun finishes",
    "test_reliability.py::test_a_well_formed_checkpoint_edit_is_refused_and_a_crash_between_its_writes_is_not":
        "a checkpoint edited or swapped in an interrupted folder refused; the crash between a journal's and its "
        "checkpoint's write continued to the uninterrupted bytes",
    "test_sweep.py::test_a_finished_folder_is_verified_before_it_is_served":
        "a finished sweep's case record edited and results.csv truncated: re-derived byte for byte before "
        "'already finished'; a foreign record refused",
    "test_explore.py::test_cli_quick_writes_results_figures_and_summary":
        "a finished explore folder's results.json cut to one of its points: re-derived, not served",
    "test_distributed.py::test_a_killed_process_ends_the_other_at_once_and_the_rerun_finishes_identically":
        "one of two processes of a study SIGKILLed mid-run: the other ends with one line within seconds; the "
        "same launch again resumes to the uninterrupted two-process run's bytes",
    "test_distributed.py::test_processes_with_other_settings_are_refused_naming_the_process":
        "two processes of one study started with different settings: one line naming the process, no folder made",
    "test_merge.py::test_folders_that_are_not_one_studys_parts_are_refused_before_any_write":
        "merge of folders that overlap in NoA, differ in settings, are unfinished or are no studies: one line, "
        "nothing written",
    "test_sweep.py::test_a_crash_during_the_first_settings_write_does_not_lock_the_folder":
        "a crash during the first settings.json write (temp file left): the folder is still usable",
    "test_sweep.py::test_every_setting_round_trips_through_settings_json": "every setting written and read back",
    "test_sweep.py::test_resume_after_interruption_is_bit_identical": "an interrupted sweep resumed",
}


def _first_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def run_cli_cases() -> list:
    rows = []
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    with tempfile.TemporaryDirectory() as tmp:
        prepare_inputs(Path(tmp))
        for what, argv, code, fragment in CLI_CASES:
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "mubot_jax.cli", *argv], cwd=tmp, env=env,
                                  capture_output=True, text=True, timeout=300)
            wall = time.perf_counter() - t0
            err = proc.stderr.strip()
            ok = proc.returncode == code and fragment in err and len(err.splitlines()) == 1
            # the scratch folder's path is this run's, not the reader's: show paths relative to it
            line = _first_line(err).replace(str(Path(tmp).resolve()) + "/", "").replace(tmp + "/", "")
            rows.append((what, "mubot-jax " + " ".join(a if a else "''" for a in argv), proc.returncode, wall, line, ok,
                         "Traceback" in err))
            print(f"{'ok ' if ok else 'BAD'} {what}: {proc.returncode} in {wall:.1f} s", file=sys.stderr)
    return rows


def run_api_cases() -> list:
    rows = []
    for what, call, fragment in api_cases():
        try:
            call()
            rows.append((what, "accepted", "", False))
        except Exception as exc:  # noqa: BLE001 - recording what happened is the point
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            rows.append((what, type(exc).__name__, msg, isinstance(exc, ValueError) and fragment in str(exc)))
    return rows


#: how long a refusal may take before it counts as "work before refusing" (start-up is ~1-7 s)
WORK_BEFORE_REFUSAL_S = 30.0


def run_state_edits() -> list:
    """(what, outcome, line, ok) for each well-formed edit of :data:`STATE_EDITS`."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folders = make_edit_folders(Path(tmp) / "base")
        for i, case in enumerate(STATE_EDITS):
            scratch = Path(tmp) / f"edit{i}"
            scratch.mkdir()
            outcome, line, ok = run_state_edit(case, folders, scratch)
            line = line.replace(str(scratch.resolve()) + "/", "").replace(str(scratch) + "/", "")
            rows.append((case[0], outcome, line, ok))
            print(f"{'ok ' if ok else 'BAD'} {case[0]}: {outcome}", file=sys.stderr)
    return rows


def run_fault_tests() -> list:
    with tempfile.TemporaryDirectory() as tmp:
        xml = Path(tmp) / "faults.xml"
        ids = [f"tests/{t}" for t in FAULT_TESTS]
        subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={xml}", *ids],
                       cwd=HERE.parent, timeout=3600)
        cases = ET.parse(xml).getroot().iter("testcase")
        results = {}
        for c in cases:
            key = f"{c.get('classname').split('.')[-1]}.py::{c.get('name').split('[')[0]}"
            failed = any(ch.tag in ("failure", "error") for ch in c)
            skipped = any(ch.tag == "skipped" for ch in c)
            n, t, bad, skip = results.get(key, (0, 0.0, 0, 0))
            results[key] = (n + 1, t + float(c.get("time", 0)), bad + failed, skip + skipped)
    return [(t, desc, *results.get(t, (0, 0.0, 1, 0))) for t, desc in FAULT_TESTS.items()]


def counts(cli, api, edits, faults) -> list:
    """(category, tried, as required, what went wrong, how often) per category."""
    return [
        ("well-formed edits of a folder's files", len(edits), sum(r[3] for r in edits),
         "results changed silently", sum(r[1] == "CHANGED" for r in edits)),
        ("command line", len(cli), sum(r[5] for r in cli),
         "tracebacks / work before refusing / accepted nonsense",
         f"{sum(r[6] for r in cli)} / {sum(r[3] > WORK_BEFORE_REFUSAL_S for r in cli)} / "
         f"{sum(r[2] == 0 for r in cli)}"),
        ("Python API", len(api), sum(r[3] for r in api), "other exceptions than ValueError / accepted",
         f"{sum(r[1] not in ('ValueError', 'accepted') and not r[3] for r in api)} / "
         f"{sum(r[1] == 'accepted' for r in api)}"),
        ("faults (damaged files, kills, full disk, signals, locks, processes)", len(faults),
         sum(1 for f in faults if f[4] == 0 and f[2] > 0), "failed tests", sum(1 for f in faults if f[4] or f[2] == 0)),
    ]


def markdown(cli, api, edits, faults) -> str:
    import jax
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    lines = [
        "# Reliability: bad inputs and faults, tried", "",
        "Regenerated by `python tests/reliability_report.py` (every row below was run by it; the same inputs "
        "are the tests of `tests/test_reliability.py`, so CI checks each one).", "",
        f"Run {time.strftime('%Y-%m-%d')} on {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"jax {jax.__version__}, numpy {np.__version__}.", "",
        "Rules: every mistake in a command gets **one line** on stderr and exit code 2 *before* any compile or "
        "simulation; a refused write (full disk, permissions) gets one line and exit 1, with the last good state "
        "kept; every file read back is checked and a damaged one is named with what is wrong; a Python API "
        "call with a bad argument raises `ValueError` naming it; an edit of a results folder's files that leaves "
        "each file plausible is refused in one line naming the file, or the run gives exactly the results of the "
        "unedited folder (re-derived from checkpoints that their journals vouch for, and said).", "",
        "| category | tried | as required | wrong | count |", "|---|---|---|---|---|",
        *(f"| {c} | {n} | {k} | {w} | {x} |" for c, n, k, w, x in counts(cli, api, edits, faults)), "",
        f"## Edits of a results folder's files ({sum(r[3] for r in edits)} of {len(edits)} as required)", "",
        "Each edit is made on a copy of a tiny sweep's folder (finished, or stopped after 1 of its 3 updates), "
        "then the same sweep is rerun there. *identical*: results.csv and the case record are the unedited "
        "run's, byte for byte.", "",
        "| edit | outcome | the line printed | ok |", "|---|---|---|---|",
        *(f"| {w} | {o} | {ln.replace('|', '/')} | {'✓' if ok else '✗'} |" for w, o, ln, ok in edits), "",
        f"## Command line ({sum(r[5] for r in cli)} of {len(cli)} as required)", "",
        "| input | command | exit | answered in | the line printed | ok |", "|---|---|---|---|---|---|",
    ]
    for what, cmd, rc, wall, line, ok, _ in cli:
        lines.append(f"| {what} | `{cmd}` | {rc} | {wall:.1f} s | {line.replace('|', '/')} | {'✓' if ok else '✗'} |")
    lines += ["", "The times are a fresh process's (Python and JAX start-up included) on a shared machine.", "",
              f"## Python API ({sum(r[3] for r in api)} of {len(api)} raise a ValueError naming the argument)", "",
              "| call | raises | message | ok |", "|---|---|---|---|"]
    for what, kind, msg, ok in api:
        lines.append(f"| `{what}` | {kind} | {msg.replace('|', '/')} | {'✓' if ok else '✗'} |")
    lines += ["", f"## Faults ({sum(1 for f in faults if f[4] == 0 and f[2] > 0)} of {len(faults)} tests pass)", "",
              "| fault | test | cases | time | outcome |", "|---|---|---|---|---|"]
    for test, desc, n, t, bad, skip in faults:
        outcome = "✗ failed" if bad or n == 0 else ("skipped" if skip == n else "✓ passed")
        lines.append(f"| {desc} | `tests/{test}` | {n} | {t:.0f} s | {outcome} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=str(HERE.parent / "docs" / "reliability.md"))
    args = parser.parse_args()
    cli = run_cli_cases()
    api = run_api_cases()
    edits = run_state_edits()
    faults = run_fault_tests()
    Path(args.out).write_text(markdown(cli, api, edits, faults))
    print(f"wrote {args.out}", file=sys.stderr)
    bad = (sum(not r[5] for r in cli) + sum(not r[3] for r in api) + sum(not r[3] for r in edits)
           + sum(1 for f in faults if f[4] or f[2] == 0))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
