"""MuJoCo Warp as MJX's implementation (``Engine(mjx_impl="warp")``): its shared contact
buffer is sized per batch, an overflow is caught and the batch rerun with a larger one, and
its episodes equal C MuJoCo's. Warp runs its kernels on the CPU here (slowly: 0.5 s episodes).
"""

import warnings

import numpy as np
import pytest

pytest.importorskip("warp")
pytest.importorskip("mujoco.mjx.third_party.mujoco_warp")

from cpgjax.bench import random_thetas  # noqa: E402
from cpgjax.physics.engine import Engine  # noqa: E402

SECONDS = 0.5
BATCH = 32  # GhostDog's 3 foot contacts x 32 worlds overflow a one-world buffer (48)


@pytest.fixture(scope="module")
def thetas():
    n = Engine("ghostdog", "native", seconds=SECONDS).n_params
    return np.concatenate([np.zeros((1, n), np.float32), random_thetas(n, BATCH - 1)])


@pytest.fixture(scope="module")
def native(thetas):
    return Engine("ghostdog", "native", seconds=SECONDS).rollout(thetas)


def test_warp_episodes_equal_c_mujoco(thetas, native):
    eng = Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp")
    ncon, nefc = eng.warp_sizing()  # C MuJoCo's own peak: 3-4 feet on the floor
    assert 3 <= ncon <= 8 and nefc >= 4 * 3
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = eng.rollout(thetas)
    # buffers sized from C MuJoCo with headroom held for 32 worlds: no overflow, no rerun
    assert not [w for w in caught if "overflowed" in str(w.message)]
    assert eng.warp_capacity() == max(8, 2 * ncon) and eng.warp_rows() >= 2 * nefc
    np.testing.assert_allclose(res.distance, native.distance, atol=1e-5)
    np.testing.assert_allclose(res.ret, native.ret, atol=1e-5)
    assert not np.any(res.diverged)
    # the policies differ enough that a dropped contact would show
    assert np.ptp(native.distance) > 0.01


def test_an_overflow_grows_the_buffer_and_reruns(thetas, native):
    eng = Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp", warp_contacts=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = eng.rollout(thetas)
    grown = [w for w in caught if "overflowed" in str(w.message)]
    assert len(grown) == 2 and eng.warp_capacity() == 4  # 1 -> 2 -> 4 >= 3 foot contacts
    np.testing.assert_allclose(res.distance, native.distance, atol=1e-5)


def test_warp_refusals():
    with pytest.raises(ValueError, match="unknown MJX implementation"):
        Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="cuda")
    with pytest.raises(ValueError, match="not sharded"):
        Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp", shard=True)
    with pytest.raises(ValueError, match="warp_contacts"):
        Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp", warp_contacts=0)


def test_solver_iteration_limits_are_not_buffer_overflows():
    """MuJoCo Warp flags a Newton solve that used all its iterations (bit 9) or line-search
    steps (bit 10) in the same mask as a dropped contact; only the buffer bits mean wrong
    physics, so only they make the engine rerun with larger buffers."""
    import types

    import jax.numpy as jnp

    from cpgjax.physics.episode import buffer_overflow

    def data(bits):
        return types.SimpleNamespace(_impl=types.SimpleNamespace(overflow=jnp.asarray(bits)))

    assert int(buffer_overflow(data((1 << 9) | (1 << 10)))) == 0
    assert int(buffer_overflow(data((1 << 10) | (1 << 3)))) == 1 << 3  # narrowphase: contacts
    assert int(buffer_overflow(data(1))) == 1  # constraint rows (nefc > njmax)
    assert buffer_overflow(types.SimpleNamespace()) is None  # MJX-JAX: no buffers


def test_warp_model_warns_only_of_buffer_overflows():
    from cpgjax.physics.episode import WARP_BUFFER_OVERFLOW_BITS, import_mjx

    eng = Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp")
    _, m, _ = eng.episode_parts(2)
    assert m.opt._impl.warn_overflow == WARP_BUFFER_OVERFLOW_BITS
    assert not m.opt._impl.warn_overflow & (1 << 10)
    assert import_mjx() is not None


def test_mjx_defaults_to_warp_on_an_nvidia_gpu(monkeypatch):
    from cpgjax.physics import engine

    monkeypatch.setattr(engine, "nvidia_gpu_available", lambda: True)
    assert engine.default_mjx_impl() == "warp"
    monkeypatch.setattr(engine, "warp_importable", lambda: False)
    assert engine.default_mjx_impl() == "jax"
    monkeypatch.setattr(engine, "nvidia_gpu_available", lambda: False)
    monkeypatch.setattr(engine, "warp_importable", lambda: True)
    assert engine.default_mjx_impl() == "jax"
    assert Engine("ghostdog", "mjx", seconds=SECONDS).mjx_impl == "jax"  # this CPU
    assert Engine("ghostdog", "native", seconds=SECONDS).mjx_impl is None
    with pytest.raises(ValueError, match="graph mode"):
        engine.warp_graph_mode("cuda-graph")
