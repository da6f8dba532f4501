"""The argparse types and output-path checks the commands share: each turns one flag's text into a
checked value, or a one-line error, before JAX loads."""

from __future__ import annotations

import argparse
import math
import os

from .. import defaults as _d
from . import UsageError


#: the largest NoA the CLI builds: the compiled step is unrolled per link, so its compile time
#: grows with NoA (about 20 s at NoA 4 on two cores) and NoA in the hundreds would compile for hours
#: before failing; the Python API takes any NoA
MAX_CLI_NOA = 32


class Given(argparse.Action):
    """``store``, and note the flag's dest in ``namespace.given`` (a set): the flags the user typed,
    as opposed to defaults, so that a gait file's own model and swim fill the others."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.given = {*(getattr(namespace, "given", None) or ()), self.dest}


def _argparse_error(message):
    import argparse

    return argparse.ArgumentTypeError(message)


def noa_type(text) -> int:
    """``--noa``: an integer in 1..:data:`MAX_CLI_NOA`."""
    try:
        value = int(text)
    except ValueError:
        raise _argparse_error(f"expected an integer NoA, got {text!r}") from None
    if not 1 <= value <= MAX_CLI_NOA:
        raise _argparse_error(f"NoA must be in 1..{MAX_CLI_NOA} (the compile time grows with NoA; the Python "
                              f"API takes larger ones), got {value}")
    return value


def seed_type(text) -> int:
    """``--seed``: an integer JAX keeps whole (0..2**32 - 1)."""
    try:
        return _d.check_seed(int(text))
    except ValueError as exc:
        raise _argparse_error(str(exc) if text.strip().lstrip("-").isdigit() else f"expected an integer, got {text!r}") from None


def path_type(text) -> str:
    """An output path: not empty (an empty ``--out`` would silently mean the current folder)."""
    if not text.strip():
        raise _argparse_error("an empty path is not a place to write; give a file or folder name")
    return text


def positive_int_type(text) -> int:
    try:
        value = int(text)
    except ValueError:
        raise _argparse_error(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise _argparse_error(f"must be an integer >= 1, got {value}")
    return value


def power_weight_type(text) -> float:
    """``--power-weight``: a finite number in 0..:data:`~mubot_jax.defaults.MAX_POWER_WEIGHT`, (m/s)/W."""
    try:
        value = float(text)
    except ValueError:
        raise _argparse_error(f"expected a number in (m/s)/W, got {text!r}") from None
    if not (math.isfinite(value) and 0 <= value <= _d.MAX_POWER_WEIGHT):
        raise _argparse_error(f"must be in 0..{_d.MAX_POWER_WEIGHT:g} (m/s)/W, got {text}")
    return value


def power_weights_type(text) -> list[float]:
    """``--weights``: a comma list of power weights, each in 0..:data:`~mubot_jax.defaults.MAX_POWER_WEIGHT`."""
    values = []
    for part in str(text).split(","):
        try:
            values.append(power_weight_type(part.strip()))
        except Exception as exc:  # noqa: BLE001 - argparse's error, naming the bad entry
            raise _argparse_error(f"{exc} (in the list {text!r})") from None
    return values


def power_budget_type(text) -> float:
    """``--power-budget``: a finite number of watts >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise _argparse_error(f"expected a number of watts, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise _argparse_error(f"must be a finite number of watts >= 0, got {text}")
    return value


#: the voltage caps a study may vary the cap over, V (defaults.AMPLITUDE_CAP_RANGE_V: the reasons)
VOLTAGE_CAP_RANGE = _d.AMPLITUDE_CAP_RANGE_V


def voltage_caps_type(text) -> tuple:
    """``calibrate --grid``: at least two distinct voltage caps, V, each in :data:`VOLTAGE_CAP_RANGE`
    (explore's ``cap`` axis takes the same): a cap of 1e308 V compiled and ran a whole fit before
    anything refused it, and one <= 0 V is no drive at all."""
    lo, hi = VOLTAGE_CAP_RANGE
    accepted = f"each in {lo:g}..{hi:g} V"
    try:
        caps = tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        raise _argparse_error(f"expected comma-separated voltage caps, {accepted}, got {text!r}") from None
    if len(caps) < 2 or len(set(caps)) != len(caps) or not all(lo <= v <= hi for v in caps):
        raise _argparse_error(f"needs at least two distinct voltage caps, {accepted}, got {text!r}")
    return caps


def float_pair(text):
    """``FMIN,FMAX``: two comma-separated numbers."""
    import argparse

    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two comma-separated numbers FMIN,FMAX, got {text!r}") from None
    return lo, hi


def parse_floats(text, name: str) -> list[float]:
    """``"1,2.5, 3"`` → ``[1.0, 2.5, 3.0]``; UsageError naming the flag otherwise."""
    if isinstance(text, (int, float)):
        return [float(text)]
    parts = [p.strip() for p in str(text).split(",")]
    if parts == [""]:
        return []
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"{name} must be a number or a comma list of numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"{name} values must be finite, got {text!r}")
    return values


def check_out_path(path: str, suffixes: tuple[str, ...], flag: str = "--out") -> str:
    """Check the extension and that the parent folder exists (before any slow work)."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in suffixes:
        raise UsageError(f"{flag} must end in {' or '.join(suffixes)}, got {path!r}")
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.exists(parent) and not os.path.isdir(parent):
        raise UsageError(f"{flag}: {parent!r} is a file, not a folder")
    if not os.path.isdir(parent):
        raise UsageError(f"{flag}: folder {parent!r} does not exist")
    if os.path.isdir(path):
        raise UsageError(f"{flag}: {path!r} is a folder; give a file name")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{flag}: folder {parent!r} is not writable")
    probe_writable(parent, flag)
    return path


def probe_writable(folder: str, flag: str = "--out") -> None:
    """:func:`mubot_jax.io.probe_writable` as a one-line usage error naming the flag."""
    from ..io import probe_writable as probe

    try:
        probe(folder)
    except OSError as exc:
        raise UsageError(f"{flag}: cannot write in {folder!r}: {exc.strerror or exc}") from None
