"""A gait file is a complete swimmer: the robot, the gait and the swim that produced a recorded speed.

``simulate --gait FILE`` and ``animate --gait FILE`` rebuild exactly the robot of the file, so the
speed they print is the one the file records.  The files understood:

* ``optimize --out`` (gradient, EPHE, power objectives) and ``optimize --codesign --out``: the
  ``model`` entry (every field of :class:`~mubot_jax.physics.model.Model`, co-designed ones
  included, :func:`~mubot_jax.physics.model.model_to_dict`), ``gait``, ``duration``/``window``/``dt``.
  An ``optimize`` file written before the ``model`` entry existed is rebuilt from its ``noa``,
  ``stiffness``, ``ca``, ``cp``, ``ar``, ``cf``, ``cd`` and ``resistance``; a co-design file of that
  age cannot be (its design is not all recorded) and is refused.
* a sweep's case record (``cases/<name>.json``): the case's model under the sweep's recorded
  settings and the best repeat's final gait.
* an explore point record (``points/<name>.json``): the point's model under its folder's
  ``settings.json`` and the best repeat's final gait.
* a bare gait record (``amplitude_V``, ``phase_cycles``, ``frequency_Hz``): the gait only; the model
  and the swim come from the flags.

A model or swim flag given on the command line overrides the file's value, and the command says so.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from . import UsageError

#: the model flags of :func:`~mubot_jax.commands.swim_args.add_model_args` (argparse dests)
MODEL_FLAGS = ("noa", "stiffness", "hm", "ca", "cp", "ar", "cf", "cd", "resistance")
#: the swim flags a file records
SWIM_FLAGS = ("duration", "window", "dt")


@dataclasses.dataclass(frozen=True)
class SwimmerFile:
    """What one file holds: ``kind`` (how messages name it), ``model`` (None for a bare gait
    record), ``gait``, ``swim`` (``{"duration", "window", "dt"}``, s; empty for a bare gait),
    ``labels`` (stiffness and HM labels for printing) and ``speed_m_s`` (recorded, or None)."""

    path: str
    kind: str
    model: Any
    gait: Any
    swim: dict
    labels: dict
    speed_m_s: float | None


def _number(doc: dict, key: str, path: str) -> float:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UsageError(f"--gait {path!r}: {key} must be a number, got {v!r}")
    return float(v)


#: a gait file's gait fields: one gait, so a list of NoA numbers or one number (make_gait takes a
#: batch too, which a file's one swim cannot use: an array of arrays failed later, in a traceback)
_GAIT_FIELDS = (("amplitude_V", 1, "a list of one voltage per actuator"),
                ("phase_cycles", 1, "a list of one phase per actuator"), ("frequency_Hz", 0, "one number"))


def _gait(record, path: str):
    import numpy as np

    from ..physics.gait import gait_from_dict

    if not isinstance(record, dict):
        raise UsageError(f"--gait {path!r} holds no gait record (amplitude_V, phase_cycles, frequency_Hz)")
    for key, ndim, what in _GAIT_FIELDS:
        if key not in record:
            continue  # gait_from_dict names what is missing
        try:
            shape = np.shape(record[key])
        except ValueError:  # a ragged list of lists
            shape = None
        if shape is None or len(shape) != ndim:
            got = ("a ragged list of lists" if shape is None else f"{record[key]!r}" if shape == ()
                   else f"an array of shape {shape}")
            raise UsageError(f"--gait {path!r}: {key} must be {what} (a gait file holds one gait), got {got}")
    try:
        return gait_from_dict(record)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--gait {path!r}: {exc}") from None


def _swim(doc: dict, path: str) -> dict:
    return {k: _number(doc, k, path) for k in SWIM_FLAGS}


def _optimize_file(doc: dict, path: str) -> SwimmerFile:
    from ..physics.model import model_from_dict
    from ..study.cases import make_model, parse_stiffness

    legacy = ("noa", "stiffness", "ca", "cp", "ar", "cf", "cd", "resistance")
    if "model" not in doc and doc.get("method") != "codesign" and not all(k in doc for k in legacy):
        # a gait with a few notes beside it, not an optimize result: the flags are the model
        return SwimmerFile(path, "gait record", None, _gait(doc.get("gait"), path), {}, {}, None)
    kind = "co-design result" if doc.get("method") == "codesign" else "optimize result"
    labels = {"stiffness": str(doc.get("stiffness", "")), "hm": str(doc.get("hm") or "")}
    try:
        if "model" in doc:
            model = model_from_dict(doc["model"])
        elif doc.get("method") == "codesign":
            raise UsageError(f"--gait {path!r}: a co-design result written before results recorded their whole "
                             "model; its design cannot be rebuilt exactly: rerun 'mubot-jax optimize --codesign'")
        else:
            model = make_model(int(doc["noa"]), parse_stiffness(str(doc["stiffness"])), None,
                               **{k: _number(doc, k, path) for k in ("ca", "cp", "ar", "cf", "cd", "resistance")})
    except (KeyError, ValueError, TypeError) as exc:
        raise UsageError(f"--gait {path!r}: its model cannot be rebuilt ({exc})") from None
    speed = doc.get("best_reward_m_s")
    return SwimmerFile(path, kind, model, _gait(doc.get("gait"), path), _swim(doc, path), labels,
                       float(speed) if isinstance(speed, (int, float)) and not isinstance(speed, bool) else None)


def _best_repeat_gait(doc: dict, path: str):
    summary, reps = doc.get("summary"), doc.get("repeats")
    if not (isinstance(summary, dict) and isinstance(reps, list) and reps):
        raise UsageError(f"--gait {path!r}: a study record needs its summary and repeats")
    best = summary.get("best_repeat", 0)
    if isinstance(best, bool) or not isinstance(best, int) or not 0 <= best < len(reps) or not isinstance(reps[best], dict):
        raise UsageError(f"--gait {path!r}: best_repeat {best!r} names no repeat")
    speed = reps[best].get("final_speed_m_s")
    return _gait(reps[best].get("best_gait"), path), (float(speed) if isinstance(speed, (int, float)) else None)


def _settings_options(settings: dict, path: str):
    """(ModelOptions, swim) of a study's flat settings (a folder from before a model option existed
    was made with the option's legacy value)."""
    from ..study.settings import ModelOptions
    from ..study.sweep import LEGACY_SETTINGS

    if not isinstance(settings, dict):
        raise UsageError(f"--gait {path!r}: the study's settings are missing")
    get = {**LEGACY_SETTINGS, **settings}
    try:
        options = ModelOptions(pressure_planes=get["pressure_planes"], stiffness_scale=get["stiffness_scale"])
    except (KeyError, ValueError, TypeError) as exc:
        raise UsageError(f"--gait {path!r}: the study's model options cannot be read ({exc})") from None
    return options, _swim(settings, path)


