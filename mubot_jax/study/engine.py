"""The gait-optimisation engine of every study: EPHE over a set of design points, batched per NoA,
checkpointed after every update, resumable bit-identically.

A study (the Table I sweep, :mod:`mubot_jax.study.sweep`; a design-space grid,
:mod:`mubot_jax.study.explore`) is a list of :class:`Point` per NoA group and a protocol (repeats,
updates, rollouts, swim length, EPHE bounds: the fields of its settings).  Per group, each EPHE
update is ONE :func:`~mubot_jax.optimise.policy_search.ephe_update` over every rollout of every
point and repeat (one model per rollout).  After every update the group's EPHE states and learning
curves are written atomically to ``checkpoints/noa<N>.npz``; each update's PRNG key is derived from
(seed, NoA, the point's stream code, repeat, update index) only, so an interrupted run continues
exactly where it stopped, and a point's result does not depend on which other points are selected.

One run loop serves every study (:func:`run_study`): lock the folder, create or check
``settings.json``, clear stale temp files, run the updates, and — once every group is done — serve
a finished folder as it is or finalise it and write ``finished.json``.  A study (:class:`Study`)
supplies only its points and the records it writes (case records, point records, CSV);
everything up to and including each repeat's final gait, exact reward and analysis
(:func:`analyse_group`) is here, once.  The search itself reads only the settings'
:class:`~mubot_jax.study.settings.SearchProtocol`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import distributed
from ..optimise import ephe, refine
from ..optimise.policy_search import ephe_update
from ..physics.gait import Gait, gait_to_dict, gait_to_vector, vector_to_gait
from ..physics.model import Model, stack_models
from ..physics.rollout import batch_rewards
from ..provenance import software
from ..xla import watch_compiles
from .analysis import analyze
from ..io import (DamagedFile, atomic_write_bytes, atomic_write_json, clear_stale_temp_files, ensure_folder,
                 folder_lock, is_own_bookkeeping, json_ready, read_json)

_INIT_TAG = 0x1A17  # fold-in tag of the initial-mean keys (distinct from update indices' stream)
_UPDATE_TAG = 0x5A3D
#: stream codes are folded into a PRNG key as 32-bit data; kept to 31 bits so they are valid
#: int32 and uint32 alike
MAX_STREAM = 2**31 - 1


class SettingsMismatch(ValueError):
    """The results folder was made with different settings."""


@dataclasses.dataclass(frozen=True)
class Point:
    """One design point of a study: a swimmer whose gait is optimised (``repeats`` searches).

    name: file-safe, unique within the study (``cases/<name>.json``, ``points/<name>.json``).
    model: its :class:`Model` (``model.noa`` = its group's NoA).
    stream: the code of its PRNG stream of update samples, 0..2³¹−1.  Points with the same code
      draw the same sampling noise (common random numbers: their differences are the design's,
      not the sampler's); the Table I cases keep the codes they always had.
    amplitude_max: its voltage cap e_max, V, or None for the protocol's (``protocol.amplitude_max``).
    """

    name: str
    model: Model
    stream: int
    amplitude_max: float | None = None


# ---- settings ----------------------------------------------------------------------------------


def json_digest(obj) -> str:
    """sha256 of a JSON value with its keys sorted (hex)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def settings_hash(d: dict) -> str:
    return json_digest(d)[:16]


# ---- settings / checkpoints ---------------------------------------------------------------------


def check_settings(out: Path, settings, legacy: dict | None = None) -> dict:
    """Create ``settings.json`` or refuse a folder made with different settings.  ``legacy``:
    settings added after a folder format's first folders, with the value a folder lacking the key
    was made with."""
    legacy = legacy or {}
    d = settings.to_dict()
    d_hash = settings_hash(d)
    path = out / "settings.json"
    if path.exists():
        old = read_json(path, "study's settings (settings.json)")
        if not (isinstance(old, dict) and isinstance(old.get("settings"), dict)):
            raise DamagedFile(f"{path} does not hold a study's settings (no 'settings' object); "
                              "use another --out folder")
        old_settings = old["settings"]
        if old.get("hash") == d_hash and old_settings == d:
            return d
        # a folder from before a setting existed was made with that setting's legacy value
        missing = {k: v for k, v in legacy.items() if k not in old_settings}
        if missing and old.get("hash") == settings_hash(old_settings) and {**old_settings, **missing} == d:
            return d
        filled = {**old_settings, **missing}
        diff = sorted(k for k in set(d) | set(filled) if d.get(k) != filled.get(k))
        was = [f"{k}={missing[k]}" for k in diff if k in missing]
        note = (f"; the folder predates {', '.join(k for k in diff if k in missing)}, so it was made with "
                f"{', '.join(was)}" if was else "")
        raise SettingsMismatch(
            f"results folder {out} was made with different settings (differs in: {', '.join(diff) or 'hash'}{note}); "
            "rerun with the same options or use another --out folder"
        )
    elif out.exists() and any(not is_own_bookkeeping(p) for p in out.iterdir()):
        # (a temp file alone is the leftover of a crash during this very write, and the lock is
        # this run's own: the folder is ours)
        raise SettingsMismatch(f"{out} is not empty and has no settings.json; use another --out folder")
    # what created the folder rides beside the settings, outside their digest (mubot_jax.provenance);
    # the mark says that every checkpoint of this folder has a journal (:func:`save_checkpoint`)
    atomic_write_json(path, {"hash": d_hash, "settings": d, "software": software(), "checkpoint_journals": True})
    return d


def _folder_settings_record(out: Path) -> tuple:
    """``(settings hash, journalled?)`` of the folder ``out`` as its ``settings.json`` records them
    (``(None, False)`` when it cannot be read: the run's own check of it speaks first)."""
    try:
        rec = json.loads((Path(out) / "settings.json").read_text())
    except (OSError, ValueError):
        return None, False
    if not isinstance(rec, dict):
        return None, False
    h = rec.get("hash") if isinstance(rec.get("hash"), str) else None
    return h, rec.get("checkpoint_journals") is True


# ---- checkpoints ---------------------------------------------------------------------------------


def checkpoint_path(out: Path, noa: int) -> Path:
    return Path(out) / "checkpoints" / f"noa{noa}.npz"


def journal_path(path: Path) -> Path:
    """A checkpoint's journal (``checkpoints/noa<N>.json``): the digest and update count of the
    checkpoint it vouches for, and of the one that checkpoint replaced."""
    return Path(path).with_suffix(".json")


def _read_journal(path: Path):
    try:
        rec = json.loads(journal_path(path).read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and isinstance(rec.get("sha256"), str) else None


def save_checkpoint(path: Path, states: ephe.EPHEState, curves: dict, done: int, keys,
                    settings_hash: str | None) -> None:
    """Write a group's checkpoint, its journal first.  The journal names this checkpoint's digest
    and the digest of the one on disk it replaces, so that a crash between the two writes (journal
    new, checkpoint old) leaves a folder that continues, while a checkpoint edited or swapped for
    another afterwards matches neither and is refused (:func:`load_checkpoint`); and the folder's
    ``settings_hash`` (``settings.json``'s), so that one copied from another study is refused too."""
    buf = io.BytesIO()
    arrays = {f"state_{f.name}": np.asarray(getattr(states, f.name)) for f in dataclasses.fields(states)}
    arrays.update({f"curve_{k}": np.asarray(v) for k, v in curves.items()})
    np.savez(buf, updates_done=np.asarray(done), search_keys=np.asarray(keys), **arrays)
    data = buf.getvalue()
    old = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    before = _read_journal(path)
    previous = None
    if old is not None:  # the update count of the checkpoint on disk, as the journal knows it
        n = None
        if before and before.get("sha256") == old:
            n = before.get("updates_done")
        elif before and isinstance(before.get("previous"), dict) and before["previous"].get("sha256") == old:
            n = before["previous"].get("updates_done")  # a crash came between the last two writes
        previous = {"sha256": old, "updates_done": n}
    atomic_write_json(journal_path(path), {"updates_done": int(done), "sha256": hashlib.sha256(data).hexdigest(),
                                           "previous": previous, "settings_hash": settings_hash})
    atomic_write_bytes(path, data)


def adopt_checkpoint(source: Path, dest: Path) -> None:
    """Copy a verified checkpoint into another folder (:mod:`mubot_jax.study.merge`) with a journal
    of its own: the same digest and update count, the destination folder's settings hash."""
    data = Path(source).read_bytes()
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        done = int(z["updates_done"])
    settings_digest, _ = _folder_settings_record(Path(dest).parent.parent)
    Path(dest).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(journal_path(dest), {"updates_done": done, "sha256": hashlib.sha256(data).hexdigest(),
                                           "previous": None, "settings_hash": settings_digest})
    atomic_write_bytes(Path(dest), data)


def load_checkpoint(path: Path, protocol, noa: int, n_points: int):
    """A group's checkpoint, checked against ``protocol`` (``n_points`` points in the group) before
    any of it is used: ``(states, curves, updates_done, search_keys)``.  :class:`DamagedFile`
    naming the file and what is wrong for anything unreadable, incomplete or inconsistent
    (truncated, bit-flipped, edited)."""
    fix = f"delete it to recompute NoA {noa} from the start (the other groups are kept)"

    def damaged(what):
        return DamagedFile(f"checkpoint {path} {what}; {fix}")

    if not path.is_file():
        raise damaged("is not a file")
    data = path.read_bytes()
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 - zip/npy errors of every kind mean the same: damaged
        raise damaged(f"cannot be read ({type(exc).__name__}: {exc})") from None
    fields = [f.name for f in dataclasses.fields(ephe.EPHEState)]
    need = ["updates_done", "search_keys", *(f"state_{f}" for f in fields),
            *(f"curve_{k}" for k in ("mean_reward", "max_reward", "n_invalid"))]
    missing = [k for k in need if k not in arrays]
    if missing:
        raise damaged(f"lacks {', '.join(missing)}")
    S, D, U, M = n_points * protocol.repeats, protocol.ephe_config(noa).dim, protocol.updates, protocol.rollouts
    shapes = {"state_mean": (S, D), "state_std": (S, D), "state_best_z": (S, D), "state_update": (S,),
              "state_best_reward": (S,), "state_n_invalid": (S,), "curve_mean_reward": (U, S),
              "curve_max_reward": (U, S), "curve_n_invalid": (U, S), "updates_done": ()}
    for k, shape in shapes.items():
        if arrays[k].shape != shape:
            raise damaged(f"holds {k} of shape {arrays[k].shape}, these settings need {shape}")
    for k in ("state_mean", "state_std", "state_best_z", "state_best_reward", "curve_mean_reward", "curve_max_reward"):
        if arrays[k].dtype.kind != "f":
            raise damaged(f"holds {k} of dtype {arrays[k].dtype}, not floating point")
    for k in ("state_update", "state_n_invalid", "curve_n_invalid", "updates_done"):
        if arrays[k].dtype.kind not in "iu":
            raise damaged(f"holds {k} of dtype {arrays[k].dtype}, not integer")
    done = int(arrays["updates_done"])
    if not 0 <= done <= U:
        raise damaged(f"says {done} updates were done, outside 0..{U}")
    if not np.all(arrays["state_update"] == done):
        raise damaged(f"has search states at update {sorted(set(arrays['state_update'].tolist()))}, "
                      f"but says {done} updates were done")
    for k in ("state_mean", "state_std", "state_best_z"):
        if not np.all(np.isfinite(arrays[k])):
            raise damaged(f"holds non-finite values in {k}")
    if not np.all(arrays["state_std"] > 0):
        raise damaged("holds a search width σ <= 0")
    if np.any(np.isnan(arrays["state_best_reward"])) or np.any(arrays["state_best_reward"] == np.inf):
        raise damaged("holds a NaN or +inf best reward")
    mr, xr, ni = arrays["curve_mean_reward"], arrays["curve_max_reward"], arrays["curve_n_invalid"]
    if np.any((ni < 0) | (ni > M)):
        raise damaged(f"counts invalid rollouts outside 0..{M} per update")
    # an update's curve entry is finite unless all its M rollouts diverged; a future one is empty
    ran, empty = slice(0, done), slice(done, U)
    for name, c in (("mean_reward", mr), ("max_reward", xr)):
        if not np.all(np.isfinite(c[ran]) | (np.isnan(c[ran]) & (ni[ran] == M))):
            raise damaged(f"has missing or non-finite {name} entries among its {done} updates")
        if not np.all(np.isnan(c[empty])):
            raise damaged(f"has {name} entries beyond its {done} updates (was the update count edited?)")
    if np.any(ni[empty] != 0):
        raise damaged(f"counts invalid rollouts beyond its {done} updates")
    if not np.array_equal(arrays["state_n_invalid"], ni.sum(axis=0)):
        raise damaged("has invalid-rollout counts that disagree with its learning curves")
    # a well-formed edit passes every check above: the journal names the bytes this package wrote
    # (a folder from before journals has none, and its checkpoints are read as they are; in a
    # journalled folder a checkpoint without one was not written by a run: the journal goes first)
    journal = _read_journal(path)
    settings_digest, journalled = _folder_settings_record(path.parent.parent)
    if journal is None and journalled:
        raise DamagedFile(f"checkpoint {path} has no journal {journal_path(path)} (deleted or damaged), which every "
                          f"checkpoint of this folder has; delete the checkpoint to recompute NoA {noa} from the "
                          "start (the other groups are kept)")
    if journal is not None and settings_digest is not None and journal.get("settings_hash") not in (None, settings_digest):
        raise DamagedFile(f"checkpoint {path} was computed under other settings (its journal names settings hash "
                          f"{journal.get('settings_hash')}, settings.json {settings_digest}: copied from another "
                          f"folder?); delete it and the journal to recompute NoA {noa} from the start")
    if journal is not None:
        digest = hashlib.sha256(data).hexdigest()
        prev = journal.get("previous") if isinstance(journal.get("previous"), dict) else {}
        if digest not in (journal["sha256"], prev.get("sha256")):
            raise DamagedFile(f"checkpoint {path} is not the one its journal {journal_path(path)} names (edited, or "
                              f"replaced by another); delete it and the journal to recompute NoA {noa} from the "
                              "start (the other groups are kept), or put back the checkpoint that was there")
    states = ephe.EPHEState(**{f: jnp.asarray(arrays[f"state_{f}"]) for f in fields})
    curves = {k: arrays[f"curve_{k}"].copy() for k in ("mean_reward", "max_reward", "n_invalid")}
    return states, curves, done, arrays["search_keys"].copy()


# ---- one NoA group -------------------------------------------------------------------------------


def search_keys(protocol, noa: int, points):
    """Per search (point-major, repeat-minor) base keys, from (seed, NoA, the point's stream code,
    repeat) only, so a point's stream does not depend on which other points are selected."""
    base = jax.random.fold_in(jax.random.PRNGKey(protocol.seed), noa)
    keys, init_keys = [], []
    for p in points:
        for r in range(protocol.repeats):
            keys.append(jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(base, _UPDATE_TAG), p.stream), r))
            # common random initial conditions: repeat r starts from the same η at every point of a NoA
            init_keys.append(jax.random.fold_in(jax.random.fold_in(base, _INIT_TAG), r))
    return np.stack([np.asarray(k) for k in keys]), np.stack([np.asarray(k) for k in init_keys])


def _point_models(points, copies: int):
    """The points' models stacked, each point's repeated ``copies`` times (point-major)."""
    stacked = stack_models([p.model for p in points])
    return jax.tree_util.tree_map(lambda x: np.repeat(x, copies, axis=0) if np.ndim(x) else x, stacked)


def group_models(protocol, points):
    """The group's models, one per rollout (point-major, then repeat, then rollout)."""
    return _point_models(points, protocol.repeats * protocol.rollouts)


def point_caps(protocol, points) -> np.ndarray:
    """Each point's voltage cap e_max (P,), V: its own, or the protocol's."""
    return np.asarray([protocol.amplitude_max if p.amplitude_max is None else p.amplitude_max for p in points],
                      dtype=float)


def amplitude_scales(protocol, points):
    """Per search (S,) factor e_max(point)/e_max(protocol) on the sampled amplitudes, or None when
    every point uses the protocol's cap (then the update is exactly the one-cap update)."""
    caps = point_caps(protocol, points)
    if np.all(caps == protocol.amplitude_max):
        return None
    return np.repeat(caps / protocol.amplitude_max, protocol.repeats)


def _update_keys(keys, u: int):
    return jax.vmap(lambda k: jax.random.fold_in(k, u))(jnp.asarray(keys))


def run_group(protocol, out, noa, points, pbar=None, budget=None, callback=None):
    """Run/continue the EPHE updates of one NoA group.  Returns (rollouts done, stopped?)."""
    cfg = protocol.ephe_config(noa)
    opts = protocol.options()
    s_count = len(points) * protocol.repeats
    m = protocol.rollouts
    path = checkpoint_path(out, noa)
    keys, init_keys = search_keys(protocol, noa, points)
    writer = distributed.is_writer()

    def fresh():
        curves = {k: np.full((protocol.updates, s_count), np.nan) for k in ("mean_reward", "max_reward")}
        curves["n_invalid"] = np.zeros((protocol.updates, s_count), np.int64)
        return ephe.batch_init(jnp.asarray(init_keys), cfg), curves, 0

    # the writer (the only process of a one-process run) reads the group's state or starts it;
    # the other processes of a multi-process run continue from what it broadcasts
    error = None
    settings_digest = _folder_settings_record(out)[0] if writer else None  # read once: every journal names it
    if writer:
        try:
            if path.exists():
                states, curves, done, saved_keys = load_checkpoint(path, protocol, noa, len(points))
                if saved_keys.shape != keys.shape or not np.array_equal(saved_keys, keys):
                    raise SettingsMismatch(f"checkpoint {path} does not match these settings; use another --out folder")
            else:
                states, curves, done = fresh()
                save_checkpoint(path, states, curves, done, keys, settings_digest)
        except ValueError as exc:  # DamagedFile, SettingsMismatch: said by every process
            error = exc
    distributed.writer_outcome(error)
    if distributed.process_count() > 1:
        start = (states, curves, done) if writer else fresh()
        got = distributed.broadcast(start)
        if not writer:  # the writer's own values as they are; the others take them in its dtypes
            states, curves, done = jax.tree_util.tree_map(lambda t, b: np.asarray(b, np.asarray(t).dtype), start, got)
            states, done = jax.tree_util.tree_map(jnp.asarray, states), int(done)
    if done >= protocol.updates:
        return 0, False
    models = group_models(protocol, points)
    scale = amplitude_scales(protocol, points)
    n_roll = 0
    for u in range(done, protocol.updates):
        if budget is not None and budget[0] <= 0:
            return n_roll, True
        with distributed.across_processes():  # one process: as it reads
            states, info, _, _ = ephe_update(states, _update_keys(keys, u), models, opts, cfg, amplitude_scale=scale)
        curves["mean_reward"][u] = np.asarray(info["mean_reward"])
        curves["max_reward"][u] = np.asarray(info["max_reward"])
        curves["n_invalid"][u] = np.asarray(info["n_invalid"])
        if writer:
            save_checkpoint(path, states, curves, u + 1, keys, settings_digest)
        n_roll += s_count * m
        if pbar is not None:
            pbar.update(1)
            # the best rollout of this group so far (resumed updates included): it only rises
            best = np.nanmax(curves["max_reward"][:u + 1]) if np.isfinite(curves["max_reward"][:u + 1]).any() else np.nan
            pbar.set_postfix(noa=noa, best=f"{best * 100:.2f}cm/s")
        if budget is not None:
            budget[0] -= 1
        if callback is not None:
            callback(noa, u)
    return n_roll, False


def updates_done(protocol, out, groups: dict) -> int:
    """EPHE updates already checkpointed in ``out``, summed over the groups ``{noa: points}``."""
    done = 0
    for noa, points in groups.items():
        p = checkpoint_path(out, noa)
        if p.exists():
            done += load_checkpoint(p, protocol, noa, len(points))[2]
    return done


@contextlib.contextmanager
def update_bar(total: int, *, initial: int = 0, desc: str = "EPHE updates", log=None, enabled: bool = True):
    """A progress bar over EPHE updates (``tqdm``, on ``log``) whose rate and ETA leave compile time
    out; yields None when not ``enabled``.  The sweep's, explore's and the Pareto front's bar."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    # smoothing=0: the rate is the average over the whole run, from which compile time is taken
    # out below, so the ETA does not jump when a compile stalls the bar
    bar = tqdm(total=total, initial=initial, desc=desc, unit="upd", file=log, dynamic_ncols=True, smoothing=0)

    def compile_time_out_of_eta(event, name, seconds):
        if event == "done":
            bar.start_t += seconds  # tqdm's rate is n / (now - start_t): compiles are left out

    try:
        with watch_compiles(compile_time_out_of_eta):
            yield bar
    finally:
        bar.close()


def optimise(protocol, out, groups: dict, *, progress=True, stop_after_updates=None, callback=None, log=None):
    """Run (or continue) every group's EPHE updates, in the order of ``groups`` (``{noa: points}``),
    with one progress bar whose ETA leaves compile time out.  Returns ``(rollouts, stopped, seconds)``."""
    budget = None if stop_after_updates is None else [int(stop_after_updates)]
    t0 = time.perf_counter()
    n_roll = 0
    progress = progress and distributed.is_writer()  # one bar for a multi-process run: the writer's
    initial = updates_done(protocol, out, groups) if progress else 0
    with update_bar(protocol.updates * len(groups), initial=initial, log=log, enabled=progress) as pbar:
        for noa, points in groups.items():
            n, stopped = run_group(protocol, out, noa, points, pbar, budget, callback)
            n_roll += n
            if stopped:
                return n_roll, True, time.perf_counter() - t0
    return n_roll, False, time.perf_counter() - t0


#: the efficiency numbers of each optimised gait (study.analysis; docs/model.md, Efficiency) in the
#: case and point summaries, and their results.csv columns (column → analysis key, factor to the column's unit)
EFFICIENCY_KEYS = ("electrical_power_W", "energy_per_metre_J_m", "cost_of_transport", "mechanical_efficiency")
EFFICIENCY_COLUMNS = {"electrical_power_mW": ("electrical_power_W", 1e3),
                      "energy_per_metre_J_m": ("energy_per_metre_J_m", 1.0),
                      "cost_of_transport": ("cost_of_transport", 1.0),
                      "mechanical_efficiency": ("mechanical_efficiency", 1.0)}
#: the Strouhal and Reynolds numbers of an analysis (mubot_jax.study.analysis) as results.csv
#: columns: ``{column: (analysis key, factor)}``
SWIMMING_NUMBER_COLUMNS = {"fin_tip_excursion_cm": ("fin_tip_excursion_m", 1e2), "strouhal": ("strouhal", 1.0),
                           "reynolds": ("reynolds", 1.0)}


# ---- finalisation: each repeat's final gait, exact reward and analysis ---------------------------


def gait_record(gamma):
    """A gait's JSON record with its Eq. 15 vector γ beside it."""
    return {**gait_to_dict(vector_to_gait(jnp.asarray(gamma))), "gamma": np.asarray(gamma).tolist()}


#: how the study refines (mubot_jax.optimise.refine): part of what a refinement file was computed
#: with, so that a change here recomputes it instead of serving it
REFINE_METHOD = {"method": "bfgs", "gradient": "forward", "max_steps": refine.DEFAULT_MAX_STEPS}


def refinement_path(out: Path, noa: int) -> Path:
    return Path(out) / "checkpoints" / f"noa{noa}_refined.json"


def refine_group(protocol, out, noa, points, gammas, *, log=None) -> list:
    """Each search's EPHE gait ``gammas`` (S, 2·NoA) refined to a certified local optimum
    (:func:`~mubot_jax.optimise.refine.refine_gaits` in the search's box: its point's cap, the
    protocol's band): a list of S :func:`~mubot_jax.optimise.refine.refine_record` dicts.

    The result is kept in ``checkpoints/noa<N>_refined.json`` with the digest of what it was
    computed from (the group's EPHE checkpoint, the refinement's method and tolerance, the float
    dtype): a re-analysis reuses it, anything else recomputes it.  Progress goes to ``log``."""
    path = refinement_path(out, noa)
    source = hashlib.sha256(checkpoint_path(out, noa).read_bytes()).hexdigest()
    tol = refine.default_tol()
    made_with = {"ephe_checkpoint_sha256": source, **REFINE_METHOD, "tol": tol,
                 "dtype": jnp.dtype(jnp.result_type(float)).name}
    s_count = len(points) * protocol.repeats
    if path.is_file():
        try:
            kept = read_json(path, "refinement")
        except DamagedFile:
            kept = None
        if (isinstance(kept, dict) and kept.get("made_with") == made_with and isinstance(kept.get("searches"), list)
                and len(kept["searches"]) == s_count and kept.get("searches_sha256") == json_digest(kept["searches"])):
            return kept["searches"]
        if log is not None:  # stale (another checkpoint or method), edited or damaged: not served
            print(f"{path} does not match this group's EPHE result and method; refining NoA {noa} again", file=log)
    caps = np.repeat(point_caps(protocol, points), protocol.repeats)
    g = vector_to_gait(jnp.asarray(gammas))
    starts = Gait(amplitude=np.asarray(g.amplitude), phase=np.asarray(g.phase), frequency=np.asarray(g.frequency))
    bar = None

    def on_call(calls, running):
        nonlocal bar
        if log is None:
            return
        if bar is None:  # made after the first call, so that its compile notice is not broken into
            from tqdm.auto import tqdm

            bar = tqdm(desc=f"refining NoA {noa}", unit="call", file=log, dynamic_ncols=True,
                       bar_format="{desc}: {n} batched gradient calls{postfix} [{elapsed}]")
        bar.n = calls
        bar.set_postfix_str(f"{running} of {s_count} searches running")

    t0 = time.perf_counter()
    try:
        res = refine.refine_gaits(_point_models(points, protocol.repeats), starts, protocol.options(), protocol.ephe_config(noa),
                                  tol=tol, max_steps=REFINE_METHOD["max_steps"], method=REFINE_METHOD["method"],
                                  gradient=REFINE_METHOD["gradient"], amplitude_max=caps, on_call=on_call)
    finally:
        if bar is not None:
            bar.close()
    searches = [refine.refine_record(res, i) for i in range(s_count)]
    searches = json.loads(json.dumps(json_ready(searches)))  # as a re-read gives them back
    atomic_write_json(path, {"made_with": made_with, "calls": res.calls, "swims_total": res.swims_total,
                             "wall_s": time.perf_counter() - t0, "searches_sha256": json_digest(searches),
                             "searches": searches})
    return searches


def _gammas(records) -> np.ndarray:
    """γ (S, 2·NoA) of the refined gaits of :func:`refine_group`'s records."""
    gaits = [Gait(amplitude=np.asarray(r["gait"]["amplitude_V"]), phase=np.asarray(r["gait"]["phase_cycles"]),
                  frequency=np.asarray(r["gait"]["frequency_Hz"])) for r in records]
    return np.stack([np.asarray(gait_to_vector(g)) for g in gaits])


#: what a repeat's ``refinement`` keeps of :func:`~mubot_jax.optimise.refine.refine_record` (its gait
#: and start are the repeat's ``best_gait`` and ``ephe.gait``)
_REFINEMENT_KEYS = ("reward_m_s", "start_reward_m_s", "residual", "tol", "converged", "status", "steps",
                    "rejected_trials", "swims", "method", "gradient", "projected_start", "amplitude_max_V",
                    "frequency_band_Hz", "active_bounds", "d_speed_d_cap_m_s_per_V", "d_speed_d_band_top_m_s_per_Hz",
                    "d_speed_d_band_bottom_m_s_per_Hz", "grad")


def analyse_group(protocol, out, noa, points, *, log=None) -> list:
    """Every repeat of every point of a finished group: a list (per point) of lists (per repeat) of
    records — the optimum's gait and its exact reward (m/s, cm/s, BL/s), EPHE's own result
    (``ephe``: the final mean gait and its reward), the refinement's certificate (``refinement``,
    None when ``protocol.refine`` is off, and then the optimum is EPHE's gait), the best sampled
    rollout, final σ, invalid count, learning curve and :func:`~mubot_jax.study.analysis.analyze`'s
    numbers of the optimum."""
    cfg = protocol.ephe_config(noa)
    opts = protocol.options()
    path = checkpoint_path(out, noa)
    states, curves, done, _ = load_checkpoint(path, protocol, noa, len(points))
    if done != protocol.updates:
        raise RuntimeError(f"{path} holds {done} of {protocol.updates} updates; cannot finalise it")
    stacked = group_models(protocol, points)
    R, m = protocol.repeats, protocol.rollouts
    s_count = len(points) * R
    scale = amplitude_scales(protocol, points)
    gam_mean = np.asarray(ephe.scale_amplitudes(ephe.to_gait_vector(states.mean, cfg), scale, noa))  # (S, D)
    gam_best = np.asarray(ephe.scale_amplitudes(ephe.to_gait_vector(states.best_z, cfg), scale, noa))

    def exact_rewards(*gamma_sets):
        """Each search's reward at each of ``gamma_sets`` ((S, D) each), in the update's compiled
        shape (S searches × M lanes, every lane its search's model): a search's M lanes carry up
        to M of its gaits per call, the rest padded with copies.  Each lane is its own swim in one
        program, so a gait's lane does not change its bits; two sets cost one call, not two."""
        rewards = []
        for start in range(0, len(gamma_sets), m):
            per = np.stack(gamma_sets[start:start + m], axis=1)  # (S, k, D), k ≤ M
            pad = np.concatenate([per, np.repeat(per[:, -1:], m - per.shape[1], axis=1)], axis=1)
            r = np.asarray(batch_rewards(stacked, vector_to_gait(jnp.asarray(pad.reshape(s_count * m, -1))), opts))
            rewards += list(r.reshape(s_count, m)[:, :per.shape[1]].T)
        return rewards

    refined = refine_group(protocol, out, noa, points, gam_mean, log=log) if protocol.refine else None
    if refined is None:
        gam_opt, (final,) = gam_mean, exact_rewards(gam_mean)
        speed_opt = final
    else:
        gam_opt = _gammas(refined)
        final, speed_opt = exact_rewards(gam_mean, gam_opt)
    per_point = []
    for c, point in enumerate(points):
        bl = float(point.model.body_length)
        reps = []
        for r in range(R):
            i = c * R + r
            g = vector_to_gait(jnp.asarray(gam_opt[i]))
            gait = Gait(amplitude=np.asarray(g.amplitude), phase=np.asarray(g.phase), frequency=np.asarray(g.frequency))
            speed = float(speed_opt[i])
            reps.append({
                "repeat": r,
                "best_gait": gait_record(gam_opt[i]),
                "final_speed_m_s": speed,
                "final_speed_cm_s": speed * 100,
                "final_speed_BL_s": speed / bl,
                "ephe": {"gait": gait_record(gam_mean[i]), "speed_m_s": float(final[i]),
                         "speed_cm_s": float(final[i]) * 100},
                "refinement": None if refined is None else {k: refined[i][k] for k in _REFINEMENT_KEYS},
                "best_sampled": {"gait": gait_record(gam_best[i]), "reward_m_s": float(np.asarray(states.best_reward)[i])},
                "final_sigma": np.asarray(states.std[i]).tolist(),
                "n_invalid": int(np.asarray(states.n_invalid)[i]),
                "learning_curve": {k: curves[k][:, i].tolist() for k in ("mean_reward", "max_reward", "n_invalid")},
                "analysis": analyze(point.model, gait, opts, reward=speed),
            })
        per_point.append(reps)
    return per_point


def best_repeat(reps) -> int:
    """Index of the fastest repeat with a finite speed (0 when none has one)."""
    speeds = np.array([rp["final_speed_m_s"] for rp in reps])
    return int(np.nanargmax(np.where(np.isfinite(speeds), speeds, -np.inf))) if np.any(np.isfinite(speeds)) else 0


def balancing(thrust: dict):
    """The mechanism with the largest mean thrust (the one that balances friction), or None."""
    others = {k: v for k, v in thrust.items() if k != "friction" and v is not None}
    if not others:
        return None
    return max(others, key=lambda k: others[k])


def failures(records: list, kind: str) -> dict:
    """``no_result``: names of the records (``kind``: ``"case"`` or ``"point"``) none of whose repeats
    has a finite speed; ``diverged``: name → non-finite rewards its searches met (all repeats), for
    the records with any.  EPHE ranks only the finite rewards, so such a record was searched over
    part of its gait space only; the command line says so."""
    def finite(v):
        return v is not None and math.isfinite(v)

    no_result = [r[kind]["name"] for r in records if not finite(r["summary"]["speed_cm_s"])]
    diverged = {r[kind]["name"]: n for r in records if (n := sum(int(rp["n_invalid"]) for rp in r["repeats"]))}
    return {"no_result": no_result, "diverged": diverged}


def speed_stats(reps) -> dict:
    """Mean and sd of the repeats' speeds (cm/s) over those with a result (None when none has one)."""
    speeds = np.array([rp["final_speed_m_s"] for rp in reps])
    ok = np.isfinite(speeds)
    return {"speed_cm_s_mean": float(np.mean(speeds[ok]) * 100) if ok.any() else None,
            "speed_cm_s_std": float(np.std(speeds[ok]) * 100) if ok.any() else None}


def _spread_percent(speeds) -> float | None:
    """The repeats' coefficient of variation sd/mean, %, over those with a result (None for fewer
    than two)."""
    v = np.asarray([x for x in speeds if x is not None and math.isfinite(x)], dtype=float)
    return float(np.std(v) / abs(np.mean(v)) * 100) if len(v) >= 2 and np.mean(v) != 0 else None


def _ephe_speed(rp) -> float | None:
    """A repeat's EPHE speed, m/s (its final speed in a folder from before the refinement)."""
    e = rp.get("ephe")
    return e["speed_m_s"] if isinstance(e, dict) else rp["final_speed_m_s"]


def optimum_summary(reps, best: int) -> dict:
    """What a case or point summary says of its optimum beside the speed: EPHE's own result (the
    best repeat's speed before refinement and the repeats' mean), the repeat-to-repeat spread
    before (``ephe_spread_percent``) and after (``spread_percent``) refinement, and the best
    repeat's certificate — ``certified`` (the KKT test passed), its ``residual``, the
    ``active_bounds`` and the envelope multipliers ∂U*/∂e_max, ∂U*/∂f_max (cm/s per V, per Hz).
    The certificate's keys are None when the study ran without refinement."""
    ephe_speeds = [_ephe_speed(rp) for rp in reps]
    finite = [v for v in ephe_speeds if v is not None and math.isfinite(v)]
    ref = reps[best].get("refinement")

    def cm(v):
        return None if v is None else v * 100

    return {
        "ephe_speed_cm_s": max(finite) * 100 if finite else None,
        "ephe_speed_cm_s_mean": float(np.mean(finite)) * 100 if finite else None,
        "ephe_spread_percent": _spread_percent(ephe_speeds),
        "spread_percent": _spread_percent([rp["final_speed_m_s"] for rp in reps]),
        "certified": None if ref is None else bool(ref["converged"]),
        "residual": None if ref is None else ref["residual"],
        "active_bounds": None if ref is None else list(ref["active_bounds"]),
        "d_speed_d_cap_cm_s_per_V": None if ref is None else cm(ref["d_speed_d_cap_m_s_per_V"]),
        "d_speed_d_band_top_cm_s_per_Hz": None if ref is None else cm(ref["d_speed_d_band_top_m_s_per_Hz"]),
    }


def optimum_columns(rp) -> dict:
    """A repeat's results.csv columns of its optimum: EPHE's speed, and the refinement's status,
    residual, active bounds (space-separated) and multipliers (empty without refinement)."""
    ref = rp.get("refinement")
    v = _ephe_speed(rp)
    return {
        "ephe_speed_cm_s": None if v is None else v * 100,
        "refine_status": None if ref is None else ref["status"],
        "refine_residual": None if ref is None else ref["residual"],
        "active_bounds": None if ref is None else " ".join(ref["active_bounds"]),
        "d_speed_d_cap_cm_s_per_V": None if ref is None or ref["d_speed_d_cap_m_s_per_V"] is None
        else ref["d_speed_d_cap_m_s_per_V"] * 100,
        "d_speed_d_band_top_cm_s_per_Hz": None if ref is None or ref["d_speed_d_band_top_m_s_per_Hz"] is None
        else ref["d_speed_d_band_top_m_s_per_Hz"] * 100,
    }


# ---- the run loop of every study ----------------------------------------------------------------

#: written last, after every record and results file: the study is finished and analysed
FINISHED_FILE = "finished.json"


class Study:
    """What :func:`run_study` needs of a study; the sweep and explore subclass it.

    ``settings`` (with ``protocol`` and ``to_dict()``), ``noun`` (how messages name it) and
    ``analysis_version`` (bump when the analysis or the records change, so that finished folders
    are re-analysed once by the new code instead of being served stale); ``legacy_settings``:
    settings added after the folder format's first folders, with the value a folder lacking the
    key was made with.  Subclasses implement :meth:`groups`, :meth:`finished_records`,
    :meth:`finalise` and :meth:`summarise`.
    """

    noun = "study"
    analysis_version = 1
    legacy_settings: dict = {}
    #: what :meth:`finalise` writes, as globs under the folder.  ``finished.json`` keeps their
    #: digests, and a finished folder is served only while they match: a file edited, truncated or
    #: deleted after the study finished is re-derived from the checkpoints, saying so
    derived_files: tuple = ("results.csv",)

    def __init__(self, settings):
        self.settings = settings

    def groups(self) -> dict:
        """``{noa: [Point, …]}`` in the order the groups run."""
        raise NotImplementedError

    def finished_records(self, out: Path, log):
        """The records of a folder finished by this code, checked, or None when one is missing or
        damaged (the folder is then finalised again from its checkpoints; say why on ``log``)."""
        raise NotImplementedError

    def finalise(self, out: Path, groups: dict, log=None) -> list:
        """Analyse every group and write the records and results files; returns the records
        (progress of long steps, the refinement's, on ``log``)."""
        raise NotImplementedError

    def summarise(self, out: Path, records: list) -> dict:
        """The study's part of :func:`run_study`'s result, and ``done`` (what the closing line counts)."""
        raise NotImplementedError

    def finished_marker(self) -> dict:
        return {"settings_hash": settings_hash(self.settings.to_dict()), "analysis_version": self.analysis_version}

    def derived_digests(self, out: Path) -> dict:
        """``{path relative to out: sha256}`` of the files :attr:`derived_files` names."""
        files = sorted({p for pattern in self.derived_files for p in out.glob(pattern) if p.is_file()})
        return {p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}

    def changed_derived_files(self, out: Path) -> list:
        """The derived files that differ from what finished the folder (edited, truncated, deleted),
        by the digests in ``finished.json``; [] for a folder finished before digests were kept.
        :class:`DamagedFile` for a file the study did not write where its records go (re-deriving
        could not remove it, and the report would read it)."""
        try:
            kept = json.loads((out / FINISHED_FILE).read_text()).get("files")
        except (OSError, ValueError, AttributeError):
            return []
        if not isinstance(kept, dict):
            return []
        now = self.derived_digests(out)
        extra = sorted(set(now) - set(kept))
        if extra:
            raise DamagedFile(f"{out / extra[0]} is not a file this {self.noun} wrote; move it out of {out} "
                              "and rerun the same command")
        return sorted(k for k in kept if now.get(k) != kept[k])

    def is_marked_finished(self, out: Path) -> bool:
        """``finished.json`` of these settings and this analysis version, and ``results.csv``, exist."""
        try:
            rec = json.loads((out / FINISHED_FILE).read_text())
        except (OSError, ValueError):
            return False
        marker = self.finished_marker()
        return (isinstance(rec, dict) and {k: rec.get(k) for k in marker} == marker
                and (out / "results.csv").is_file())


def run_study(study: Study, out, *, progress: bool = True, stop_after_updates: int | None = None,
              callback=None, log="stderr") -> dict:
    """Run (or continue) ``study`` into ``out``.  Returns a dict: ``complete``, ``rollouts`` (run in
    this call), ``wall_s``; once complete also ``rollouts_per_s`` and the study's summary
    (:meth:`Study.summarise`).

    ``stop_after_updates``: stop (after checkpointing) once this many updates ran in this call — a
    test hook that simulates an interruption.  ``callback(noa, update)`` runs after each update's
    checkpoint (raising in it interrupts the run; rerunning continues).  ``log``: where progress
    and the closing line go — ``"stderr"`` (``sys.stderr`` at the time of the call), a text
    stream, or None for silence.
    """
    if log == "stderr":
        log = sys.stderr
    # a multi-process run (mubot_jax.distributed): every process runs the same study, process 0
    # alone touches the folder (its refusals are raised on every process)
    distributed.check_same_settings(f"{study.noun} settings", json.dumps(study.settings.to_dict(), sort_keys=True))
    writer = distributed.is_writer()
    with contextlib.ExitStack() as stack:
        error = None
        if writer:
            try:
                out = ensure_folder(out)
                stack.enter_context(folder_lock(out))  # a second run on this folder is refused, not raced
                check_settings(out, study.settings, legacy=study.legacy_settings)
                stale = clear_stale_temp_files(out)
                if stale and log is not None:
                    print(f"removed {len(stale)} temp file(s) left in {out} by an interrupted write", file=log)
            except (ValueError, OSError) as exc:
                error = exc
        distributed.writer_outcome(error)
        t0 = time.perf_counter()
        groups = study.groups()
        n_roll, stopped, t_opt = optimise(study.settings.protocol, out, groups, progress=progress,
                                          stop_after_updates=stop_after_updates, callback=callback, log=log)
        if stopped:
            return {"complete": False, "rollouts": n_roll, "wall_s": time.perf_counter() - t0}
        if not writer:  # the writer analyses the study on its own devices; wait until it has
            distributed.barrier(f"{study.noun} analysed")
            return {"complete": True, "rollouts": n_roll, "wall_s": time.perf_counter() - t0, "writer": False}
        result = _finish(study, out, groups, n_roll, t_opt, t0, progress, log)
        distributed.barrier(f"{study.noun} analysed")
        return result


def _finish(study, out: Path, groups: dict, n_roll: int, t_opt: float, t0: float, progress: bool, log) -> dict:
    """The writer's part of :func:`run_study` after the updates (inside the folder lock): serve a
    verified finished folder, or analyse the study and mark the folder finished."""
    records = None
    if n_roll == 0 and study.is_marked_finished(out):
        changed = study.changed_derived_files(out)
        if changed and log is not None:
            shown = ", ".join(changed[:3]) + (f" and {len(changed) - 3} more" if len(changed) > 3 else "")
            print(f"{shown} in {out} changed after the {study.noun} finished: re-analysing the {study.noun} "
                  "from its checkpoints (its records and results files are derived from them)", file=log)
        records = None if changed else study.finished_records(out, log)
    if records is not None:
        # finished earlier and analysed by this version of the analysis: nothing to redo
        if log is not None:
            print(f"{study.noun} already finished in {out} (delete {out / FINISHED_FILE} to re-analyse)", file=log)
        summary = study.summarise(out, records)
        return {"complete": True, "rollouts": 0, "wall_s": time.perf_counter() - t0, "rollouts_per_s": 0.0,
                **summary}
    records = study.finalise(out, groups, log=log if progress else None)
    atomic_write_json(out / FINISHED_FILE, {**study.finished_marker(), "files": study.derived_digests(out),
                                            "software": software()})
    wall = time.perf_counter() - t0
    rate = n_roll / t_opt if t_opt > 0 and n_roll else 0.0
    summary = study.summarise(out, records)
    if log is not None:
        work = (f"{n_roll} rollouts in {t_opt:.1f} s ({rate:.1f} rollouts/s)" if n_roll else
                "no updates left to run (finished earlier; re-analysed)")
        print(f"{study.noun} done: {summary['done']} in {out}; wall {wall:.1f} s, {work}", file=log)
    return {"complete": True, "rollouts": n_roll, "wall_s": wall, "rollouts_per_s": rate, **summary}
