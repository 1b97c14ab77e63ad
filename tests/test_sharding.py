"""Realizations split over 4 host devices give the one-device results, bit for bit."""

import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import numpy as np

from granjax import GranularGas, JaxEngine, granular, initial_state
from granjax.restitution import velocity_dependent
from granjax.sharding import map_realizations

ROOT = pathlib.Path(__file__).resolve().parents[1]
GAS = GranularGas(velocity_dependent(0.5, 0.001, 3.0), engine=JaxEngine(events_per_turn=2))
SCRIPT = textwrap.dedent("""
    import sys
    import jax, numpy as np
    import granjax
    granjax.enable_x64()
    assert jax.local_device_count() == 4, jax.local_devices()
    import granjax.sharding
    meshes = []
    sharded = granjax.sharding._sharded
    def recording(fn, static_items, n_split, n_replicated, devices):
        meshes.append(len(devices))
        return sharded(fn, static_items, n_split, n_replicated, devices)
    granjax.sharding._sharded = recording
    state = granjax.initial_state(seed=3, n=300, length=300.0, realizations=6)
    gas = granjax.GranularGas(granjax.velocity_dependent(0.5, 0.001, 3.0),
                              engine=granjax.JaxEngine(events_per_turn=2))
    result = granjax.granular.evolve_result(gas, state, 30.0)
    np.savez(sys.argv[1], x=result.state.position, v=result.state.velocity,
             collisions=result.collisions, contacts=result.contact_predictions,
             status=result.status, time=result.time_reached, meshes=meshes)
""")


def test_four_devices_equal_one_device(tmp_path):
    out = tmp_path / "sharded.npz"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", SCRIPT, str(out)], check=True, env=env, cwd=ROOT,
                   timeout=300)
    sharded = np.load(out)
    # the run went through shard_map over the 4 devices (6 rows: padded to 8)
    np.testing.assert_array_equal(sharded["meshes"], [4])
    state = initial_state(seed=3, n=300, length=300.0, realizations=6)
    single = granular.evolve_result(GAS, state, 30.0)
    np.testing.assert_array_equal(sharded["collisions"], single.collisions)
    np.testing.assert_array_equal(sharded["contacts"], single.contact_predictions)
    np.testing.assert_array_equal(sharded["status"], single.status)
    np.testing.assert_array_equal(sharded["time"], single.time_reached)
    # t = 30 is far past the chaotic horizon: any last-bit difference would show
    np.testing.assert_array_equal(sharded["x"], single.state.position)
    np.testing.assert_array_equal(sharded["v"], single.state.velocity)
    assert np.all(np.asarray(single.collisions) > 100 * 300)


def test_one_device_is_a_plain_call():
    calls = []

    def double(a, b, *, scale):
        calls.append(a.shape)
        return (a * scale + b,)

    (out,) = map_realizations(double, (jax.numpy.ones((3, 2)),), (1.0,), dict(scale=2.0),
                              devices=jax.local_devices()[:1])
    np.testing.assert_array_equal(out, 3.0)
    assert calls == [(3, 2)]