def _case_record(doc: dict, path: str) -> SwimmerFile:
    from ..study.cases import make_model

    case = doc["case"]
    options, swim = _settings_options(doc.get("settings"), path)
    gait, speed = _best_repeat_gait(doc, path)
    try:
        model = make_model(int(case["noa"]), case["stiffness"], case["hm"], ar=float(case["ar"]),
                           cf=float(case["cf"]), cd=float(case["cd"]), resistance=float(doc["settings"]["resistance"]),
                           fin_stiffness_ratio=float(case.get("fin_stiffness_ratio", doc["settings"].get(
                               "fin_stiffness_ratio"))), options=options)
    except (KeyError, ValueError, TypeError) as exc:
        raise UsageError(f"--gait {path!r}: the case's model cannot be rebuilt ({exc})") from None
    return SwimmerFile(path, f"sweep case {case.get('name', '')}".strip(), model, gait, swim,
                       {"stiffness": str(case["stiffness"]), "hm": str(case["hm"])}, speed)


def _point_record(doc: dict, path: str) -> SwimmerFile:
    from ..io import read_json
    from ..study.explore import point_model

    settings_path = Path(path).resolve().parent.parent / "settings.json"
    if not settings_path.is_file():
        raise UsageError(f"--gait {path!r}: an explore point record is read with its folder's settings.json, "
                         f"and {str(settings_path)!r} is missing")
    folder = read_json(settings_path, "settings")
    options, swim = _settings_options(folder.get("settings") if isinstance(folder, dict) else None, path)
    point = doc["point"]
    gait, speed = _best_repeat_gait(doc, path)
    try:
        model = point_model(point, options)
    except (KeyError, ValueError, TypeError) as exc:
        raise UsageError(f"--gait {path!r}: the point's model cannot be rebuilt ({exc})") from None
    stiffness = point["stiffness"]
    return SwimmerFile(path, f"explore point {point.get('name', '')}".strip(), model, gait, swim,
                       {"stiffness": stiffness if isinstance(stiffness, str) else f"{stiffness:g}",
                        "hm": str(point["hm"])}, speed)


