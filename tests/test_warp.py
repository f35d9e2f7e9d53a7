"""MuJoCo Warp as MJX's implementation (``Engine(mjx_impl="warp")``): its shared contact
buffer is sized per batch, an overflow is caught and the batch rerun with a larger one, and
its episodes equal C MuJoCo's. Warp runs its kernels on the CPU here (slowly: 0.5 s episodes).
"""

import warnings

import numpy as np
import pytest

pytest.importorskip("mujoco_warp")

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
    res = eng.rollout(thetas)
    assert eng.warp_capacity() == 16  # the default held: no overflow, no rerun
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
