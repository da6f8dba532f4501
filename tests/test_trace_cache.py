"""The trace cache (mubot_jax.trace_cache): a kernel served from a kept trace is the traced kernel,
bit for bit; a new process loads it without tracing; anything its signature does not name — a
static value, a shape, the package's source — gives another entry; a damaged entry is traced
again; what cannot be named or serialised is traced as before.

The test processes keep the cache off (tests patch package functions; a patched trace must not be
kept under the package's name: tests/conftest.py), so each test here turns it on in its own folder
and off again.
The CLI subprocesses of the other tests run with it on, in the test run's cache folder: their
bit-for-bit comparisons of separate runs (tests/test_reliability.py, tests/test_distributed.py)
compare kernels traced in one process with kernels loaded in another."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax import trace_cache, xla
from mubot_jax.optimise import ephe
from mubot_jax.physics import rollout
from conftest import enable_trace_cache  # the test processes keep the cache off otherwise
from test_transforms import GAITS, MODEL, OPTS  # its model and swim, so its compilations are reused

KERNEL = rollout.batched_reward_kernel


@pytest.fixture
def cache(tmp_path):
    """The trace cache on in a fresh folder, the kernel's prepared runners forgotten before and
    after (a new process has none)."""
    KERNEL._runners.clear()
    enable_trace_cache(tmp_path)
    try:
        yield tmp_path
    finally:
        enable_trace_cache(None)
        KERNEL._runners.clear()


def _entries(folder):
    return sorted(p.name for p in folder.glob("*.trace"))


def _forbid_tracing(monkeypatch):
    def traced(*args, **kwargs):
        raise AssertionError("traced although the trace was kept")

    monkeypatch.setattr(trace_cache, "export", traced)


def test_a_kept_trace_gives_the_traced_kernels_bits_in_a_new_process(cache, monkeypatch):
    traced = np.asarray(KERNEL(MODEL, GAITS, OPTS))  # kept now
    assert len(_entries(cache)) == 1
    KERNEL._runners.clear()  # a new process: only the folder remains
    _forbid_tracing(monkeypatch)
    before = KERNEL.traces
    loaded = KERNEL(MODEL, GAITS, OPTS)
    assert KERNEL.traces == before + 1  # a program prepared (what the compile-once tests count)
    np.testing.assert_array_equal(np.asarray(loaded), traced)
    enable_trace_cache(None)  # and both are the kernel as traced without the cache
    KERNEL._runners.clear()
    np.testing.assert_array_equal(np.asarray(KERNEL(MODEL, GAITS, OPTS)), traced)
    # no argument committed: neither are the results, so they mix with arrays placed anywhere
    assert not loaded.committed


def _keys(n):
    return np.stack([np.asarray(k) for k in jax.random.split(jax.random.PRNGKey(0), n)])


def test_what_the_signature_names_gives_another_entry(cache, monkeypatch):
    # the EPHE start: a kernel that compiles in a fraction of a second
    start = ephe.batch_init
    start._runners.clear()
    start(_keys(3), ephe.EPHEConfig(noa=1))
    start(_keys(3), ephe.EPHEConfig(noa=1, rollouts=8, elite=4))  # a static value
    start(_keys(4), ephe.EPHEConfig(noa=1))  # a shape
    assert len(_entries(cache)) == 3
    start._runners.clear()
    start(_keys(3), ephe.EPHEConfig(noa=1))  # the same signature in a new process: kept
    assert len(_entries(cache)) == 3
    start._runners.clear()
    monkeypatch.setattr(trace_cache, "_source", ["another source"])  # an edit of the package
    start(_keys(3), ephe.EPHEConfig(noa=1))
    assert len(_entries(cache)) == 4
    start._runners.clear()


def test_a_damaged_entry_is_traced_again_and_rewritten(cache):
    start, keys, config = ephe.batch_init, _keys(3), ephe.EPHEConfig(noa=1)
    start._runners.clear()
    first = start(keys, config)
    (entry,) = cache.glob("*.trace")
    entry.write_bytes(entry.read_bytes()[:100])  # truncated
    start._runners.clear()
    before = start.traces
    again = start(keys, config)
    assert start.traces == before + 1  # traced once (not once for the cache and once without)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(again)))
    assert len(entry.read_bytes()) > 100  # rewritten whole
    start._runners.clear()


def test_entries_of_other_sources_are_removed_once_stale(cache):
    import os
    import time

    now = time.time()
    old_other = cache / ("0" * 16 + "-old.trace")
    new_other = cache / ("0" * 16 + "-new.trace")
    old_tmp = cache / ".half-written.tmp"
    for path in (old_other, new_other, old_tmp):
        path.write_bytes(b"x")
    stale = now - (trace_cache.STALE_DAYS + 1) * 86400
    os.utime(old_other, (stale, stale))
    os.utime(old_tmp, (stale, stale))
    ephe.batch_init._runners.clear()
    trace_cache._pruned.clear()  # a new process: it prunes when it first keeps an entry
    ephe.batch_init(_keys(2), ephe.EPHEConfig(noa=1))
    names = sorted(p.name for p in cache.iterdir())
    assert old_other.name not in names and old_tmp.name not in names  # stale, another source: gone
    assert new_other.name in names  # another source, recent (another version in use): kept
    assert any(n.startswith(trace_cache.source_digest()[:16]) for n in names)  # this source's: kept
    ephe.batch_init._runners.clear()

def test_functions_and_calls_it_cannot_name_are_traced_as_before(cache):
    scale = 3.0
    closure = xla.jit(lambda x: x * scale)  # a closure: its value is not in any signature
    assert closure._cache_signature is None
    assert float(closure(2.0)) == 6.0
    assert _entries(cache) == []
    # inside a caller's jit the kernel runs as the package's own executable, through a host
    # callback (mubot_jax.xla, nested="callback"), whose call is a top-level one: one entry, which
    # the same callback in another caller's program reuses
    value = jax.jit(lambda: mj.batch_rewards(MODEL, GAITS, OPTS, shard=False))()
    kept = _entries(cache)
    assert len(kept) == 1
    again = jax.jit(lambda: 2.0 * mj.batch_rewards(MODEL, GAITS, OPTS, shard=False))()
    assert _entries(cache) == kept
    np.testing.assert_array_equal(np.asarray(again), 2.0 * np.asarray(value))
    np.testing.assert_allclose(np.asarray(value), np.asarray(KERNEL(MODEL, GAITS, OPTS)), rtol=1e-12)

def test_the_compile_cache_brings_the_trace_cache_beside_it(tmp_path, monkeypatch):
    settings = {}
    monkeypatch.setattr(xla.jax.config, "update", lambda k, v: settings.__setitem__(k, v))  # this process's own kept
    monkeypatch.setattr(trace_cache, "enable", enable_trace_cache)  # as outside the test processes
    try:
        assert xla.enable_compilation_cache(tmp_path / "xla") == tmp_path / "xla"
        assert settings["jax_compilation_cache_dir"] == str(tmp_path / "xla")
        assert trace_cache.folder() == tmp_path / "xla" / trace_cache.SUBFOLDER
        xla.enable_compilation_cache("off")  # no compile cache: no trace cache
        assert trace_cache.folder() is None
        monkeypatch.setenv(trace_cache.SWITCH_ENV, "off")
        xla.enable_compilation_cache(tmp_path / "xla")
        assert trace_cache.folder() is None and settings["jax_compilation_cache_dir"] == str(tmp_path / "xla")
    finally:
        enable_trace_cache(None)
