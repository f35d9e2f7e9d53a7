"""The on-device training program (MJX): chunks of trials in one compiled scan equal the
trial-by-trial host loop, and make_train's pure train(key) vmaps over seeds.

MJX on a CPU is slow to compile, so one tiny case (GhostDog, 0.1 s episodes, H = 3) is shared.
"""

import jax
import numpy as np
import pytest

from cpgjax.training import on_device
from cpgjax.training.build import make_engine
from cpgjax.training.trainer import TrainConfig, Trainer

CFG = TrainConfig(
    task="gallop",
    learner="enac",
    backend="mjx",
    n_trials=4,
    n_rollouts=3,
    seconds=0.1,
    checkpoint_every=2,  # two chunks of 2 trials: one compiled chunk program
    sigma=0.3,
    lr=50.0,  # 0.1 s episodes barely move the robot: a large step so theta visibly changes
)


@pytest.fixture(scope="module")
def engine():
    return make_engine(CFG)


@pytest.fixture(scope="module")
def logged(engine, tmp_path_factory):
    """The host loop with its trainer's reports, and the on-device run as ``cpgjax train``
    trains it (:func:`cpgjax.experiments.runs.train_batch`), with its TensorBoard streams."""
    from cpgjax.experiments.runs import cross_runs, train_batch

    reports = []
    host = Trainer(CFG, engine, on_device=False).run(seeds=(0, 1), callback=reports.append)
    out = tmp_path_factory.mktemp("device")
    runs = cross_runs(CFG, (0, 1), None)
    device = train_batch(CFG, runs, out, engine, progress=False, checkpoints=False, tb=out)
    return host, device, reports, out


@pytest.fixture(scope="module")
def host_and_device(logged):
    return logged[:2]


@pytest.mark.slow
def test_chunks_equal_the_host_loop(host_and_device):
    host, device = host_and_device
    assert device.n_trials_run == host.n_trials_run == CFG.n_trials
    np.testing.assert_array_equal(device.history["accepted"], host.history["accepted"])
    np.testing.assert_allclose(device.history["mean_return"], host.history["mean_return"], 1e-5)
    np.testing.assert_allclose(device.thetas, host.thetas, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(device.accepted_updates, host.accepted_updates)
    # the case is not trivial: theta moved and the two seeds differ
    assert np.abs(device.thetas).max() > 1e-3
    assert not np.allclose(device.thetas[0], device.thetas[1])


@pytest.mark.slow
def test_chunks_write_every_trial_with_its_mean_distance(logged):
    """Issue 31.2: the on-device chunks report every trial once the chunk has run, and the
    TensorBoard streams hold each trial's mean return and mean distance of its rollouts, as
    the host loop measures them trial by trial (to float rounding)."""
    from cpgjax.experiments import tblog

    host, device, reports, out = logged
    assert [r.trial for r in reports] == [1, 2, 3, 4]
    for i, name in enumerate(("enac_seed0", "enac_seed1")):
        written = tblog.events(out / name)
        assert [s for s, _ in written] == [1, 2, 3, 4]
        got = np.array([[t["return/mean"], t["distance"]] for _, t in written])
        np.testing.assert_allclose(got[:, 0], device.history["mean_return"][:, i], rtol=1e-6)
        want = [r.mean_distance[i] for r in reports]
        np.testing.assert_allclose(got[:, 1], want, rtol=1e-4, atol=1e-6)
    assert np.ptp([r.mean_distance for r in reports]) > 0  # it moves, differently per trial


@pytest.mark.slow
def test_make_train_vmaps_over_seeds(engine, host_and_device):
    host, _ = host_and_device
    train = on_device.make_train(CFG, engine)
    keys = jax.vmap(jax.random.PRNGKey)(np.array([0, 1], np.uint32))
    hyper = jax.tree.map(lambda x: np.stack([x, x]), train.learner.default_hyper)
    state, hist = jax.jit(jax.vmap(train))(keys, hyper)
    np.testing.assert_array_equal(np.asarray(hist["accepted"]).T, host.history["accepted"])
    np.testing.assert_allclose(np.asarray(hist["mean_return"]).T, host.history["mean_return"], 1e-5)


@pytest.mark.slow
def test_mujoco_warp_trains_as_mjx_jax(host_and_device):
    """The on-device program with MuJoCo Warp's physics (on the CPU here) makes the same
    accepted updates as with MJX-JAX's."""
    pytest.importorskip("mujoco.mjx.third_party.mujoco_warp")
    _, device = host_and_device
    warp = Trainer(CFG.replace(mjx_impl="warp")).run(seeds=(0, 1))
    np.testing.assert_array_equal(warp.history["accepted"], device.history["accepted"])
    np.testing.assert_allclose(
        warp.history["mean_return"], device.history["mean_return"], rtol=1e-4, atol=1e-6
    )
    # float32 differences of the two physics (~5e-8 in the returns) pass through lr = 50:
    # the parameters agree to 0.5 % of their scale
    scale = np.abs(device.thetas).max()
    np.testing.assert_allclose(warp.thetas, device.thetas, rtol=0, atol=5e-3 * scale)


@pytest.mark.slow
def test_per_run_features_on_device(engine, host_and_device):
    """A batch whose runs choose their eNAC feature (a traced 0/1 in the hyper) trains on
    the device as on the host; its paper-feature run is the one trained without a per-run
    choice (CFG's feature is the training default, paper; same seed and batch shape), and
    its natural-feature run differs from that one's seed-1 run."""
    _, device = host_and_device
    runs = [{"seed": 0, "feature": "paper"}, {"seed": 1, "feature": "natural"}]
    host = Trainer(CFG, engine, on_device=False).run(runs=runs)
    dev = Trainer(CFG, engine, on_device=True).run(runs=runs)
    np.testing.assert_array_equal(dev.history["accepted"], host.history["accepted"])
    np.testing.assert_allclose(dev.history["mean_return"], host.history["mean_return"], 1e-5)
    np.testing.assert_allclose(dev.thetas, host.thetas, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(dev.history["accepted"][:, 0], device.history["accepted"][:, 0])
    np.testing.assert_allclose(dev.thetas[0], device.thetas[0], rtol=1e-5, atol=1e-6)
    # the natural step (alpha sigma^2 w) is far shorter than the paper's: max |theta| 3e-5
    # against the paper run's 1e-2 (measured)
    assert np.abs(dev.thetas[1]).max() < 0.1 * np.abs(device.thetas[1]).max()


def test_make_train_refuses_the_native_backend():
    with pytest.raises(ValueError, match="MJX backend"):
        on_device.make_train(CFG, make_engine(CFG.replace(backend="native", seconds=0.1)))
