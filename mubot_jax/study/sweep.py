"""The paper's 36-case gait-optimisation sweep (Table I × 3 repeats × 40 EPHE updates), resumable.

Python API::

    from mubot_jax.study.sweep import SweepSettings, run_sweep
    from mubot_jax.study.report import write_report
    run_sweep(SweepSettings(), "results/sweep")            # the paper protocol
    write_report("results/sweep")                          # Figs. 4-7 and summary.md
    run_sweep(SweepSettings.quick(), "/tmp/q")             # a smoke run

Per NoA group, each EPHE update is ONE :func:`~mubot_jax.optimise.policy_search.ephe_update` over
every rollout of every selected case and repeat (``stack_models``: one model per rollout).  After every update
the group's EPHE states and learning curves are checkpointed atomically; each update's PRNG key
is derived from (seed, NoA, case, repeat, update index), so an interrupted run continues exactly
where it stopped and gives bit-identical results.  Results-folder layout: docs/ephe.md.
"""

from __future__ import annotations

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

from ..defaults import DEFAULT_UPDATES, DT, DURATION, SWEEP_REPEATS, WINDOW
from ..optimise import ephe
from ..xla import watch_compiles
from ..optimise.gait_space import check_seed
from ..optimise.policy_search import ephe_update
from ..physics.gait import Gait, gait_to_dict, vector_to_gait
from ..physics.model import stack_models
from ..physics.integrate import check_resolution
from ..physics.rollout import SimOptions, batch_rewards
from .analysis import analyze
from .io import (DamagedFile, atomic_write_bytes, atomic_write_json, clear_stale_temp_files, ensure_folder,
                 folder_lock, is_own_bookkeeping, read_json, write_csv)
from .protocol import (COIL_RESISTANCE, DEFAULT_PRESSURE_PLANES, DEFAULT_STIFFNESS_SCALE, FIN_STIFFNESS_RATIO,
                       HM_ORDER, HYDRO_PRESETS,
                       NOA_ORDER, PAPER_AR, PAPER_CD, PAPER_CF, PRESSURE_PLANES, STIFFNESS_ORDER, case_model,
                       case_name, normalized_stiffness_nmm, parse_hm, parse_stiffness_scale,
                       static_joint_amplitude_rad)

FORMAT_VERSION = 1
#: Settings added to format 1 after its first folders were written, with the value a folder whose
#: settings.json lacks the key was made with (the model before the option existed).
LEGACY_SETTINGS = {"pressure_planes": "every_plane", "stiffness_scale": "ar4", "fin_stiffness_ratio": FIN_STIFFNESS_RATIO}
_INIT_TAG = 0x1A17  # fold-in tag of the initial-mean keys (distinct from update indices' stream)
_UPDATE_TAG = 0x5A3D


class SettingsMismatch(ValueError):
    """The results folder was made with different settings."""


