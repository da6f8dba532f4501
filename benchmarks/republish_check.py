"""The republish rule as a command: may a change that moves the published numbers publish them?

    python benchmarks/republish_check.py OLD_REV                  # the working tree against OLD_REV
    python benchmarks/republish_check.py OLD_REV --new NEW_REV    # two commits
    python benchmarks/republish_check.py OLD_REV --json results/republish.json
    python benchmarks/republish_check.py OLD_REV --gaits 8 --sweep-args="--quick"   # a smoke run
    python benchmarks/republish_check.py --from-folders OLD0 OLD1 NEW [NEW ...]  # the study check of finished sweeps

Bit-identical float32 results are not asked of a change; physical and statistical equivalence are
(docs/reproduction.md, "Republishing numbers").  Two checks, old code against new:

* **physics** — for ``--gaits`` random gaits per NoA 2/4/6 × HM-1…4 (the benchmark workload of
  ``benchmarks/_machine.py``, the same gaits on both sides; K̂_b "H", 6-s swims at the default
  :class:`~mubot_jax.SimOptions`), the float32 reward's error against the float64 reward of the
  same code, relative to max(|U₆₄|, 1 mm/s).  Per (NoA, HM) the new code's largest error must be
  at most max(1e-4, 1.5 × the old code's), and no gait may stop being finite.
* **study** — the sweep (default: the paper's 36 cases and protocol) on the old code at seeds 0 and
  1 gives EPHE's own seed-to-seed spread, |U*₀ − U*₁| per case (U* the case's best repeat); the new
  code at seed 0 may differ from the old at seed 0 by no more: the median and the 90th percentile
  of |ΔU*| over the cases no larger than the spread's.  The claims scorecard's part grades must be
  unchanged; each change is listed, to be explained in docs/reproduction.md.

Exit status 0 when both checks pass, 1 when one fails, 2 on bad input.  Each side runs in
subprocesses with its source tree first on ``PYTHONPATH`` (a commit is extracted with ``git
archive``; the working tree is used as it is), float32 as users run it.  The sweeps are written to
``--work`` (default ``results/republish/OLD-vs-NEW``, NEW a digest of the sources for the working
tree, so an edit starts a new check): rerunning the command after an interruption continues them,
as ``mubot-jax sweep`` does, and a finished sweep is not rerun.  Paste the printed
report into the commit message and ``CHANGELOG.md``.

``--from-folders`` runs nothing: it gives the study check of sweeps already finished — the old
code at seeds 0 and 1, then the new code's seed-0 folder(s).  A case that no new folder holds
counts as unchanged (its old seed-0 speed), for a change that leaves some cases alone, e.g. one
that alters only the HM-2–4 cases (``mubot-jax sweep --hm 2,3,4 …``); the scorecard is compared
only when a single new folder holds every case.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import banner, random_gait_arrays

ROOT = Path(__file__).resolve().parents[1]
NOAS = (2, 4, 6)
HMS = ("HM-1", "HM-2", "HM-3", "HM-4")
#: the float32 error may grow to this factor of the old code's, or to REL_TOL, whichever is larger
ERROR_GROWTH = 1.5
REL_TOL = 1e-4
#: speeds below this (m/s) are compared in absolute terms: a random gait may barely move
SPEED_FLOOR = 1e-3
SEEDS = (0, 1)


# ---- the verdicts (pure: tests/test_republish.py) ------------------------------------------------


def relative_errors(r32, r64) -> np.ndarray:
    """|U₃₂ − U₆₄| / max(|U₆₄|, SPEED_FLOOR) per gait; NaN where either reward is not finite."""
    r32, r64 = np.asarray(r32, float), np.asarray(r64, float)
    err = np.abs(r32 - r64) / np.maximum(np.abs(r64), SPEED_FLOOR)
    return np.where(np.isfinite(r32) & np.isfinite(r64), err, np.nan)


def physics_verdict(old: dict, new: dict) -> list[dict]:
    """One row per (NoA, HM) group of ``old``/``new`` (``{group: {"f32": [...], "f64": [...]}}``):
    the largest errors, the allowed bound, the gaits that stopped being finite, and ``ok``."""
    rows = []
    for group in old:
        e_old, e_new = relative_errors(**_pair(old[group])), relative_errors(**_pair(new[group]))
        lost = int(np.sum(np.isnan(e_new) & ~np.isnan(e_old)))
        worst_old = float(np.nanmax(e_old)) if np.any(~np.isnan(e_old)) else 0.0
        worst_new = float(np.nanmax(e_new)) if np.any(~np.isnan(e_new)) else 0.0
        bound = max(REL_TOL, ERROR_GROWTH * worst_old)
        rows.append({"group": group, "old_max_rel_error": worst_old, "new_max_rel_error": worst_new,
                     "bound": bound, "lost_finite": lost, "ok": worst_new <= bound and lost == 0})
    return rows


def _pair(d: dict) -> dict:
    return {"r32": d["f32"], "r64": d["f64"]}


def study_verdict(old0: dict, old1: dict, new0: dict) -> dict:
    """``{case: best speed}`` of the old code at seeds 0, 1 and the new code at seed 0: the seed
    spread's and the change's median and 90th percentile of |Δ| over the cases, and ``ok``."""
    cases = sorted(old0)
    missing = [c for c in cases if c not in old1 or c not in new0]
    if missing:
        raise ValueError(f"cases missing from a sweep: {', '.join(missing)}")
    spread = np.array([abs(old0[c] - old1[c]) for c in cases])
    change = np.array([abs(new0[c] - old0[c]) for c in cases])
    out = {"cases": len(cases)}
    for name, x in (("spread", spread), ("change", change)):
        out[f"{name}_median"] = float(np.median(x))
        out[f"{name}_p90"] = float(np.percentile(x, 90))
    out["ok"] = bool(np.all(np.isfinite(change)) and out["change_median"] <= out["spread_median"]
                     and out["change_p90"] <= out["spread_p90"])
    return out


def scorecard_grades(card: dict) -> dict:
    """``{"C1/level": grade, ...}``: every part of every claim of a scorecard.json."""
    return {f"{name}/{part['part']}": part["grade"] for name, claim in card["claims"].items()
            for part in claim.get("parts", [])}


def scorecard_changes(old: dict, new: dict) -> list[str]:
    """The part grades that differ between two scorecard.json contents, one line each."""
    a, b = scorecard_grades(old), scorecard_grades(new)
    return [f"{k}: {a.get(k, '—')} → {b.get(k, '—')}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def best_speeds(results_csv: Path) -> dict:
    """``{"noa/stiffness/hm": best repeat's speed, cm/s}`` from a sweep's results.csv."""
    best: dict = {}
    with open(results_csv, newline="") as fh:
        for row in csv.DictReader(fh):
            case = f"{row['noa']}/{row['stiffness']}/{row['hm']}"
            speed = float(row["speed_cm_s"]) if row["speed_cm_s"] else -np.inf  # no result
            best[case] = max(best.get(case, -np.inf), speed if np.isfinite(speed) else -np.inf)
    return {case: (v if np.isfinite(v) else float("nan")) for case, v in best.items()}


# ---- the two sides --------------------------------------------------------------------------------


def source_digest(tree: Path) -> str:
    """A short digest of the package sources of ``tree`` (every ``mubot_jax/**/*.py``)."""
    h = hashlib.sha256()
    for f in sorted((tree / "mubot_jax").rglob("*.py")):
        h.update(str(f.relative_to(tree)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:10]


def _tree(rev: str | None, into: Path) -> Path:
    """The source tree of ``rev`` (None: the working tree itself), extracted with git archive."""
    if rev is None:
        return ROOT
    into.mkdir(parents=True, exist_ok=True)
    if not (into / "mubot_jax").is_dir():
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True)
        if archive.returncode != 0:
            raise SystemExit(f"republish_check: git archive {rev} failed: {archive.stderr.decode().strip()}")
        subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def _env(tree: Path, x64: bool = False) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # float32, as users run it
    env["PYTHONPATH"] = os.pathsep.join([str(tree)] + [p for p in [env.get("PYTHONPATH")] if p])
    if x64:
        env["JAX_ENABLE_X64"] = "1"
    return env


def _physics_side(tree: Path, gaits: Path, work: Path, label: str) -> dict:
    """``{group: {"f32": rewards, "f64": rewards}}`` of one source tree (two subprocesses)."""
    out = {}
    for precision, x64 in (("f32", False), ("f64", True)):
        dest = work / f"physics_{label}_{precision}.json"
        if not dest.is_file():
            t0 = time.perf_counter()
            print(f"  rewards of the random gaits, {label} code, {precision}", file=sys.stderr, flush=True)
            run = subprocess.run([sys.executable, __file__, "--worker", str(gaits), str(dest), str(tree)],
                                 env=_env(tree, x64), cwd=work, capture_output=True, text=True)
            if run.returncode != 0:
                raise SystemExit(f"republish_check: the {label} code's {precision} rewards failed:\n{run.stderr}")
            print(f"    {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        for group, rewards in json.loads(dest.read_text()).items():
            out.setdefault(group, {})[precision] = rewards
    return out


def _worker(gaits_file: str, dest: str, tree: str) -> None:
    """Rewards of every group's gaits with the mubot_jax of ``tree`` (run in a subprocess)."""
    import jax

    import mubot_jax as mj

    if not Path(mj.__file__).resolve().is_relative_to(Path(tree).resolve()):
        raise SystemExit(f"imported {mj.__file__}, not the tree {tree}")
    data = np.load(gaits_file)
    dtype = "float64" if jax.config.jax_enable_x64 else "float32"
    out = {}
    for noa in NOAS:
        gait = mj.Gait(*(jax.numpy.asarray(data[f"{k}_{noa}"], dtype) for k in ("amplitude", "phase", "frequency")))
        for hm in HMS:
            rewards = mj.batch_rewards(mj.make_model(noa, "H", hm), gait, mj.SimOptions())
            out[f"NoA {noa} {hm}"] = [float(x) for x in np.asarray(rewards)]
    Path(dest).write_text(json.dumps(out))


def _sweep(tree: Path, seed: int, folder: Path, args: list[str], label: str) -> Path:
    """Run (or continue) the sweep of one tree at one seed; returns its folder."""
    if not (folder / "finished.json").is_file():
        t0 = time.perf_counter()
        print(f"  sweep, {label} code, seed {seed} → {folder}", file=sys.stderr, flush=True)
        run = subprocess.run([sys.executable, "-m", "mubot_jax.cli", "sweep", *args, "--seed", str(seed),
                              "--no-progress", "--out", str(folder)], env=_env(tree), cwd=folder.parent,
                             capture_output=True, text=True)
        if run.returncode != 0:
            raise SystemExit(f"republish_check: the {label} code's sweep at seed {seed} failed:\n{run.stderr}")
        print(f"    {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return folder


# ---- the command --------------------------------------------------------------------------------


def _study_table(study: dict) -> list[str]:
    """The study verdict's medians and 90th percentiles as a table, in cm/s to results.csv's resolution."""
    return ["| | median | 90th percentile |", "|---|---|---|",
            f"| old seed 0 vs old seed 1 (EPHE's spread) | {study['spread_median']:.5f} | {study['spread_p90']:.5f} |",
            f"| new seed 0 vs old seed 0 (the change) | {study['change_median']:.5f} | {study['change_p90']:.5f} |"]


def _scorecard_lines(changes: list[str]) -> list[str]:
    """The scorecard comparison: unchanged, or the number of changed part grades and each one."""
    return ["scorecard part grades: " + ("unchanged" if not changes else f"{len(changes)} changed"),
            *(f"  {c}" for c in changes)]


def _report(physics: list[dict], study: dict, changes: list[str], old: str, new: str, sweep_args: list[str],
            n_gaits: int) -> str:
    lines = [f"republish check: {new} against {old}", banner(), "",
             f"physics ({n_gaits} random gaits per group, 6-s swims; max relative error of the float32 reward "
             f"against float64; bound max({REL_TOL:g}, {ERROR_GROWTH:g}× old)):", "",
             "| group | old | new | bound | lost finite | ok |", "|---|---|---|---|---|---|"]
    for r in physics:
        lines.append(f"| {r['group']} | {r['old_max_rel_error']:.2e} | {r['new_max_rel_error']:.2e} | "
                     f"{r['bound']:.2e} | {r['lost_finite']} | {'yes' if r['ok'] else 'NO'} |")
    args = " ".join(sweep_args) or "(the default sweep)"
    lines += ["", f"study (sweep {args}, {study['cases']} cases; |Δ best speed| in cm/s):", "",
              *_study_table(study), "", *_scorecard_lines(changes), ""]
    ok_physics = all(r["ok"] for r in physics)
    lines.append(f"physics {'PASS' if ok_physics else 'FAIL'} · study {'PASS' if study['ok'] else 'FAIL'} · "
                 f"scorecard {'unchanged' if not changes else 'CHANGED (explain each in docs/reproduction.md)'}")
    return "\n".join(lines)


def _finished_speeds(folder: Path) -> dict:
    if not (folder / "finished.json").is_file() or not (folder / "results.csv").is_file():
        raise SystemExit(f"republish_check: {folder} is not a finished sweep folder (no finished.json or results.csv)")
    return best_speeds(folder / "results.csv")


def _study_from_folders(old0: Path, old1: Path, new: list[Path], json_out: Path | None) -> int:
    """The study check of finished sweeps (``--from-folders``); cases no new folder holds are unchanged."""
    s0, s1 = _finished_speeds(old0), _finished_speeds(old1)
    changed: dict = {}
    for folder in new:
        changed.update(_finished_speeds(folder))
    extra = sorted(set(changed) - set(s0))
    if extra:
        raise SystemExit(f"republish_check: the new folders hold cases the old seed-0 sweep lacks: {', '.join(extra)}")
    study = study_verdict(s0, s1, {c: changed.get(c, v) for c, v in s0.items()})
    lines = [f"study check from folders: old {old0}, {old1}; new {', '.join(map(str, new))}",
             f"({len(changed)} of {study['cases']} cases from the new folders, the rest unchanged; |Δ best speed| in cm/s)",
             "", *_study_table(study), ""]
    changes = None
    if len(new) == 1 and len(changed) == study["cases"]:
        changes = scorecard_changes(*(json.loads((f / "scorecard.json").read_text()) for f in (old0, new[0])))
        lines += _scorecard_lines(changes)
    else:
        lines.append("scorecard: not compared (the new folders do not hold every case in one sweep)")
    lines.append(f"study {'PASS' if study['ok'] else 'FAIL'}")
    print("\n".join(lines))
    if json_out:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps({"study": study, "scorecard_changes": changes}, indent=1))
    return 0 if study["ok"] else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("old", nargs="?", help="the revision whose numbers are published (e.g. HEAD, main, a commit)")
    ap.add_argument("--from-folders", nargs="+", type=Path, metavar="FOLDER", default=None,
                    help="the study check only, of finished sweep folders: OLD0 OLD1 NEW [NEW ...] (module doc)")
    ap.add_argument("--new", default=None, help="the revision to check (default: the working tree)")
    ap.add_argument("--gaits", type=int, default=64, help="random gaits per NoA × HM group (default 64)")
    ap.add_argument("--sweep-args", default="", help="flags of both sides' sweeps, e.g. \"--noa 2 --hm 3,4\" "
                    "(default: none, the paper's 36 cases); never --seed or --out")
    ap.add_argument("--work", type=Path, default=None, help="folder of the sweeps and rewards "
                    "(default results/republish/OLD-vs-NEW; rerunning continues it)")
    ap.add_argument("--json", type=Path, default=None, help="also write the verdicts here")
    args = ap.parse_args(argv)
    if args.from_folders is not None:
        if args.old is not None or len(args.from_folders) < 3:
            ap.error("--from-folders takes OLD0 OLD1 NEW [NEW ...] and no revision")
        return _study_from_folders(*args.from_folders[:2], args.from_folders[2:], args.json)
    if args.old is None:
        ap.error("give the revision whose numbers are published (OLD_REV), or --from-folders")
    if args.gaits < 2:
        ap.error(f"--gaits must be at least 2, got {args.gaits}")
    sweep_args = shlex.split(args.sweep_args)
    if any(a.split("=")[0] in ("--seed", "--out") for a in sweep_args):
        ap.error("--sweep-args may not set --seed or --out (the check chooses them)")

    def rev_name(rev):
        if rev is None:
            return "working tree"
        run = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], capture_output=True, text=True)
        if run.returncode != 0:
            ap.error(f"not a revision of this repository: {rev!r}")
        return run.stdout.strip()

    old_name, new_name = rev_name(args.old), rev_name(args.new)
    # the working tree changes between runs: its results are kept under a digest of its sources
    new_id = new_name if args.new is not None else f"worktree-{source_digest(ROOT)}"
    identity = {"old": old_name, "new": new_id, "gaits": args.gaits, "sweep_args": sweep_args}
    work = args.work or ROOT / "results" / "republish" / f"{old_name}-vs-{new_id}"
    work.mkdir(parents=True, exist_ok=True)
    marker = work / "identity.json"
    if marker.is_file() and json.loads(marker.read_text()) != identity:
        ap.error(f"{work} holds another check ({marker.read_text().strip()}); choose another --work")
    marker.write_text(json.dumps(identity))
    old_tree = _tree(args.old, work / "old_tree")
    new_tree = _tree(args.new, work / "new_tree")

    gaits = work / f"gaits_{args.gaits}.npz"
    if not gaits.is_file():
        rng = np.random.default_rng(20261220)
        arrays = {}
        for noa in NOAS:
            a, p, f = random_gait_arrays(rng, args.gaits, noa)
            arrays.update({f"amplitude_{noa}": a, f"phase_{noa}": p, f"frequency_{noa}": f})
        with tempfile.NamedTemporaryFile(dir=work, suffix=".npz", delete=False) as fh:
            np.savez(fh, **arrays)
        os.replace(fh.name, gaits)

    print(f"republish check in {work}", file=sys.stderr, flush=True)
    physics = physics_verdict(_physics_side(old_tree, gaits, work, "old"), _physics_side(new_tree, gaits, work, "new"))
    folders = {("old", s): _sweep(old_tree, s, work / f"sweep_old_seed{s}", sweep_args, "old") for s in SEEDS}
    folders["new", 0] = _sweep(new_tree, 0, work / "sweep_new_seed0", sweep_args, "new")
    speeds = {k: best_speeds(v / "results.csv") for k, v in folders.items()}
    study = study_verdict(speeds["old", 0], speeds["old", 1], speeds["new", 0])
    changes = scorecard_changes(*(json.loads((folders[k] / "scorecard.json").read_text())
                                  for k in (("old", 0), ("new", 0))))
    print(_report(physics, study, changes, old_name, new_name, sweep_args, args.gaits))
    passed = all(r["ok"] for r in physics) and study["ok"]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"old": old_name, "new": new_name, "physics": physics, "study": study,
                                         "scorecard_changes": changes, "passed": passed}, indent=1))
    return 0 if passed else 1


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--worker":
        _worker(*sys.argv[2:])
    else:
        sys.exit(main())
