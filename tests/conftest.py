"""Strict test configuration: float64 reference physics, NaN checks off (we test NaN handling), and
one persistent compilation cache for the whole test run.

The suite runs on two pytest-xdist workers by default (``[tool.pytest.ini_options]``): most of its
time is XLA compiling, which is single-threaded, so two processes keep both cores busy.  This file
is imported by the controller before the workers start, so the cache folder chosen here (a fresh
one per run: every run starts cold) is inherited by the workers, by the CLI subprocesses the tests
start and by the notebook kernels; an executable one of them compiled is loaded by the others.
"""

import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
_OWN_CACHE = "MUBOT_JAX_CACHE_DIR" not in os.environ
if _OWN_CACHE:  # never the user's own cache folder (and a worker inherits the controller's)
    os.environ["MUBOT_JAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="mubot-jax-test-cache-")
CACHE_DIR = os.environ["MUBOT_JAX_CACHE_DIR"]

import jax  # noqa: E402  (after the environment it reads)

# Reference tests run in float64; the library itself never flips this (tests/test_model.py
# checks the float32 fast path in a subprocess without x64).
jax.config.update("jax_enable_x64", True)
if CACHE_DIR.strip().lower() not in ("off", "none", "0", ""):
    jax.config.update("jax_compilation_cache_dir", CACHE_DIR)
    # the kernels worth sharing take seconds; below that, writing the entry costs more than it saves
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

# The package's kernels compile in the test processes with LLVM's optimisation off (XLA's
# per-compilation option xla_backend_optimization_level=0): the same optimised HLO (every kernel
# count, fusion and barrier tests/test_compiled_step.py reads), float64 results that differ from the
# default build's by rounding only (~1e-14 relative), and about half the backend compile time of
# the suite's float64 programs (benchmarks/test_suite.py).  The options are part of the compilation
# cache's key, so nothing compiled here is served to the CLI subprocesses the tests start: those
# compile as users run them (float32, the package's own options), and they hold every bit-for-bit
# comparison with results of the default build.  Subprocesses checked to a tolerance only (the
# notebook kernels, the two-device sharding check) take the same option through XLA_FLAGS
# (suite_xla_flags); a test of a property of the users' build (bit-identity of two programs)
# compiles with users_compiler_options().  MUBOT_JAX_TEST_BACKEND_OPT=default compiles every test
# process as users do.
BACKEND_OPT = os.environ.get("MUBOT_JAX_TEST_BACKEND_OPT", "0").strip().lower()
if BACKEND_OPT not in ("0", "1", "2", "3", "default"):
    raise SystemExit(f"MUBOT_JAX_TEST_BACKEND_OPT must be 0-3 or 'default', got {BACKEND_OPT!r}")
#: what the test processes add to the package's CPU compiler options
TEST_COMPILER_OPTIONS = {} if BACKEND_OPT == "default" else {"xla_backend_optimization_level": int(BACKEND_OPT)}

from mubot_jax import xla  # noqa: E402  (after the configuration above)

xla.CPU_COMPILER_OPTIONS.update(TEST_COMPILER_OPTIONS)

from mubot_jax import trace_cache  # noqa: E402

#: The test processes keep the trace cache off whatever turns the compile cache on (``cli.main``
#: called in a test turns both on): tests patch package functions, and a patched trace must never
#: be kept under the package's name.  The CLI subprocesses and notebook kernels the tests start keep
#: theirs in the run's cache folder; tests/test_trace_cache.py turns it on in folders of its own.
enable_trace_cache = trace_cache.enable
trace_cache.enable = lambda folder: enable_trace_cache(None)


def suite_xla_flags() -> list[str]:
    """The test processes' own options as ``XLA_FLAGS`` entries, for a subprocess that compiles as
    they do (one whose results are compared to tolerance, not to the bits of the users' build)."""
    return [f"--{k}={v}" for k, v in TEST_COMPILER_OPTIONS.items()]


def users_compiler_options() -> dict:
    """The package's compiler options as users' programs get them (without the test processes' own)."""
    return {k: v for k, v in xla.compiler_options().items() if k not in TEST_COMPILER_OPTIONS}


def pytest_sessionfinish(session):
    """The controller (not a worker: they share the folder) removes the cache folder it made."""
    if _OWN_CACHE and not hasattr(session.config, "workerinput"):
        shutil.rmtree(CACHE_DIR, ignore_errors=True)


#: the test files that take longest (minutes each on two cores, mostly compiling), longest first, so
#: that the two workers' last files are short ones; every other file follows in its usual order.
#: The order is the files' measured totals (``python benchmarks/test_suite.py``, "slowest files").
#: Only the order changes: each file still runs whole on one worker (``--dist loadfile``), and xdist
#: keeps this order only with ``--no-loadscope-reorder`` (pyproject.toml; its default sorts the
#: files by their number of tests, which put the long notebook files last).
LONGEST_FIRST = ("test_distributed.py", "test_physics.py", "test_reliability.py", "test_transforms.py", "test_efficiency.py",
                 "test_notebooks.py", "test_notebooks_gradient.py", "test_cli.py", "test_gradients.py", "test_explore.py",
                 "test_sharding.py", "test_sweep.py", "test_merge.py", "test_compiled_step.py", "test_codesign.py",
                 "test_calibration.py", "test_optimisers.py", "test_certified.py", "test_compile_once.py", "test_scorecard.py",
                 "test_experiments.py", "test_figures.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order