@dataclasses.dataclass(frozen=True)
class SweepSettings:
    """Everything that determines a sweep's results (stored as ``settings.json``)."""

    noa: tuple = NOA_ORDER
    stiffness: tuple = STIFFNESS_ORDER
    hm: tuple = HM_ORDER
    repeats: int = SWEEP_REPEATS
    updates: int = DEFAULT_UPDATES
    rollouts: int = ephe.DEFAULT_ROLLOUTS
    elite: int = ephe.DEFAULT_ELITE
    duration: float = DURATION
    window: float = WINDOW
    dt: float = DT
    seed: int = 0
    ar: float = PAPER_AR
    cf: float = PAPER_CF
    cd: float = PAPER_CD
    resistance: float = COIL_RESISTANCE
    amplitude_max: float = ephe.AMPLITUDE_MAX
    frequency_min: float = ephe.FREQUENCY_MIN
    frequency_max: float = ephe.FREQUENCY_MAX
    sigma_floor: float = ephe.SIGMA_FLOOR
    negative_rewards: str = "shift"
    pressure_planes: str = DEFAULT_PRESSURE_PLANES
    stiffness_scale: str = DEFAULT_STIFFNESS_SCALE
    fin_stiffness_ratio: float = FIN_STIFFNESS_RATIO

    def __post_init__(self):
        for name in ("noa", "stiffness", "hm"):  # one value may be given bare: noa=4, stiffness="H"
            v = getattr(self, name)
            if isinstance(v, (str, int, np.integer)):
                object.__setattr__(self, name, (v,))
            elif not isinstance(v, (tuple, list)):
                raise ValueError(f"{name} must be a value or a tuple of values, got {v!r}")
        if any(isinstance(n, bool) or not isinstance(n, (int, np.integer)) for n in self.noa):
            raise ValueError(f"noa must be distinct integers >= 1, got {self.noa!r}")
        noa = tuple(int(n) for n in self.noa)
        if not noa or any(n < 1 for n in noa) or len(set(noa)) != len(noa):
            raise ValueError(f"noa must be distinct integers >= 1, got {self.noa!r}")
        object.__setattr__(self, "noa", noa)
        st = tuple(str(s).strip().upper() for s in self.stiffness)
        bad = [s for s in st if s not in STIFFNESS_ORDER]
        if not st or bad or len(set(st)) != len(st):
            raise ValueError(f"stiffness must be distinct values of H, M, L, got {self.stiffness!r}")
        object.__setattr__(self, "stiffness", st)
        hm = [parse_hm(h) for h in self.hm]
        if not hm or len(set(hm)) != len(hm):
            raise ValueError(f"hm must be distinct, got {self.hm!r}")
        object.__setattr__(self, "hm", tuple(hm))
        for name in ("repeats", "updates", "rollouts", "elite"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        object.__setattr__(self, "seed", check_seed(self.seed))
        if not (isinstance(self.resistance, (int, float)) and math.isfinite(self.resistance) and self.resistance > 0):
            raise ValueError(f"resistance must be a finite number of ohms > 0, got {self.resistance!r}")
        if self.pressure_planes not in PRESSURE_PLANES:
            raise ValueError(f"pressure_planes must be one of {', '.join(PRESSURE_PLANES)}, got {self.pressure_planes!r}")
        object.__setattr__(self, "stiffness_scale", parse_stiffness_scale(self.stiffness_scale))
        for name in ("ar", "cf", "cd", "fin_stiffness_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= (0 if name != "ar" else 1e-9)):
                raise ValueError(f"{name} must be a finite number {'> 0' if name == 'ar' else '>= 0'}, got {v!r}")
            object.__setattr__(self, name, float(v))
        self.ephe_config(self.noa[0])  # validates rollouts/elite/bounds
        self.options()  # validates duration/window/dt
        check_resolution(self.frequency_max, self.dt, "frequency_max")

    @classmethod
    def quick(cls, **overrides) -> "SweepSettings":
        """A smoke preset (< 1 minute): NoA 2, 2 cases, 2 repeats, 2 updates × 8 rollouts, 1 s swims."""
        base = dict(noa=(2,), stiffness=("H",), hm=("HM-3", "HM-4"), repeats=2, updates=2, rollouts=8,
                    elite=4, duration=1.0, window=0.5)
        base.update(overrides)
        return cls(**base)

    def options(self) -> SimOptions:
        return SimOptions(dt=self.dt, duration=self.duration, window=self.window)

    def ephe_config(self, noa: int) -> ephe.EPHEConfig:
        return ephe.EPHEConfig(noa=noa, rollouts=self.rollouts, elite=self.elite,
                               amplitude_max=self.amplitude_max, frequency_min=self.frequency_min,
                               frequency_max=self.frequency_max, sigma_floor=self.sigma_floor,
                               negative_rewards=self.negative_rewards)

    def cases(self):
        return [(s, h) for s in self.stiffness for h in self.hm]

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d = {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
        d["dtype"] = jnp.dtype(jnp.result_type(float)).name
        d["format"] = FORMAT_VERSION
        return d


def settings_hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


# ---- settings / checkpoints ---------------------------------------------------------------------


def check_settings(out: Path, settings: SweepSettings) -> dict:
    """Create ``settings.json`` or refuse a folder made with different settings."""
    d = settings.to_dict()
    d_hash = settings_hash(d)
    path = out / "settings.json"
    if path.exists():
        old = read_json(path, "sweep's settings (settings.json)")
        if not (isinstance(old, dict) and isinstance(old.get("settings"), dict)):
            raise DamagedFile(f"{path} does not hold a sweep's settings (no 'settings' object); "
                              "use another --out folder")
        old_settings = old["settings"]
        if old.get("hash") == d_hash and old_settings == d:
            return d
        # a folder from before a setting existed was made with that setting's legacy value
        missing = {k: v for k, v in LEGACY_SETTINGS.items() if k not in old_settings}
        if missing and old.get("hash") == settings_hash(old_settings) and {**old_settings, **missing} == d:
            return d
        filled = {**old_settings, **missing}
        diff = sorted(k for k in set(d) | set(filled) if d.get(k) != filled.get(k))
        legacy = [f"{k}={missing[k]}" for k in diff if k in missing]
        note = (f"; the folder predates {', '.join(k for k in diff if k in missing)}, so it was made with "
                f"{', '.join(legacy)}" if legacy else "")
        raise SettingsMismatch(
            f"results folder {out} was made with different settings (differs in: {', '.join(diff) or 'hash'}{note}); "
            "rerun with the same options or use another --out folder"
        )
    elif out.exists() and any(not is_own_bookkeeping(p) for p in out.iterdir()):
        # (a temp file alone is the leftover of a crash during this very write, and the lock is
        # this run's own: the folder is ours)
        raise SettingsMismatch(f"{out} is not empty and has no settings.json; use another --out folder")
    atomic_write_json(path, {"hash": d_hash, "settings": d})
    return d


def _checkpoint_path(out: Path, noa: int) -> Path:
    return out / "checkpoints" / f"noa{noa}.npz"


def _save_checkpoint(path: Path, states: ephe.EPHEState, curves: dict, done: int, keys) -> None:
    buf = io.BytesIO()
    arrays = {f"state_{f.name}": np.asarray(getattr(states, f.name)) for f in dataclasses.fields(states)}
    arrays.update({f"curve_{k}": np.asarray(v) for k, v in curves.items()})
    np.savez(buf, updates_done=np.asarray(done), search_keys=np.asarray(keys), **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _load_checkpoint(path: Path, settings: "SweepSettings", noa: int):
    """A group's checkpoint, checked against ``settings`` before any of it is used:
    ``(states, curves, updates_done, search_keys)``.  :class:`DamagedFile` naming the file and what
    is wrong for anything unreadable, incomplete or inconsistent (truncated, bit-flipped, edited)."""
    fix = f"delete it to recompute NoA {noa} from the start (the other groups are kept)"

    def damaged(what):
        return DamagedFile(f"checkpoint {path} {what}; {fix}")

    if not path.is_file():
        raise damaged("is not a file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 - zip/npy errors of every kind mean the same: damaged
        raise damaged(f"cannot be read ({type(exc).__name__}: {exc})") from None
    fields = [f.name for f in dataclasses.fields(ephe.EPHEState)]
    need = ["updates_done", "search_keys", *(f"state_{f}" for f in fields),
            *(f"curve_{k}" for k in ("mean_reward", "max_reward", "n_invalid"))]
    missing = [k for k in need if k not in arrays]
    if missing:
        raise damaged(f"lacks {', '.join(missing)}")
    S, D, U, M = len(settings.cases()) * settings.repeats, settings.ephe_config(noa).dim, settings.updates, settings.rollouts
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
    states = ephe.EPHEState(**{f: jnp.asarray(arrays[f"state_{f}"]) for f in fields})
    curves = {k: arrays[f"curve_{k}"].copy() for k in ("mean_reward", "max_reward", "n_invalid")}
    return states, curves, done, arrays["search_keys"].copy()


# ---- one NoA group -------------------------------------------------------------------------------


def settings_case_model(settings: SweepSettings, noa: int, stiffness: str, hm: str):
    """The model of one case under ``settings`` (AR, C_f, C_d, R, the stiffness scale and the
    pressure planes from the settings)."""
    return case_model(noa, stiffness, hm, ar=settings.ar, cf=settings.cf, cd=settings.cd,
                      resistance=settings.resistance, stiffness_scale=settings.stiffness_scale,
                      pressure_planes=settings.pressure_planes, fin_stiffness_ratio=settings.fin_stiffness_ratio)


def _search_keys(settings: SweepSettings, noa: int):
    """Per search (case-major, repeat-minor) base keys, from (seed, NoA, case code, repeat) only,
    so a case's stream does not depend on which other cases are selected."""
    base = jax.random.fold_in(jax.random.PRNGKey(settings.seed), noa)
    keys, init_keys = [], []
    for s, h in settings.cases():
        code = STIFFNESS_ORDER.index(s) * len(HM_ORDER) + HM_ORDER.index(h)
        for r in range(settings.repeats):
            keys.append(jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(base, _UPDATE_TAG), code), r))
            # common random initial conditions: repeat r starts from the same η in every case of a NoA
            init_keys.append(jax.random.fold_in(jax.random.fold_in(base, _INIT_TAG), r))
    return np.stack([np.asarray(k) for k in keys]), np.stack([np.asarray(k) for k in init_keys])


def _group_models(settings: SweepSettings, noa: int):
    models = [settings_case_model(settings, noa, s, h) for s, h in settings.cases()]
    stacked = stack_models(models)
    per = settings.repeats * settings.rollouts
    return models, jax.tree_util.tree_map(lambda x: np.repeat(x, per, axis=0) if np.ndim(x) else x, stacked)


def _update_keys(search_keys, u: int):
    return jax.vmap(lambda k: jax.random.fold_in(k, u))(jnp.asarray(search_keys))


def _run_group(settings, out, noa, pbar, budget, callback):
    """Run/continue the EPHE updates of one NoA group.  Returns (rollouts done, stopped?)."""
    cfg = settings.ephe_config(noa)
    opts = settings.options()
    s_count = len(settings.cases()) * settings.repeats
    m = settings.rollouts
    path = _checkpoint_path(out, noa)
    search_keys, init_keys = _search_keys(settings, noa)
    if path.exists():
        states, curves, done, saved_keys = _load_checkpoint(path, settings, noa)
        if saved_keys.shape != search_keys.shape or not np.array_equal(saved_keys, search_keys):
            raise SettingsMismatch(f"checkpoint {path} does not match these settings; use another --out folder")
    else:
        states = ephe.batch_init(jnp.asarray(init_keys), cfg)
        curves = {k: np.full((settings.updates, s_count), np.nan) for k in ("mean_reward", "max_reward")}
        curves["n_invalid"] = np.zeros((settings.updates, s_count), np.int64)
        done = 0
        _save_checkpoint(path, states, curves, done, search_keys)
    if done >= settings.updates:
        return 0, False
    _, models = _group_models(settings, noa)
    n_roll = 0
    for u in range(done, settings.updates):
        if budget is not None and budget[0] <= 0:
            return n_roll, True
        states, info, _, _ = ephe_update(states, _update_keys(search_keys, u), models, opts, cfg)
        curves["mean_reward"][u] = np.asarray(info["mean_reward"])
        curves["max_reward"][u] = np.asarray(info["max_reward"])
        curves["n_invalid"][u] = np.asarray(info["n_invalid"])
        _save_checkpoint(path, states, curves, u + 1, search_keys)
        n_roll += s_count * m
        if pbar is not None:
            pbar.update(1)
            pbar.set_postfix(noa=noa, best=f"{np.nanmax(curves['max_reward'][u]) * 100:.2f}cm/s")
        if budget is not None:
            budget[0] -= 1
        if callback is not None:
            callback(noa, u)
    return n_roll, False


# ---- finalisation: per-case analyses, JSON, CSV --------------------------------------------------


def _gait_record(gamma):
    """A gait's JSON record with its Eq. 15 vector γ beside it."""
    return {**gait_to_dict(vector_to_gait(jnp.asarray(gamma))), "gamma": np.asarray(gamma).tolist()}


def _balancing(thrust: dict):
    others = {k: v for k, v in thrust.items() if k != "friction" and v is not None}
    if not others:
        return None
    return max(others, key=lambda k: others[k])


def _finalize_group(settings, out, noa):
    cfg = settings.ephe_config(noa)
    opts = settings.options()
    path = _checkpoint_path(out, noa)
    states, curves, done, _ = _load_checkpoint(path, settings, noa)
    if done != settings.updates:
        raise RuntimeError(f"{path} holds {done} of {settings.updates} updates; cannot finalise it")
    models, stacked = _group_models(settings, noa)
    R, m = settings.repeats, settings.rollouts
    s_count = len(models) * R
    gam_mean = np.asarray(ephe.to_gait_vector(states.mean, cfg))  # (S, D)
    gam_best = np.asarray(ephe.to_gait_vector(states.best_z, cfg))
    # exact reward of each final mean gait; padded to the update batch size (one compiled shape)
    pad = np.repeat(gam_mean, m, axis=0)
    final = np.asarray(batch_rewards(stacked, vector_to_gait(jnp.asarray(pad)), opts)).reshape(s_count, m)[:, 0]
    rows = []
    for c, ((s, h), model) in enumerate(zip(settings.cases(), models)):
        bl = float(model.body_length)
        reps = []
        for r in range(R):
            i = c * R + r
            g = vector_to_gait(jnp.asarray(gam_mean[i]))
            gait = Gait(amplitude=np.asarray(g.amplitude), phase=np.asarray(g.phase), frequency=np.asarray(g.frequency))
            speed = float(final[i])
            a = analyze(model, gait, opts, reward=speed)
            reps.append({
                "repeat": r,
                "best_gait": _gait_record(gam_mean[i]),
                "final_speed_m_s": speed,
                "final_speed_cm_s": speed * 100,
                "final_speed_BL_s": speed / bl,
                "best_sampled": {"gait": _gait_record(gam_best[i]), "reward_m_s": float(np.asarray(states.best_reward)[i])},
                "final_sigma": np.asarray(states.std[i]).tolist(),
                "n_invalid": int(np.asarray(states.n_invalid)[i]),
                "learning_curve": {k: curves[k][:, i].tolist() for k in ("mean_reward", "max_reward", "n_invalid")},
                "analysis": a,
            })
        speeds = np.array([rp["final_speed_m_s"] for rp in reps])
        best = int(np.nanargmax(np.where(np.isfinite(speeds), speeds, -np.inf))) if np.any(np.isfinite(speeds)) else 0
        ab = reps[best]["analysis"]
        summary = {
            "best_repeat": best,
            "speed_cm_s": reps[best]["final_speed_cm_s"],
            "speed_BL_s": reps[best]["final_speed_BL_s"],
            # over the repeats with a result (NaN, stored as null, when none has one)
            "speed_cm_s_mean": float(np.mean(speeds[np.isfinite(speeds)]) * 100) if np.isfinite(speeds).any() else None,
            "speed_cm_s_std": float(np.std(speeds[np.isfinite(speeds)]) * 100) if np.isfinite(speeds).any() else None,
            "wavelength_m": ab.get("wavelength_m"),
            "waves_per_segment": ab.get("waves_per_segment"),
            "wavelength_midline_m": ab.get("wavelength_midline_m"),
            "A_bar_over_l": ab.get("A_bar_over_l"),
            "U_over_lf": ab.get("U_over_lf"),
            "frequency_Hz": reps[best]["best_gait"]["frequency_Hz"],
            "thrust_total_N": ab.get("thrust_total_N"),
            "tail_torque_rms_Nm": ab.get("tail_torque_rms_Nm"),
            "drag_thrust_per_link_N": ab.get("drag_thrust_per_link_N"),
            "balancing_mechanism": _balancing(ab["thrust_total_N"]) if ab.get("thrust_total_N") else None,
        }
        ca, cp = HYDRO_PRESETS[h]
        static_joint = static_joint_amplitude_rad(model, settings.amplitude_max)  # the regime parameter
        record = {
            "case": {"name": case_name(noa, s, h), "noa": noa, "stiffness": s, "hm": h, "ca": ca, "cp": cp,
                     "k_hat_nmm": float(normalized_stiffness_nmm(model, settings.stiffness_scale)),
                     "ar": settings.ar, "cf": settings.cf,
                     "cd": settings.cd, "segment_length_m": float(model.segment_length), "body_length_m": bl,
                     "stiffness_scale": settings.stiffness_scale, "stiffness_nm_per_rad": float(model.joint_stiffness),
                     "static_joint_amplitude_rad": static_joint,
                     "pressure_planes": settings.pressure_planes,
                     "fin_stiffness_ratio": settings.fin_stiffness_ratio},
            "settings": settings.to_dict(),
            "summary": summary,
            "repeats": reps,
        }
        atomic_write_json(out / "cases" / f"{case_name(noa, s, h)}.json", record)
        for rp in reps:
            a = rp["analysis"]
            rows.append({
                "noa": noa, "stiffness": s, "hm": h, "repeat": rp["repeat"],
                "speed_cm_s": rp["final_speed_cm_s"], "speed_BL_s": rp["final_speed_BL_s"],
                "frequency_Hz": rp["best_gait"]["frequency_Hz"],
                # one column per actuator (filled up to the sweep's largest NoA by _csv_rows)
                **{f"amplitude_V_{j + 1}": float(v) for j, v in enumerate(rp["best_gait"]["amplitude_V"])},
                **{f"phase_cycles_{j + 1}": float(v) for j, v in enumerate(rp["best_gait"]["phase_cycles"])},
                "wavelength_cm": (a.get("wavelength_m") or float("nan")) * 100,
                "waves_per_segment": a.get("waves_per_segment"),
                "A_bar_over_l": a.get("A_bar_over_l"), "U_over_lf": a.get("U_over_lf"),
                **{f"thrust_{k}_mN": v * 1e3 for k, v in (a.get("thrust_total_N") or {}).items()},
                **{f"tail_torque_{k}_uNm": v * 1e6 for k, v in (a.get("tail_torque_rms_Nm") or {}).items()
                   if k not in AXIAL_MECHANISMS},
                "best_sampled_cm_s": rp["best_sampled"]["reward_m_s"] * 100, "n_invalid": rp["n_invalid"],
                # columns added after format 1's first folders: at the end, so the old ones keep their places
                "wavelength_midline_cm": (a.get("wavelength_midline_m") or float("nan")) * 100,
                "static_joint_amplitude_rad": static_joint,
            })
    return rows


#: mechanisms whose force on the fin has no moment about the fin joint: Eq. 5's boundary pressure
#: acts on the AMV planes normal to the link axis and Eq. 7's friction along it, so their tail
#: torques are zero by construction — kept in the case records, left out of results.csv
AXIAL_MECHANISMS = ("pressure", "friction")


def _csv_rows(rows: list, max_noa: int) -> list:
    """The rows of results.csv with the per-actuator columns of every NoA in the same place (blank
    beyond a row's own NoA): amplitude_V_1..N, then phase_cycles_1..N, where the gait goes."""
    out = []
    for r in rows:
        row = {}
        for k, v in r.items():
            if k.startswith(("amplitude_V_", "phase_cycles_")):
                continue
            if k == "wavelength_cm":  # the gait's columns go just before the analysis
                row.update({f"amplitude_V_{j}": r.get(f"amplitude_V_{j}") for j in range(1, max_noa + 1)})
                row.update({f"phase_cycles_{j}": r.get(f"phase_cycles_{j}") for j in range(1, max_noa + 1)})
            row[k] = v
        out.append(row)
    return out


#: what every case record holds (the report, the scorecard and the calibration read these); a
#: value may be None (no valid result) but the key must be there
CASE_KEYS = ("name", "noa", "stiffness", "hm")
SUMMARY_KEYS = ("best_repeat", "speed_cm_s", "speed_BL_s", "speed_cm_s_mean", "frequency_Hz", "wavelength_m",
                "waves_per_segment", "thrust_total_N", "tail_torque_rms_Nm", "drag_thrust_per_link_N",
                "balancing_mechanism")


def _number_or_none(v) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def read_case(path) -> dict:
    """One case record (``cases/<name>.json``), checked: :class:`DamagedFile` naming the file and
    the first thing wrong when it is not a readable record of one case."""
    path = Path(path)
    rec = read_json(path, "case record")

    def damaged(what):
        return DamagedFile(f"case record {path} {what}; rerun the sweep into this folder to rewrite it "
                           f"(delete {path.parent.parent / FINISHED_FILE} first) or delete the file")

    if not isinstance(rec, dict) or not all(isinstance(rec.get(k), dict) for k in ("case", "summary")):
        raise damaged("lacks its 'case' or 'summary' object")
    case, summary = rec["case"], rec["summary"]
    missing = [f"case.{k}" for k in CASE_KEYS if k not in case] + [f"summary.{k}" for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise damaged(f"lacks {', '.join(missing)}")
    if case["name"] != path.stem:
        raise damaged(f"is named {case['name']!r} inside")
    if not (isinstance(case["noa"], int) and case["noa"] >= 1) or case["stiffness"] not in STIFFNESS_ORDER \
            or case["hm"] not in HM_ORDER or case_name(case["noa"], case["stiffness"], case["hm"]) != case["name"]:
        raise damaged(f"has an impossible case {({k: case[k] for k in CASE_KEYS})}")
    bad = [k for k in ("speed_cm_s", "speed_BL_s", "speed_cm_s_mean", "frequency_Hz") if not _number_or_none(summary[k])]
    if bad:
        raise damaged(f"has non-numeric {', '.join('summary.' + k for k in bad)}")
    reps = rec.get("repeats")
    if not (isinstance(reps, list) and reps and all(isinstance(r, dict) and _number_or_none(r.get("final_speed_cm_s"))
                                                     and isinstance(r.get("best_gait"), dict) for r in reps)):
        raise damaged("lacks its list of repeats (each with final_speed_cm_s and best_gait)")
    if not (isinstance(summary["best_repeat"], int) and 0 <= summary["best_repeat"] < len(reps)):
        raise damaged(f"names best repeat {summary['best_repeat']!r} of {len(reps)}")
    return rec


def cases_without_result(out, settings: "SweepSettings") -> list:
    """Names of the cases of a finished sweep in ``out`` none of whose repeats has a finite speed
    (every rollout diverged or was invalid)."""
    names = [case_name(n, s, h) for n in settings.noa for s, h in settings.cases()]
    return [n for n in names if read_case(Path(out) / "cases" / f"{n}.json")["summary"]["speed_cm_s"] is None]


#: written last, after every case file and ``results.csv``: the sweep is finished and analysed.
FINISHED_FILE = "finished.json"
#: bump when :func:`~mubot_jax.study.analysis.analyze` or the case records change, so that finished
#: folders are re-analysed once by the new code instead of being served stale
ANALYSIS_VERSION = 3  # 3: results.csv with one column per actuator, no always-zero torques


def _finished_record(settings: SweepSettings) -> dict:
    return {"settings_hash": settings_hash(settings.to_dict()), "analysis_version": ANALYSIS_VERSION}


def _mark_finished(out: Path, settings: SweepSettings) -> None:
    atomic_write_json(out / FINISHED_FILE, _finished_record(settings))


def _is_finished(out: Path, settings: SweepSettings, log=None) -> bool:
    """True when ``out`` holds a finished sweep of ``settings`` analysed by this code version, with
    every case record readable.  A damaged case record makes it False (the analysis is redone from
    the checkpoints, which rewrites the record) and is reported on ``log``."""
    try:
        rec = json.loads((out / FINISHED_FILE).read_text())
    except (OSError, ValueError):
        return False
    if rec != _finished_record(settings) or not (out / "results.csv").is_file():
        return False
    for n in settings.noa:
        for s, h in settings.cases():
            path = out / "cases" / f"{case_name(n, s, h)}.json"
            if not path.is_file():
                return False
            try:
                read_case(path)
            except DamagedFile as exc:
                if log is not None:
                    print(f"{exc.args[0].split(';')[0]}; re-analysing the sweep from its checkpoints", file=log)
                return False
    return True


def run_sweep(settings: SweepSettings, out="results/sweep", *, progress: bool = True,
              stop_after_updates: int | None = None, callback=None, log="stderr") -> dict:
    """Run (or continue) a sweep into ``out``: checkpoints, ``cases/*.json`` and ``results.csv``.
    Returns a dict with ``complete`` and timing.  Figures and ``summary.md`` are the report's
    (:func:`mubot_jax.study.report.write_report`).

    ``stop_after_updates``: stop (after checkpointing) once this many updates ran in this call —
    a test hook that simulates an interruption.  ``callback(noa, update)`` runs after each update's
    checkpoint (raising in it interrupts the sweep; rerunning continues).  ``log``: where progress and
    the closing line go — ``"stderr"`` (the default: ``sys.stderr`` at the time of the call, not of
    the import), a text stream, or None for silence.
    """
    if log == "stderr":
        log = sys.stderr
    out = ensure_folder(out)
    with folder_lock(out):  # a second run on this folder is refused, not raced
        return _run_sweep_locked(settings, out, progress, stop_after_updates, callback, log)


def _run_sweep_locked(settings, out, progress, stop_after_updates, callback, log) -> dict:
    check_settings(out, settings)
    stale = clear_stale_temp_files(out)
    if stale and log is not None:
        print(f"removed {len(stale)} temp file(s) left in {out} by an interrupted write", file=log)
    n_groups = len(settings.noa)
    done0 = 0
    for noa in settings.noa:
        p = _checkpoint_path(out, noa)
        if p.exists():
            done0 += _load_checkpoint(p, settings, noa)[2]
    pbar = None
    if progress:
        from tqdm.auto import tqdm

        # smoothing=0: the rate is the average over the whole run, from which compile time is taken
        # out below, so the ETA does not jump when a compile stalls the bar
        pbar = tqdm(total=settings.updates * n_groups, initial=done0, desc="EPHE updates", unit="upd",
                    file=log, dynamic_ncols=True, smoothing=0)
    budget = None if stop_after_updates is None else [int(stop_after_updates)]
    t0 = time.perf_counter()
    n_roll = 0
    def compile_time_out_of_eta(event, name, seconds):
        if pbar is not None and event == "done":
            pbar.start_t += seconds  # tqdm's rate is n / (now - start_t): compiles are left out

    try:
        with watch_compiles(compile_time_out_of_eta):
            for noa in settings.noa:
                n, stopped = _run_group(settings, out, noa, pbar, budget, callback)
                n_roll += n
                if stopped:
                    return {"complete": False, "rollouts": n_roll, "wall_s": time.perf_counter() - t0}
    finally:
        if pbar is not None:
            pbar.close()
    t_opt = time.perf_counter() - t0
    if n_roll == 0 and _is_finished(out, settings, log):
        # finished earlier and analysed by this version of the analysis: nothing to redo
        if log is not None:
            print(f"sweep already finished in {out} (delete {out / FINISHED_FILE} to re-analyse)", file=log)
        return {"complete": True, "rollouts": 0, "wall_s": time.perf_counter() - t0, "rollouts_per_s": 0.0,
                "rows": len(settings.cases()) * settings.repeats * n_groups,
                "no_result": cases_without_result(out, settings)}
    rows = []
    for noa in settings.noa:
        rows += _finalize_group(settings, out, noa)
    write_csv(out / "results.csv", _csv_rows(rows, max(settings.noa)))
    _mark_finished(out, settings)
    wall = time.perf_counter() - t0
    rate = n_roll / t_opt if t_opt > 0 and n_roll else 0.0
    if log is not None:
        work = (f"{n_roll} rollouts in {t_opt:.1f} s ({rate:.1f} rollouts/s)" if n_roll else
                "no updates left to run (finished earlier; re-analysed)")
        print(f"sweep done: {len(rows)} case×repeat rows in {out}; wall {wall:.1f} s, {work}", file=log)
    # the cases none of whose repeats has a finite speed, from the rows just written (no re-read)
    ok = {(r["noa"], r["stiffness"], r["hm"]) for r in rows if math.isfinite(r["speed_cm_s"])}
    no_result = [case_name(n, s, h) for n in settings.noa for s, h in settings.cases() if (n, s, h) not in ok]
    return {"complete": True, "rollouts": n_roll, "wall_s": wall, "rollouts_per_s": rate, "rows": len(rows),
            "no_result": no_result}
