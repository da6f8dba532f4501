"""Strict test configuration: float64 reference physics, NaN checks off (we test NaN handling)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

# Reference tests run in float64; the library itself never flips this (tests/test_model.py
# checks the float32 fast path in a subprocess without x64).
jax.config.update("jax_enable_x64", True)
