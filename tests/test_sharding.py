"""``batch_rewards`` sharded over 2 forced host devices gives the unsharded rewards (docs/scaling.md).

The device count must be fixed before JAX initialises its backend, and tests/conftest.py has already
imported JAX in this process, so the check runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=2``, in float64.  An odd batch (5 over 2 devices)
exercises the padding; a second call with one model per rollout (``stack_models``) exercises the
padding of batched model leaves.  A spy on the jitted core records what it was given, so the test
also proves that the sharded call really was split over both devices.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

CODE = r"""
import json
import jax, numpy as np
import mubot_jax as mj
import mubot_jax.physics.rollout as ro

assert jax.config.jax_enable_x64
assert len(jax.local_devices()) == 2, jax.local_devices()
seen = []
core = ro.batched_reward_kernel

def spy(model, gaits, options):
    f = gaits.frequency
    n_dev = len(f.sharding.device_set) if hasattr(f, "sharding") else 1
    ca = np.shape(model.ca)
    seen.append([list(np.shape(f)), n_dev, list(ca)])
    return core(model, gaits, options)

ro.batched_reward_kernel = spy
opts = mj.SimOptions(dt=4e-3, duration=0.4, window=0.2)
rng = np.random.default_rng(0)
B = 5
gaits = mj.make_gait(rng.uniform(1, 5, (B, 1)), rng.uniform(0, 1, (B, 1)), rng.uniform(0.5, 2.5, B))
shared = mj.make_model(1, "H", "HM-4")
stacked = mj.stack_models([mj.make_model(1, "H", "HM-4", ca=0.5 + 0.25 * i) for i in range(B)])
out = {}
for name, model in (("shared", shared), ("stacked", stacked)):
    out[name] = {
        "sharded": np.asarray(mj.batch_rewards(model, gaits, opts, shard=True)).tolist(),
        "plain": np.asarray(mj.batch_rewards(model, gaits, opts, shard=False)).tolist(),
    }
out["seen"] = seen
out["dtype"] = str(np.asarray(mj.batch_rewards(shared, gaits, opts, shard=False)).dtype)
print("RESULT " + json.dumps(out))
"""


def test_sharded_batch_equals_unsharded_on_two_host_devices():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_PLATFORMS", "JAX_ENABLE_X64")}
    env.update(XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    proc = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=600, env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    out = json.loads(line[len("RESULT "):])
    assert out["dtype"] == "float64"
    # sharded calls: padded 5 -> 6 and split over 2 devices; unsharded: 5 on one device.
    # The stacked model's leaves are padded alongside the gaits.
    assert out["seen"][0] == [[6], 2, []]
    assert out["seen"][1] == [[5], 1, []]
    assert out["seen"][2] == [[6], 2, [6]]
    assert out["seen"][3] == [[5], 1, [5]]
    for name in ("shared", "stacked"):
        sharded, plain = np.asarray(out[name]["sharded"]), np.asarray(out[name]["plain"])
        assert sharded.shape == plain.shape == (5,)
        assert np.all(np.isfinite(plain)) and np.ptp(plain) > 0  # five different swims
        np.testing.assert_allclose(sharded, plain, rtol=1e-12, atol=0)
    # the per-rollout models really differ from the shared one
    assert not np.allclose(out["stacked"]["plain"], out["shared"]["plain"], rtol=1e-6)
