"""Strict test configuration: float64 reference physics, NaN checks off (we test NaN handling)."""

import os
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
# The CLI's persistent compilation cache goes to a folder of this test session (inherited by the
# CLI subprocesses the tests start), never into the user's own cache.
os.environ.setdefault("MUBOT_JAX_CACHE_DIR", tempfile.mkdtemp(prefix="mubot-jax-test-cache-"))

import jax

# Reference tests run in float64; the library itself never flips this (tests/test_model.py
# checks the float32 fast path in a subprocess without x64).
jax.config.update("jax_enable_x64", True)
