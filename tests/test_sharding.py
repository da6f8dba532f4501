"""``batch_rewards`` and ``batch_reward_and_grad`` sharded over 2 forced host devices give the unsharded
rewards and gradients (docs/scaling.md, docs/gradients.md).

The device count must be fixed before JAX initialises its backend, and tests/conftest.py has already
imported JAX in this process, so the check runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=2``, in float64.  An odd batch (5 over 2 devices)
exercises the padding; a second call with one model per rollout (``stack_models``) exercises the
padding of batched model leaves; a gradient call whose shared model leaves arrive replicated over
both devices (as a co-design step builds them) must reuse the compiled kernel.  A spy on the jitted core records what it was given, so the test
also proves that the sharded call really was split over both devices (the gradient kernel's spy
likewise).  The sharded gradients are compared with each swimmer's ``reward_and_grad`` computed in
this process, at tests/test_transforms.py's model and swim, so that kernel is loaded from the test
run's compilation cache instead of a second gradient kernel being compiled in the subprocess.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import numpy as np

import mubot_jax as mj
from mubot_jax.physics import gradients
from conftest import suite_xla_flags
from test_transforms import MODEL, OPTS  # the model and swim CODE uses: that file compiled their gradient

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
opts = mj.SimOptions(dt=4e-3, duration=0.2, window=0.1)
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
from mubot_jax.physics import adjoint, gradients
grad_core = adjoint.batched_gradient_kernel
grad_seen = []

def grad_spy(model, gaits, options, reverse, state=None):
    f = gaits.frequency
    grad_seen.append([list(np.shape(f)), len(f.sharding.device_set) if hasattr(f, "sharding") else 1])
    return grad_core(model, gaits, options, reverse, state)

gradients.batched_gradient_kernel = grad_spy
flat = lambda t: [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(t)]
out["grad"] = flat(gradients.batch_reward_and_grad(shared, gaits, opts, shard=True))
out["grad_seen"] = grad_seen
# the shared model leaves as a jitted map of sharded inputs returns them (a co-design step builds
# its models so): replicated over both devices.  The call must reuse the kernel compiled above
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from mubot_jax import xla
replicated = NamedSharding(Mesh(np.array(jax.local_devices()), ("batch",)), PartitionSpec())
shared_rep = jax.tree_util.tree_map(lambda x: jax.device_put(x, replicated), shared)
compiled = []
with xla.watch_compiles(lambda event, name, s: compiled.append(name) if event == "start" else None):
    out["grad_again"] = flat(gradients.batch_reward_and_grad(shared_rep, gaits, opts, shard=True))
out["compiled_again"] = compiled
out["gaits"] = flat(gaits)
out["dtype"] = str(np.asarray(mj.batch_rewards(shared, gaits, opts, shard=False)).dtype)
print("RESULT " + json.dumps(out))
"""


def test_sharded_batch_equals_unsharded_on_two_host_devices():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_PLATFORMS", "JAX_ENABLE_X64")}
    # compiled as this process is (conftest.py): every comparison below is to float64 tolerance
    flags = " ".join(["--xla_force_host_platform_device_count=2", *suite_xla_flags()])
    env.update(XLA_FLAGS=flags, JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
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
    # the gradient API splits the same way (5 -> 6 over 2 devices), returns B = 5 rows per leaf,
    # and every reward and partial derivative is the one swimmer's, unsharded, in this process
    assert out["grad_seen"] == [[[6], 2], [[6], 2]]
    # however the shared leaves arrive (built on the host, or replicated by a jitted map), the
    # gradient kernel compiles once: the second placement compiled it again before
    assert out["compiled_again"] == [] and out["grad_again"] == out["grad"]
    amplitude, phase, frequency = (np.asarray(x) for x in out["gaits"])  # a Gait's leaves, in field order
    singles = [gradients.reward_and_grad(MODEL, mj.Gait(amplitude[b], phase[b], frequency[b]), OPTS) for b in range(5)]
    plain = [np.stack(leaves) for leaves in zip(*(jax.tree_util.tree_leaves(s) for s in singles))]
    assert len(out["grad"]) == len(plain) > 10
    for g_sharded, g_plain in zip(out["grad"], plain):
        g_sharded = np.asarray(g_sharded)
        assert g_sharded.shape == g_plain.shape and g_plain.shape[0] == 5
        np.testing.assert_allclose(g_sharded, g_plain, rtol=1e-12, atol=1e-14 * np.max(np.abs(g_plain)))
    np.testing.assert_allclose(plain[0], out["shared"]["plain"], rtol=1e-12)  # the rewards
    # the per-rollout models really differ from the shared one
    assert not np.allclose(out["stacked"]["plain"], out["shared"]["plain"], rtol=1e-6)