def load_swimmer_file(path: str) -> SwimmerFile:
    """The swimmer of a gait file (module docstring); one-line ``UsageError``/``FileNotFoundError``
    naming the file when it is not one."""
    from ..io import read_json

    if os.path.isdir(path):
        raise UsageError(f"--gait {path!r} is a folder, not a gait file")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"--gait: no such file: {path!r}")
    doc = read_json(path, "gait record")
    if not isinstance(doc, dict):
        raise UsageError(f"--gait {path!r} holds no gait record (amplitude_V, phase_cycles, frequency_Hz)")
    if isinstance(doc.get("case"), dict):
        return _case_record(doc, path)
    if isinstance(doc.get("point"), dict):
        return _point_record(doc, path)
    if "gait" in doc:
        return _optimize_file(doc, path)
    return SwimmerFile(path, "gait record", None, _gait(doc, path), {}, {}, None)


def given(args) -> set:
    """The flags typed on the command line (argparse dests; :class:`~.arguments.Given`)."""
    return set(getattr(args, "given", None) or ())


def swimmer_model(file: SwimmerFile, args):
    """``(model, labels, notes)``: the file's model with the model flags that were typed applied
    over it; ``notes`` lists each override, for the command to print."""
    from ..study.cases import HYDRO_PRESETS, make_model, parse_hm, parse_stiffness

    model, labels = file.model, dict(file.labels)
    typed = given(args) & set(MODEL_FLAGS)
    notes = []
    if "noa" in typed and args.noa != model.noa:
        raise UsageError(f"--gait {file.path!r} holds a gait for NoA={model.noa}, but --noa {args.noa} was given")
    changes: dict[str, float] = {}
    if "hm" in typed:
        hm = parse_hm(args.hm)
        changes["ca"], changes["cp"] = (float(v) for v in HYDRO_PRESETS[hm])
        notes.append(f"--hm {hm} (the file's {labels.get('hm') or 'custom'})")
        labels["hm"] = hm
    for flag in ("ca", "cp", "cf", "cd", "resistance"):
        if flag in typed:
            changes[flag] = float(getattr(args, flag))
            notes.append(f"--{flag} {getattr(args, flag):g} (the file's {float(getattr(model, flag)):g})")
            if flag in ("ca", "cp"):
                labels["hm"] = ""
    if changes:
        model = model.with_(**changes)
    if typed & {"stiffness", "ar"}:  # Eq. 13 ties K̃_b to AR: rebuild the springs through make_model
        stiffness = parse_stiffness(args.stiffness) if "stiffness" in typed else float(model.normalized_stiffness_nmm)
        ar = float(args.ar) if "ar" in typed else float(model.aspect_ratio)
        rebuilt = make_model(model.noa, stiffness, None, ca=float(model.ca), cp=float(model.cp), ar=ar,
                             cf=float(model.cf), cd=float(model.cd), resistance=float(model.resistance),
                             fin_stiffness_ratio=float(model.fin_stiffness_ratio), pressure_planes=model.pressure_planes)
        model = model.with_(segment_length=rebuilt.segment_length, joint_stiffness=rebuilt.joint_stiffness)
        if "stiffness" in typed:
            notes.append(f"--stiffness {args.stiffness} (the file's {labels.get('stiffness') or 'custom'})")
            labels["stiffness"] = stiffness if isinstance(stiffness, str) else f"{stiffness:g}"
        if "ar" in typed:
            notes.append(f"--ar {args.ar:g} (the file's {float(file.model.aspect_ratio):g})")
    return model, labels, notes
