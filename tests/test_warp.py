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


def test_ghostdogs_floor_contact_bound():
    """Every GhostDog geom that may touch the floor, at MuJoCo Warp's most contacts with a
    plane: torso, head and pelvis boxes 8 each, 4 knee and 4 foot spheres 1 each; 4 rows a
    contact (pyramidal, condim 3), plus a row for each of the 9 limited hinges."""
    eng = Engine("ghostdog", "native", seconds=SECONDS)
    assert eng.warp_bound() == (3 * 8 + 8, 4 * 32 + 9)
    ncon, nefc = eng.warp_sizing()  # C MuJoCo's own peak in the gait: 3-4 feet on the floor
    assert 3 <= ncon <= 8 and nefc >= 4 * 3


def test_warp_episodes_equal_c_mujoco(thetas, native, capfd):
    eng = Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = eng.rollout(thetas)
    # buffers hold every floor contact the model can make, for 32 worlds: no rerun
    assert not [w for w in caught if "overflowed" in str(w.message)] and eng.warp_reruns == 0
    assert (eng.warp_capacity(), eng.warp_rows()) == eng.warp_bound()
    np.testing.assert_allclose(res.distance, native.distance, atol=1e-5)
    np.testing.assert_allclose(res.ret, native.ret, atol=1e-5)
    assert not np.any(res.diverged)
    # the policies differ enough that a dropped contact would show
    assert np.ptp(native.distance) > 0.01


def test_an_overflow_grows_the_buffer_and_reruns(thetas, native, capfd):
    eng = Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp", warp_contacts=1)
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = eng.rollout(thetas)
    grown = [w for w in caught if "overflowed" in str(w.message)]
    assert len(grown) == 2 and eng.warp_capacity() == 4  # 1 -> 2 -> 4 >= 3 foot contacts
    assert eng.warp_reruns == 2
    # the engine read the overflow bits once per batch; Warp itself printed nothing per step
    printed = capfd.readouterr()
    assert "overflow" not in printed.out + printed.err, printed
    np.testing.assert_allclose(res.distance, native.distance, atol=1e-5)


def test_collapsing_worlds_overflow_the_gaits_sizing_but_not_the_bound(monkeypatch):
    """Randomised physics, 5 x the masses on servos of 0.02 x their kp: within 0.8 s the
    robot sinks onto its knees, pelvis and torso (12 contacts, 48 rows in C MuJoCo), while
    buffers sized from the nominal gait's own peak (8 contacts, 32 rows) expect only its
    feet. That sizing overflows and runs the batch again; the floor-contact bound runs it
    once, equal to C MuJoCo."""
    from cpgjax.physics import randomize

    seconds = 1.0
    native = Engine("ghostdog", "native", seconds=seconds)
    thetas = np.zeros((2, native.n_params), np.float32)
    factors = randomize.fixed(native.model.nbody, mass=5.0, gain=0.02, n=2)
    weak = native.rollout(thetas, physics=factors)

    measured = Engine("ghostdog", "mjx", seconds=seconds, mjx_impl="warp")
    monkeypatch.setattr(measured, "warp_bound", lambda: None)  # the gait-measured rule
    assert (measured.warp_capacity(), measured.warp_rows()) == (8, 32)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        measured.rollout(thetas, physics=factors)
    assert measured.warp_reruns >= 1

    bound = Engine("ghostdog", "mjx", seconds=seconds, mjx_impl="warp")
    res = bound.rollout(thetas, physics=factors)
    assert bound.warp_reruns == 0
    np.testing.assert_allclose(res.distance, weak.distance, atol=1e-5)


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


def test_warp_model_prints_no_warning_per_step():
    from cpgjax.physics.episode import import_mjx

    eng = Engine("ghostdog", "mjx", seconds=SECONDS, mjx_impl="warp")
    _, m, _ = eng.episode_parts(2)
    assert m.opt._impl.warn_overflow == 0  # the engine checks the bits itself, per batch
    assert import_mjx() is not None


def test_a_bad_acceleration_is_a_divergence_not_an_overflow():
    """MuJoCo 4.2's BADQACC bit (12): the world blew up; larger buffers would not help."""
    import types

    import jax.numpy as jnp

    from cpgjax.physics.episode import WARP_BADQACC_BIT, bad_acceleration, buffer_overflow

    def data(bits):
        return types.SimpleNamespace(_impl=types.SimpleNamespace(overflow=jnp.asarray(bits)))

    assert WARP_BADQACC_BIT == 1 << 12
    assert bool(bad_acceleration(data(1 << 12))) and not bool(bad_acceleration(data(1 | 8)))
    assert int(buffer_overflow(data(1 << 12))) == 0
    assert not bool(bad_acceleration(types.SimpleNamespace()))  # MJX-JAX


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
