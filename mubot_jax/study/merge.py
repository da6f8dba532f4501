"""Join studies run apart: sweep or explore folders that split one study by NoA (one group per host,
say) into the folder the whole study would have made.

A study's NoA groups are independent — each group's searches draw their PRNG streams from (seed,
NoA, point, repeat) alone (:func:`mubot_jax.study.engine.search_keys`) — so the EPHE checkpoint of
a group run in a folder of its own *is* that group's checkpoint in the whole study.  The merge
checks every source folder (same kind of study, the same settings but for their NoA values, which
must not overlap; every group's checkpoint complete and vouched for by its journal), copies the
checkpoints (and their refinements) into the new folder under the merged settings, and analyses
the merged study there from them, as a rerun of the whole study would: the records, results.csv,
the summary and figures of the whole study, byte for byte (tests/test_merge.py).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from ..io import ensure_folder, folder_lock, is_own_bookkeeping
from . import engine
from .results import read_settings, study_kind


def _noa_of(settings: dict, kind: str) -> list:
    if kind == "sweep":
        return list(settings["noa"])
    axes = dict((n, v) for n, v in settings["grid"])
    return list(axes.get("noa", [None]))


def _without_noa(settings: dict, kind: str) -> dict:
    d = dict(settings)
    if kind == "sweep":
        d.pop("noa")
    else:
        d["grid"] = [[n, v] for n, v in d["grid"] if n != "noa"]
    return d


def _settings_object(d: dict, kind: str):
    fields = {k: v for k, v in d.items() if k not in ("dtype", "format")}
    if kind == "sweep":
        from .sweep import SweepSettings

        for k in ("noa", "stiffness", "hm"):
            fields[k] = tuple(fields[k])
        return SweepSettings(**fields)
    from .explore import ExploreSettings

    return ExploreSettings(**fields)


def merged_settings(folders) -> tuple:
    """``(kind, settings)`` of the study the ``folders`` split by NoA ("sweep" or "explore", and its
    SweepSettings or ExploreSettings with every folder's NoA values); ``ValueError`` in one line
    naming the folder whose settings disagree (other than in NoA), whose NoA values another folder
    has too, or which is of another kind."""
    folders = [Path(f) for f in folders]
    if len(folders) < 2:
        raise ValueError("give at least two folders to merge")
    recs = [read_settings(f) for f in folders]
    kind = study_kind(recs[0])
    first = _without_noa(recs[0], kind)
    seen: dict = {}
    for f, rec in zip(folders, recs):
        if study_kind(rec) != kind:
            raise ValueError(f"{f} holds an {study_kind(rec)} study and {folders[0]} a {kind}: merge studies of one "
                             "kind")
        other = _without_noa(rec, kind)
        if other != first:
            diff = sorted(k for k in set(other) | set(first) if other.get(k) != first.get(k))
            raise ValueError(f"{f} was made with other settings than {folders[0]} (differs in: {', '.join(diff)}); "
                             "only the NoA values may differ between the folders of one study")
        for n in _noa_of(rec, kind):
            if n in seen:
                raise ValueError(f"{f} and {seen[n]} both hold NoA {n}; each NoA group must come from one folder")
            seen[n] = f
    noas = sorted(seen)
    d = dict(recs[0])
    if kind == "sweep":
        d["noa"] = noas
    else:
        d["grid"] = [["noa", noas], *_without_noa(recs[0], kind)["grid"]]
    return kind, _settings_object(d, kind), {n: seen[n] for n in noas}


def merge_studies(out, folders, *, progress: bool = True, log="stderr") -> dict:
    """Merge the ``folders`` (a study split by NoA, :func:`merged_settings`) into the new folder
    ``out`` and analyse it there: :func:`~mubot_jax.study.sweep.run_sweep`'s or
    :func:`~mubot_jax.study.explore.run_explore`'s result, with ``kind`` and ``settings`` added.
    Every group's checkpoint is checked (complete, the one its journal names) before anything is
    written; ``out`` must be new or empty."""
    kind, settings, source = merged_settings(folders)
    from .explore import ExploreStudy, run_explore
    from .sweep import SweepStudy, run_sweep

    study = SweepStudy(settings) if kind == "sweep" else ExploreStudy(settings)
    protocol, groups = settings.protocol, study.groups()
    for noa, points in groups.items():  # every group complete and vouched for, before any write
        path = engine.checkpoint_path(source[noa], noa)
        if not path.is_file():
            raise ValueError(f"{source[noa]} has no checkpoint of NoA {noa} ({path}); finish that study first")
        done = engine.load_checkpoint(path, protocol, noa, len(points))[2]
        if done != protocol.updates:
            raise ValueError(f"{path} holds {done} of {protocol.updates} updates; finish the study in "
                             f"{source[noa]} first (rerun its command)")
    out = ensure_folder(out)
    if any(not is_own_bookkeeping(p) for p in out.iterdir()):
        raise ValueError(f"{out} is not empty; merge into a new folder")
    with folder_lock(out):
        engine.check_settings(out, settings, legacy=study.legacy_settings)
        for noa in groups:
            engine.adopt_checkpoint(engine.checkpoint_path(source[noa], noa), engine.checkpoint_path(out, noa))
            refined = engine.refinement_path(source[noa], noa)
            if refined.is_file():  # computed from that very checkpoint: reused as it is
                shutil.copy2(refined, engine.refinement_path(out, noa))
    run = run_sweep if kind == "sweep" else run_explore
    res = run(settings, out, progress=progress, log=log)
    return {**res, "kind": kind, "settings": settings}
