"""The closed loop on the NAO crawl: the task's own decision period, and falls judged against
the crawling posture rather than standing upright (docs/design.md §10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpgjax.rl.config import (
    RLConfig,
    decision_steps_for,
    derived_discount,
    gait_timing,
    task_defaults,
)


def test_the_decision_period_gives_about_ten_decisions_a_gait_cycle():
    """GhostDog: 0.588 s cycle at 16 ms -> 4 control steps; NAO crawl: 1 s at 10 ms -> 10;
    the discount rule then gives both the same gamma per decision."""
    period, dt = gait_timing("gallop")
    assert period == pytest.approx(1 / 1.7) and dt == 0.016
    assert decision_steps_for(period, dt) == 4
    period, dt = gait_timing("crawl")
    assert (period, dt) == (1.0, 0.01)
    assert decision_steps_for(period, dt) == 10
    assert task_defaults("nao") == task_defaults("crawl")
    assert task_defaults("crawl") == {"decision_steps": 10, "frequency_bound": 0.9}
    assert task_defaults("gallop") == {"decision_steps": 4}
    assert RLConfig.for_task("crawl").decision_steps == 10
    assert RLConfig.for_task("gallop").decision_steps == 4
    assert RLConfig.for_task("crawl", decision_steps=2, n_envs=8).decision_steps == 2
    assert RLConfig.for_task("crawl", decision_steps=None).decision_steps == 10
    assert decision_steps_for(0.05, 0.01) == 1  # never below one control step
    # tau / (4 T + L): 0.1 / 4.2 on the crawl (lag 0.2 s), 0.064 / 2.70 on the gallop
    assert derived_discount(0.1, 1.0, 0.2) == pytest.approx(1 - 0.1 / 4.2)
    assert derived_discount(0.064, 1 / 1.7, 0.35) == pytest.approx(0.9763, abs=1e-4)


def test_an_unknown_task_is_one_line():
    with pytest.raises(ValueError, match="unknown robot 'nosuch'"):
        RLConfig.for_task("nosuch")


@pytest.fixture(scope="module")
def nao_env():
    pytest.importorskip("brax")
    from cpgjax.rl.env import CPGEnv

    # the crawl's own settings: building the env checks RK4 at its top frequency, x 1.9
    config = RLConfig.for_task("crawl", seconds=0.6, contacts=False)
    env = CPGEnv("nao", config.env_config(1))
    assert env.config.frequency_bound == 0.9 and env.decision_steps == 10
    yield env
    env.close()


def test_a_crawling_torso_is_upright_at_its_keyframe(nao_env):
    """The NAO's torso is pitched 1.03 rad from the vertical on hands and knees: measured
    against that posture its uprightness is 1 at the start, not cos(1.03) = 0.52."""
    import jax.numpy as jnp

    from cpgjax.physics.geometry import quat_rotate
    from cpgjax.rl.env import up_z

    q0 = jnp.asarray(nao_env.robot.qpos0[3:7], jnp.float32)
    assert float(up_z(q0)) == pytest.approx(0.516, abs=0.01)
    assert np.asarray(quat_rotate(q0, nao_env.up_local)) == pytest.approx([0, 0, 1], abs=1e-6)
    ps = nao_env.reset_nominal().pipeline_state
    _, _, upright, fell = nao_env.control_step(ps, jnp.zeros(nao_env.action_size))
    assert float(upright) > 0.999 and not bool(fell)


def test_amplitude_x1_5_on_all_fours_is_no_fall(nao_env):
    """A constant amplitude x 1.5 rocks the crawling torso past 1.2 rad from the vertical
    within 0.6 s (0.44 s measured), yet only 0.25 rad from its keyframe posture over 10 s:
    judged against the keyframe it does not fall."""
    import jax
    import jax.numpy as jnp

    from cpgjax.rl.env import rollout, up_z

    n = nao_env.n_cells
    a = jnp.asarray([1.0] * n + [0.0] * n, jnp.float32)  # scale 1 + 0.5 * 1
    dist, fell, rec = jax.jit(lambda k: rollout(nao_env, lambda o, kk: a, k, record=True))(
        jax.random.PRNGKey(0)
    )
    assert float(np.min(np.asarray(up_z(rec[:, 3:7])))) < math.cos(1.2)  # the old rule fell
    assert not bool(fell)
    assert float(dist) > 0.0
