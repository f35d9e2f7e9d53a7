"""Tests of cpgjax.physics.sharding: the batch split over devices gives the unsharded results.

Several devices on a CPU-only machine need ``XLA_FLAGS=--xla_force_host_platform_device_count``
set before JAX initialises, so those tests run a fresh Python process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax.physics import sharding

N_DEVICES = 4


def run_with_devices(code: str, n: int = N_DEVICES, timeout: float = 600) -> dict:
    """Run ``code`` in a fresh interpreter with ``n`` fake CPU devices; it must print one JSON
    object as its last line."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n}"
    ).strip()
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_pad_rows_repeats_last_row():
    x = np.arange(10.0).reshape(5, 2)
    padded, n = sharding.pad_rows(x, 4)
    assert n == 5 and padded.shape == (8, 2)
    np.testing.assert_array_equal(padded[:5], x)
    np.testing.assert_array_equal(padded[5:], np.repeat(x[-1:], 3, axis=0))
    same, n = sharding.pad_rows(x, 5)
    assert n == 5 and same.shape == (5, 2)
    with pytest.raises(ValueError, match="empty"):
        sharding.pad_rows(np.zeros((0, 2)), 4)


def test_shard_call_on_one_device_is_the_plain_call():
    mesh = sharding.batch_mesh(jax.devices()[:1])
    assert mesh.axis_names == ("batch",)
    fn = sharding.shard_fn(jax.jit(lambda x: {"s": jnp.sum(x**2, axis=-1), "x": 2 * x}), mesh)
    x = np.arange(12.0, dtype=np.float32).reshape(3, 4)
    out = sharding.shard_call(fn, mesh, x)
    np.testing.assert_allclose(out["s"], np.sum(x**2, axis=-1))
    np.testing.assert_allclose(out["x"], 2 * x)


def test_sharded_episodes_vmaps_a_per_rollout_function():
    mesh = sharding.batch_mesh(jax.devices()[:1])
    fn = sharding.sharded_episodes(lambda x: (jnp.sum(x), x[0] * 2.0), mesh)
    x = np.arange(12.0, dtype=np.float32).reshape(3, 4)
    s, first = sharding.shard_call(fn, mesh, x)
    np.testing.assert_allclose(s, x.sum(axis=1))
    np.testing.assert_allclose(first, 2 * x[:, 0])


def test_sharded_rollout_refuses_native():
    from cpgjax.physics.engine import Engine

    engine = Engine("ghostdog", "native", seconds=0.05)
    with pytest.raises(ValueError, match="mjx"):
        sharding.sharded_rollout(engine, np.zeros((2, engine.n_params), np.float32))


def test_batch_is_split_over_four_devices_and_padding_stripped():
    out = run_with_devices(
        """
        import json, jax, jax.numpy as jnp, numpy as np
        from cpgjax.physics import sharding
        mesh = sharding.batch_mesh()
        fn = sharding.shard_fn(jax.jit(lambda x: (jnp.sum(x, axis=-1), x * 3.0)), mesh)
        x = np.arange(14.0, dtype=np.float32).reshape(7, 2)   # 7 rows -> padded to 8
        placed = sharding.place(sharding.pad_rows(x, mesh.size)[0], sharding.batch_sharding(mesh))
        raw = fn(placed)
        s, y = sharding.shard_call(fn, mesh, x)
        print(json.dumps({
            "n_devices": len(jax.devices()),
            "out_devices": len(raw[0].sharding.device_set),
            "shard_rows": [int(a.data.shape[0]) for a in raw[1].addressable_shards],
            "s": s.tolist(), "y": y.tolist(), "x": x.tolist(),
        }))
        """
    )
    assert out["n_devices"] == N_DEVICES
    assert out["out_devices"] == N_DEVICES
    assert out["shard_rows"] == [2, 2, 2, 2]
    x = np.asarray(out["x"])
    np.testing.assert_allclose(out["s"], x.sum(axis=-1))
    np.testing.assert_allclose(out["y"], 3 * x)


@pytest.mark.slow
def test_sharded_mjx_rollout_equals_unsharded():
    """Ghostdog, MJX, 0.1 s episodes, batch (2, 3) = 6 rollouts over 4 devices (padded to 8):
    every result equals the single-device call to float rounding (compiles twice: ~40 s on
    the 2-core machine; ``sharded_rollout`` reuses the option's compiled function)."""
    out = run_with_devices(
        """
        import json, numpy as np
        from cpgjax.physics.engine import Engine
        from cpgjax.physics.sharding import sharded_rollout
        rng = np.random.default_rng(3)
        engine = Engine("ghostdog", "mjx", seconds=0.1)
        thetas = (0.3 * rng.standard_normal((2, 3, engine.n_params))).astype(np.float32)
        plain = engine.rollout(thetas)
        via_option = Engine("ghostdog", "mjx", seconds=0.1, shard=True)
        opt = via_option.rollout(thetas)
        sharded = sharded_rollout(via_option, thetas)   # the same compiled function
        f = lambda r: {k: np.asarray(getattr(r, k), float).tolist()
                       for k in ("ret", "distance", "spine_angle", "diverged")}
        import jax
        print(json.dumps({"n": len(jax.devices()), "plain": f(plain), "sharded": f(sharded),
                          "option": f(opt)}))
        """
    )
    assert out["n"] == N_DEVICES
    for key in ("ret", "distance", "spine_angle", "diverged"):
        plain = np.asarray(out["plain"][key])
        assert plain.shape == (2, 3)
        np.testing.assert_allclose(out["sharded"][key], plain, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(out["option"][key], plain, rtol=1e-5, atol=1e-7)
    assert np.all(np.isfinite(np.asarray(out["plain"]["ret"])))
