"""The trajectory file of ``simulate --out`` (docs/cli.md, "The .npz file"): written atomically, read back
checked (``animate --from-npz``); a file that is not one is a one-line ``ValueError``.  A file
format of the package's, on the ground floor beside :mod:`mubot_jax.io` (no JAX)."""

from __future__ import annotations

import os

import numpy as np


#: the arrays a trajectory file holds, in the order :func:`save_npz` writes them
TRAJECTORY_KEYS = (
    "t", "q", "qd", "com", "points",
    "noa", "stiffness", "stiffness_label", "stiffness_nm", "hm", "ca", "cp", "ar", "cf", "cd", "resistance",
    "amplitude", "phase", "frequency",
    "dt", "duration", "window", "save_every",
    "speed_m_s", "body_length_m",
)
#: the arrays :func:`load_npz` needs to animate a file (a file from an older version may lack the rest)
REQUIRED_KEYS = ("t", "com", "points", "noa", "frequency", "amplitude", "phase", "speed_m_s", "body_length_m")


def save_npz(path, model, gait, options, labels, traj, points, speed_m_s) -> None:
    """Write the documented trajectory file (see README, "The .npz file"), atomically."""
    import io

    from .io import atomic_write_bytes

    buf = io.BytesIO()
    arrays = dict(
        t=np.asarray(traj.t), q=np.asarray(traj.q), qd=np.asarray(traj.qd), com=np.asarray(traj.com),
        points=np.asarray(points),
        noa=np.int64(model.noa),
        stiffness=np.float64(model.normalized_stiffness_nmm),
        stiffness_label=np.str_(labels.get("stiffness", "")),
        stiffness_nm=np.float64(model.joint_stiffness),
        hm=np.str_(labels.get("hm", "")),
        ca=np.float64(model.ca), cp=np.float64(model.cp), ar=np.float64(model.aspect_ratio),
        cf=np.float64(model.cf), cd=np.float64(model.cd), resistance=np.float64(model.resistance),
        amplitude=np.asarray(gait.amplitude, dtype=np.float64),
        phase=np.asarray(gait.phase, dtype=np.float64),
        frequency=np.float64(gait.frequency),
        dt=np.float64(options.dt), duration=np.float64(options.duration), window=np.float64(options.window),
        save_every=np.int64(options.save_every),
        speed_m_s=np.float64(speed_m_s), body_length_m=np.float64(model.body_length),
    )
    assert tuple(arrays) == TRAJECTORY_KEYS  # the documented layout, in its order
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path) -> dict:
    """Read a file written by :func:`save_npz`; ValueError when it is not one."""
    if os.path.isdir(path):  # "no such file" would send the user looking for a file that is there
        raise ValueError(f"{path!r} is a folder, not a trajectory file")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path!r}")
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a usage error here
        raise ValueError(f"cannot read {path!r} as .npz: {exc}") from None
    missing = [k for k in REQUIRED_KEYS if k not in out]
    if missing:
        raise ValueError(f"{path!r} is not a mubot-jax trajectory file (missing {', '.join(missing)})")
    t, points, com = out["t"], out["points"], out["com"]
    if t.ndim != 1 or len(t) < 1:
        raise ValueError(f"{path!r} holds no samples (t has shape {t.shape})")
    if points.ndim != 3 or points.shape[0] != len(t) or points.shape[1] < 3 or points.shape[2] != 2 \
            or com.shape != (len(t), 2):
        raise ValueError(f"{path!r} has points of shape {points.shape} and com {com.shape}; a trajectory of "
                         f"{len(t)} samples needs ({len(t)}, NoA+3, 2) and ({len(t)}, 2)")
    for k in ("noa", "frequency", "speed_m_s", "body_length_m"):
        if out[k].shape != ():
            raise ValueError(f"{path!r}: {k} must be a single value, got shape {out[k].shape}")
    if not (np.isfinite(out["body_length_m"]) and float(out["body_length_m"]) > 0):
        raise ValueError(f"{path!r}: body_length_m must be > 0 m, got {float(out['body_length_m'])!r}")
    return out
