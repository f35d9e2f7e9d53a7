"""Closed loop: a policy that modulates the CPG once per decision (CPG-RL).

Bellegarda & Ijspeert, "CPG-RL: Learning Central Pattern Generators for Quadruped
Locomotion", RA-L 2022: a PPO policy sets, at each control step, every oscillator's intrinsic
amplitude and frequency from proprioception; the CPG turns them into joint targets. Here the
CPG is this project's (Li, Lowe & Ziemke 2014, section 2.1: phase oscillators -> periodic
DMPs -> joint targets, :mod:`cpgjax.control.controller`) and the DMP weights are fixed: the
unlearned gait (zeros) or an episodic run's learned theta. docs/design.md §10.

**Decision** (``decision_steps`` k, default 4): the policy acts every k control steps and its
action is held between, so that one decision lasts long enough for its effect to show: on the
GhostDog an amplitude change reaches 63 % of its effect on the joint targets after 0.19 s, the
hip servos' filters add 0.15 s, and forward progress follows 0.4-0.6 s later, while a control
step is 16 ms. The discount per decision follows from k (:func:`cpgjax.rl.config.
derived_discount`). An episode of ``n_steps`` control steps is ``ceil(n_steps / k)`` decisions.

**Action** (per decision, one pair per CPG cell, each in [-1, 1], clipped):

* amplitude scale ``s_i = 1 + amplitude_bound * a_i`` (default bound 0.5: s in [0.5, 1.5];
  CPG-RL's intrinsic amplitude mu lies in [1, 2], a range of a factor 2 as here). It sets the
  cell's target amplitude ``R_i s_i``; the radius r_i follows at the oscillator's own rate
  (a_i = 50 1/s, paper 2.1.1), so the policy cannot make the clock jump. The DMP is a linear
  filter of ``amp A_i + f(W_i)`` (paper Eq. 1); ``A_i = r_i sin W_i`` scales with r_i and the
  forcing term is scaled by ``r_i / R_i`` too, so the whole learned shape scales, not only
  its unlearned sine.
* frequency offset ``omega_i (1 + frequency_bound * b_i)`` on both the ascending and the
  descending frequency (default bound 0.5: 0.5 to 1.5 x the gait's; CPG-RL bounds omega to
  [0, 4.5] Hz). The DMP's tau = 1/omega follows it (paper Eq. 1), so the shape stays in phase.

The zero action gives s = 1 and a factor 1 exactly, ``r_i / R_i = 1`` exactly (r starts at R
and ``dr/dt = a (R - r)`` stays 0): the same float operations as the open-loop controller,
so the same targets as ``cpgjax train``'s episode for the same weights (tests/test_rl.py).

**Observation** (CPG-RL's proprioception): the cells' phases as (cos W, sin W) and their
radii r; the joint positions ``qpos[7:]`` and velocities ``qvel[6:]``; gravity and the
angular velocity in the torso frame; with ``markov`` (default) the action held (the
previous decision's), every DMP's state (y, z) and the actuators' internal state ``act``
(a filtered actuator's output; none on a model without), so that with the physics the
controller's whole state is observed; with ``contacts`` (needs the spec's ``[[feet]]``) each
foot's floor contact (0/1), last.

**Reward** per decision, in m/s: the torso's forward progress ``dx`` (m) along the spec's
forward axis over the decision, divided by its duration ``tau = k dt``, so an episode's sum of
rewards x tau is the distance D of ``cpgjax train``. Shaping terms (:class:`Shaping`, each off
at weight 0; ``Shaping.none()`` turns them all off), each in m/s: ``- tilt * mean(1 - u)``
over the decision's control steps (u: the world z of the torso-frame direction that points
up at the keyframe, :attr:`CPGEnv.up_local`; 1 in the start's posture, so a crawling torso
pitched 1.03 rad from the vertical is not leaning),
``- action_rate * mean((a - a_prev)^2)`` (smooth modulation between decisions), ``- fall /
tau`` once at a fall (``fall`` metres of progress). Progress and tilt stop counting at the
control step that fell. A fall (the torso tilted past ``fall_tilt`` from its keyframe
posture, heading apart, or lower than ``fall_height`` x its keyframe height) or a diverged
state ends the episode (``done``).
Episodes start at the keyframe with the CPG phase-locked, as the open-loop episode does;
``reset_noise`` (:class:`cpgjax.rl.config.ResetNoise`) shifts a training episode's start:
every oscillator's phase by one uniform shift (the gait stays locked), each joint's angle,
and the torso's heading (yaw), each uniform in +-X. The evaluation episode (:func:`rollout`)
always starts at the keyframe.

**Robust training** (docs/design.md §10; off by default): ``pushes`` (:class:`cpgjax.rl.
config.Pushes`) gives each training episode its own lateral pushes on the torso (times and
sides drawn at the episode's first decision), ``randomize`` and ``slopes`` a bank of physics
variants drawn once (:func:`draw_variants`; variant 0 the model) of which each episode picks
one, ``terrain`` the ground (:mod:`cpgjax.physics.terrain`). The draws come from a key in
the state's ``info``, which brax's auto-reset keeps while it restores the start state, so
every episode draws anew. The evaluation episode (:func:`rollout`) runs on variant 0
without pushes unless its ``start`` sets them (the hard suite, :mod:`cpgjax.rl.suite`).

**Physics.** ``backend="mjx"``: ``mjx.step`` inside the jitted step (:func:`cpgjax.physics.
episode.mjx_control_step`); everything is one JAX program that ``jit``/``vmap``/``scan`` take
whole, on a GPU with MuJoCo Warp (``mjx_impl="warp"``). ``backend="native"``: the controller
and the policy stay in JAX, and the physics of the whole batch is one ``jax.pure_callback``
into C MuJoCo's thread pool (``mujoco.rollout``, :class:`cpgjax.physics.native.NativePool`),
``n_substeps`` steps per call. The physics state crosses into JAX as the bits of its float64
``mjSTATE_FULLPHYSICS`` vector (uint32 pairs), so no precision is lost between control steps;
the solver's warm start is not part of that state and restarts at zero each control step.
Foot contacts come from MuJoCo contact sensors added to a copy of the model (sensors never
change the dynamics).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from cpgjax.control import controller, cpg
from cpgjax.physics import episode as ep
from cpgjax.physics import feedback as fbm
from cpgjax.physics import perturb
from cpgjax.physics.actuation import ctrl_from_targets, safe_ctrl, unstable
from cpgjax.physics.geometry import quat_rotate
from cpgjax.physics.terrain import NAME as TERRAIN
from cpgjax.physics.terrain import copy_contact_settings
from cpgjax.rl.config import ENV_BACKENDS, EnvConfig, Shaping

__all__ = ["ENV_BACKENDS", "CPGEnv", "EnvConfig", "Shaping", "rollout", "zero_policy"]

#: MuJoCo Warp's foot contact (m): a sphere foot this close to the floor touches it.
CONTACT_MARGIN = 0.002
#: The controller's own lag (s): on the GhostDog an amplitude change reaches 63 % of its
#: effect on the joint targets after 0.19 s (the oscillator's radius and the DMP's filter).
CONTROLLER_LAG = 0.2


# --- the modulated controller (pure) -------------------------------------------------------


def modulate(params: controller.ControllerParams, amp_scale, freq_factor):
    """The controller's parameters under an action: target amplitudes ``R_i s_i`` and both
    frequencies ``omega_i f_i`` (``amp_scale``, ``freq_factor``: (n_cells,))."""
    c = params.cpg
    return params._replace(
        cpg=c._replace(
            target_amplitude=c.target_amplitude * amp_scale,
            ascending_freq=c.ascending_freq * freq_factor,
            descending_freq=c.descending_freq * freq_factor,
        )
    )


def modulated_step(
    params: controller.ControllerParams,
    state: controller.ControllerState,
    weights,
    amp_scale,
    freq_factor,
    dt: float,
    substeps: int = 1,
) -> tuple[controller.ControllerState, controller.ControllerOutput]:
    """:func:`cpgjax.control.controller.step` under a CPG-RL action: the CPG at the modulated
    amplitudes and frequencies (:func:`modulate`), the DMP forcing scaled by each cell's
    ``r_i / R_i`` at every RK4 stage. With ``amp_scale = freq_factor = 1`` every operation is
    the open-loop step's (a factor of exactly 1)."""
    mparams = modulate(params, amp_scale, freq_factor)
    jw = controller.joint_weights(params, weights)
    r0 = params.cpg.target_amplitude
    h = dt / substeps

    def deriv(x):
        ratio = (x.cpg.amplitude / r0)[params.joint_cell]
        return controller.derivatives(mparams, x, jw * ratio[:, None])

    def substep(_, s):
        return cpg.rk4(deriv, s, h)

    state = jax.lax.fori_loop(0, substeps, substep, state) if substeps > 1 else substep(0, state)
    return state, controller.targets(mparams, state)


def turned(quat, yaw):
    """The unit quaternion (w, x, y, z) ``quat`` turned by ``yaw`` (rad) about the world's
    vertical: ``(cos yaw/2, 0, 0, sin yaw/2) * quat``."""
    c, s = jnp.cos(yaw / 2), jnp.sin(yaw / 2)
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


def up_local(quat0):
    """The torso-frame unit vector that points along the world's vertical at ``quat0``
    (w, x, y, z): its world z at a later pose is the cosine of the tilt away from that
    posture, heading changes apart (:func:`cpgjax.physics.geometry.tilt_angle`)."""
    q0 = np.asarray(quat0, np.float64)
    conj = q0 * np.asarray([1.0, -1.0, -1.0, -1.0])
    return np.asarray(quat_rotate(conj, np.asarray([0.0, 0.0, 1.0])), np.float32)


def up_z(quat):
    """Vertical component of the torso's z axis (1 upright, 0 on its side), any leading axes."""
    x, y = quat[..., 1], quat[..., 2]
    return 1.0 - 2.0 * (x * x + y * y)


# --- native physics behind a host callback ---------------------------------------------------


def contact_sensor_model(robot, model):
    """A copy of ``model`` (the robot's MJCF) with one MuJoCo contact sensor per foot geom
    against the world body (``data="found"``), for the native backend's contact observation.
    Refused when the recompiled MJCF's sizes differ from ``model`` (a model edited after
    loading)."""
    import mujoco

    if robot.mjcf_path is None:
        raise ValueError(
            f"robot {robot.name!r} has no MJCF file to add contact sensors to; use --no-contacts"
        )
    spec = mujoco.MjSpec.from_file(str(robot.mjcf_path))
    ground = ['body2="world"']
    terrain = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TERRAIN)
    if terrain >= 0:  # rough ground: the same heightfield, sensed as the floor is
        _add_terrain(spec, model, terrain)
        ground.append(f'body2="{TERRAIN}"')
    names = []
    for foot in robot.feet:
        for g in foot.geoms:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g))
            if not name:
                raise ValueError(
                    f"robot {robot.name!r}: foot {foot.name!r} has an unnamed geom; name it in "
                    "the MJCF for contact observations on the native backend, or use --no-contacts"
                )
            names.append(name)
    xml = spec.to_xml()
    sensors = "".join(
        f'<contact geom1="{n}" {g} data="found" num="1"/>' for n in names for g in ground
    )
    xml = xml.replace("</mujoco>", f"<sensor>{sensors}</sensor></mujoco>")
    out = mujoco.MjModel.from_xml_string(xml)
    for field in ("nq", "nv", "nu", "na", "nbody", "ngeom"):
        if getattr(out, field) != getattr(model, field):
            raise ValueError(
                f"robot {robot.name!r}: its model differs from its MJCF ({field}); contact "
                "observations on the native backend need the MJCF as loaded: use --no-contacts"
            )
    # the robot's model may be a variant (an incline, randomised physics): carry it over
    from cpgjax.physics.randomize import FIELDS

    out.opt.gravity[:] = model.opt.gravity
    out.opt.timestep = model.opt.timestep
    for field in FIELDS:
        getattr(out, field)[...] = getattr(model, field)
    if terrain >= 0:
        out.hfield_data[:] = model.hfield_data
        for field in ("geom_contype", "geom_conaffinity"):
            getattr(out, field)[:] = getattr(model, field)
    foot_of_sensor = [k for k, foot in enumerate(robot.feet) for _ in foot.geoms for _ in ground]
    return out, np.asarray(foot_of_sensor, np.int32)


def _add_terrain(spec, model, geom: int) -> None:
    """Into the MjSpec ``spec`` (the robot's MJCF), the heightfield geom ``geom`` of ``model``
    (:func:`cpgjax.physics.terrain.terrain_model`) on a static body of the same name: its
    size, place and contact settings; its heights are copied after compiling."""
    import mujoco

    h = int(model.geom_dataid[geom])
    nrow, ncol = int(model.hfield_nrow[h]), int(model.hfield_ncol[h])
    spec.add_hfield(
        name=TERRAIN,
        nrow=nrow,
        ncol=ncol,
        size=[float(v) for v in model.hfield_size[h]],
        userdata=[0.0] * (nrow * ncol),
    )
    body = spec.worldbody.add_body(name=TERRAIN)
    g = body.add_geom(
        name=TERRAIN,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname=TERRAIN,
        pos=[float(v) for v in model.geom_pos[geom]],
        quat=[float(v) for v in model.geom_quat[geom]],
        density=0.0,
    )
    copy_contact_settings(g, model, geom)


class NativePhysics:
    """The native backend's step: a batch of physics states (bits of float64 state vectors)
    and ctrl rows -> the states after ``n_substeps`` steps, with qpos, qvel, foot contacts
    and a divergence flag; one ``mujoco.rollout`` call for the whole batch."""

    def __init__(
        self,
        robot,
        model,
        n_substeps: int,
        ctrl0,
        max_speed: float,
        *,
        contacts: bool,
        nthread: int | None,
        pushable: bool = False,
        body: int = 0,
        variants=None,
        models=None,
    ):
        import os

        import mujoco

        from cpgjax.physics.native import NativePool

        self.n_feet = len(robot.feet) if contacts else 0
        if contacts:
            model, self.foot_of_sensor = contact_sensor_model(robot, model)
        else:
            self.foot_of_sensor = np.zeros((0,), np.int32)
        self.model = model
        self.n_substeps = int(n_substeps)
        self.ctrl0 = np.asarray(ctrl0, np.float64)
        self.max_speed = float(max_speed)
        # the cores this process may run on (a pinned run's, not the machine's)
        usable = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
        self.pool = NativePool(model, nthread or (len(usable) if usable else os.cpu_count() or 1))
        self.pushable, self.body = bool(pushable), int(body)
        # the physics variants: row 0 the model itself, then one MjModel per variant
        self.models = None if variants is None else variant_models(model, *variants)
        if models is not None:
            if contacts:
                models = [contact_sensor_model(robot, m)[0] for m in models]
            self.models = [model, *models]
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = int(mujoco.mj_stateSize(model, spec))
        self.control_spec = int(mujoco.mjtState.mjSTATE_CTRL)
        if self.pushable:
            self.control_spec |= int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
        data = robot.make_data(model)
        state0 = np.empty(self.nstate)
        mujoco.mj_getState(model, data, state0, spec)
        self.state0 = state0
        self.contact0 = self._contacts(np.asarray(data.sensordata)[None])[0]

    def _contacts(self, sensordata):
        out = np.zeros(sensordata.shape[:-1] + (self.n_feet,), np.float32)
        for s, foot in enumerate(self.foot_of_sensor):
            out[..., foot] = np.maximum(out[..., foot], sensordata[..., s] > 0)
        return out

    def split(self, states):
        """qpos, qvel and act of ``mjSTATE_FULLPHYSICS`` vectors (time, qpos, qvel, act, ...)."""
        nq, nv, na = self.model.nq, self.model.nv, self.model.na
        return (
            states[..., 1 : 1 + nq],
            states[..., 1 + nq : 1 + nq + nv],
            states[..., 1 + nq + nv : 1 + nq + nv + na],
        )

    def host_step(self, bits, ctrl, force, variant):
        """Host side (NumPy): ``bits`` (..., 2 nstate) uint32, ``ctrl`` (..., nu) float32,
        ``force`` (..., 3) the push's world force on the torso over the step (N), ``variant``
        (...) int32 the physics variant (0: the model)."""
        lead = bits.shape[:-1]
        states = np.ascontiguousarray(bits).reshape(-1, 2 * self.nstate).view(np.float64)
        u, bad = safe_ctrl(np.asarray(ctrl, np.float64).reshape(-1, self.model.nu), self.ctrl0)
        control = np.repeat(u[:, None, :], self.n_substeps, axis=1)
        if self.pushable:
            f = np.asarray(force, np.float64).reshape(-1, 3)
            frc = np.zeros((len(f), self.model.nbody, 6))
            frc[:, self.body, :3] = f
            frc = np.repeat(frc.reshape(len(f), 1, -1), self.n_substeps, axis=1)
            control = np.concatenate([control, frc], axis=-1)
        model = self.model
        if self.models is not None:
            model = [self.models[int(i)] for i in np.asarray(variant).reshape(-1)]
        out, sens = self.pool.runner.rollout(
            model,
            self.pool.datas,
            states,
            control,
            control_spec=self.control_spec,
            initial_warmstart=np.zeros((states.shape[0], self.model.nv)),
        )
        # MuJoCo stops integrating a rollout it finds unstable: its time stops advancing
        t_end = states[:, 0] + self.n_substeps * self.model.opt.timestep
        stalled = np.abs(out[:, -1, 0] - t_end) > 0.5 * self.model.opt.timestep
        final = np.ascontiguousarray(out[:, -1])
        qpos, qvel, act = self.split(final)
        diverged = bad.any(-1) | stalled | np.asarray(unstable(qpos, qvel, self.max_speed))
        contact = self._contacts(sens[:, -1])
        with np.errstate(invalid="ignore", over="ignore"):
            return (
                final.view(np.uint32).reshape(lead + (2 * self.nstate,)),
                qpos.astype(np.float32).reshape(lead + (-1,)),
                qvel.astype(np.float32).reshape(lead + (-1,)),
                act.astype(np.float32).reshape(lead + (-1,)),
                contact.reshape(lead + (self.n_feet,)),
                diverged.reshape(lead),
            )

    def step(self, bits, ctrl, force, variant):
        """The JAX side: one ``pure_callback`` (batched over any vmap axes at once)."""
        nq, nv = self.model.nq, self.model.nv
        lead = bits.shape[:-1]
        shapes = (
            jax.ShapeDtypeStruct(lead + (2 * self.nstate,), jnp.uint32),
            jax.ShapeDtypeStruct(lead + (nq,), jnp.float32),
            jax.ShapeDtypeStruct(lead + (nv,), jnp.float32),
            jax.ShapeDtypeStruct(lead + (self.model.na,), jnp.float32),
            jax.ShapeDtypeStruct(lead + (self.n_feet,), jnp.float32),
            jax.ShapeDtypeStruct(lead, jnp.bool_),
        )
        return jax.pure_callback(
            self.host_step, shapes, bits, ctrl, force, variant, vmap_method="broadcast_all"
        )

    def host_start(self, qpos):
        """Host side: start states at the keyframe with ``qpos`` (..., nq) float32 instead
        of its own (velocities and actuator states the keyframe's), made consistent by
        ``mj_forward`` (the contacts)."""
        import mujoco

        lead = qpos.shape[:-1]
        flat = np.asarray(qpos, np.float64).reshape(-1, self.model.nq)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        data = self.pool.datas[0]
        states = np.empty((len(flat), self.nstate))
        sens = np.empty((len(flat), self.model.nsensordata))
        for i, q in enumerate(flat):
            mujoco.mj_setState(self.model, data, self.state0, spec)
            data.qpos[:] = q
            mujoco.mj_forward(self.model, data)
            mujoco.mj_getState(self.model, data, states[i], spec)
            sens[i] = data.sensordata
        qp, qv, act = self.split(states)
        return (
            states.view(np.uint32).reshape(lead + (2 * self.nstate,)),
            qp.astype(np.float32).reshape(lead + (-1,)),
            qv.astype(np.float32).reshape(lead + (-1,)),
            act.astype(np.float32).reshape(lead + (-1,)),
            self._contacts(sens).reshape(lead + (self.n_feet,)),
        )

    def start(self, qpos):
        """The JAX side of :meth:`host_start`: the physics part of a start state."""
        lead = qpos.shape[:-1]
        m = self.model
        shapes = (
            jax.ShapeDtypeStruct(lead + (2 * self.nstate,), jnp.uint32),
            jax.ShapeDtypeStruct(lead + (m.nq,), jnp.float32),
            jax.ShapeDtypeStruct(lead + (m.nv,), jnp.float32),
            jax.ShapeDtypeStruct(lead + (m.na,), jnp.float32),
            jax.ShapeDtypeStruct(lead + (self.n_feet,), jnp.float32),
        )
        out = jax.pure_callback(self.host_start, shapes, qpos, vmap_method="broadcast_all")
        return dict(zip(("bits", "qpos", "qvel", "act", "contact"), out, strict=True))

    def initial(self):
        qpos, qvel, act = self.split(self.state0)
        return {
            "bits": jnp.asarray(self.state0.view(np.uint32)),
            "qpos": jnp.asarray(qpos, jnp.float32),
            "qvel": jnp.asarray(qvel, jnp.float32),
            "act": jnp.asarray(act, jnp.float32),
            "contact": jnp.asarray(self.contact0, jnp.float32),
        }

    def close(self):
        self.pool.close()


# --- physics variants and pushes of training episodes ----------------------------------------


class Variants(NamedTuple):
    """A bank of physics variants (NumPy): the :mod:`cpgjax.physics.randomize` factors of
    each (leading axis V) and its gravity (V, 3) (a slope: tilted gravity)."""

    factors: object  # randomize.Factors, leading axis V
    gravity: np.ndarray  # (V, 3)


def draw_variants(key, model, config: EnvConfig, forward_axis) -> Variants | None:
    """``config.variants`` variants of ``model``: factors uniform in the ranges of
    ``config.randomize``, and an incline of angle uniform in ``[0, config.slopes]`` degrees
    rising toward a uniform direction (:func:`cpgjax.physics.perturb.slope_gravity`, the
    model's |g|); None when neither is asked. Pure in ``key``."""
    from cpgjax.physics import randomize
    from cpgjax.rl.config import check_randomize

    if not config.randomized:
        return None
    n = int(config.variants)
    k_phys, k_angle, k_heading = jax.random.split(key, 3)
    factors = randomize.sample(k_phys, check_randomize(config.randomize), n, model.nbody)
    factors = randomize.Factors(*(np.asarray(f) for f in factors))
    top = math.radians(config.slopes)
    angle = np.asarray(jax.random.uniform(k_angle, (n,), minval=0.0, maxval=top), np.float64)
    heading = np.asarray(
        jax.random.uniform(k_heading, (n,), minval=-math.pi, maxval=math.pi), np.float64
    )
    g = perturb.gravity_magnitude(model)
    if config.slopes > 0:
        gravity = np.stack(
            [
                perturb.slope_gravity(a, h, forward_axis, g)
                for a, h in zip(angle, heading, strict=True)
            ]
        )
    else:
        gravity = np.tile(np.asarray(model.opt.gravity, np.float64), (n, 1))
    return Variants(factors, gravity)


def variant_models(model, factors, gravity) -> list:
    """``[model] + [one MjModel per variant]`` (native: ``mujoco.rollout`` takes a model per
    rollout)."""
    from cpgjax.physics import randomize

    info = randomize.model_info(model)
    out = [model]
    for i in range(len(gravity)):
        m = randomize.apply_native(model, randomize.take(factors, i), info=info)
        m.opt.gravity[:] = gravity[i]
        out.append(m)
    return out


def variant_fields(mjx_model, variants: Variants) -> dict:
    """The randomised fields of every variant, row 0 the model's own (``tree_replace`` keys
    of an ``mjx.Model``, arrays with a leading axis V + 1)."""
    from cpgjax.physics import randomize

    info = randomize.model_info(mjx_model)
    fields = randomize.model_fields(mjx_model)
    nominal = randomize.nominal(1, variants.factors.mass.shape[-1])
    factors = randomize.Factors(
        *(
            np.concatenate([np.asarray(a), np.asarray(b)])
            for a, b in zip(nominal, variants.factors, strict=True)
        )
    )
    out = randomize.scaled_fields(fields, info, randomize.Factors(*map(jnp.asarray, factors)))
    g0 = jnp.asarray(mjx_model.opt.gravity)[None]
    out["opt.gravity"] = jnp.concatenate([g0, jnp.asarray(variants.gravity, g0.dtype)])
    return out


def push_force(times, signs, impulse: float, duration: float, left, t, dt: float):
    """(3,) world force (N) over control step ``t`` of pushes of ``impulse`` N s toward
    ``signs`` (+1 left, -1 right) times ``left`` (3,), each over ``[times_j, times_j +
    duration)``: the held force of :func:`cpgjax.physics.perturb.push_force`, summed (JAX)."""
    t0 = t.astype(jnp.float32) * dt
    overlap = jnp.clip(jnp.minimum(t0 + dt, times + duration) - jnp.maximum(t0, times), 0.0, dt)
    scale = jnp.sum(signs * overlap) * (impulse / (duration * dt))
    return scale * jnp.asarray(left, jnp.float32)


# --- the environment -------------------------------------------------------------------------


class CPGEnv(Env):
    """The robot under the CPG-DMP controller with a CPG-RL action (module docstring), as a
    brax environment (``reset(rng) -> State``, ``step(state, action) -> State``; wrap it with
    ``brax.envs.wrappers.training.wrap`` for training).

    Args:
        robot: a :class:`cpgjax.physics.robot.Robot` (or name / spec path).
        config: :class:`EnvConfig`.
        theta: the DMP weights (P,) (None: zeros, the unlearned gait).
        model: an MjModel replacing the robot's (a variant: randomised physics).
        perturbation: a :class:`cpgjax.physics.perturb.Perturbation` (push, incline).
        models: physics variants 1..V as MjModels of the model's sizes (native only; the
            hard suite's cases), instead of those ``config`` draws; a state's ``variant``
            picks one (0: the model).
    """

    def __init__(
        self,
        robot,
        config: EnvConfig = EnvConfig(),
        theta=None,
        *,
        model=None,
        perturbation=None,
        models=None,
    ):
        from cpgjax.physics.robot import Robot, load_robot

        if not isinstance(robot, Robot):
            robot = load_robot(robot)
        config = config.check()
        self.robot, self.config = robot, config
        contacts = bool(robot.feet) if config.contacts is None else bool(config.contacts)
        if contacts and not robot.feet:
            raise ValueError(
                f"contact observations need the robot's feet, and robot {robot.name!r} has "
                "none: add [[feet]] to its robot.toml (robots/README.md) or use --no-contacts"
            )
        self.contacts = contacts
        params = robot.controller_params(amp_mode=config.amp_mode, n_basis=config.n_basis)
        self.params = params
        self.n_cells = int(np.asarray(params.cpg.ascending_freq).shape[0])
        self.n_basis = int(config.n_basis)
        n_rows = controller.n_learned_rows(params)
        self.n_params = n_rows * self.n_basis
        theta = np.zeros(self.n_params, np.float32) if theta is None else np.asarray(theta)
        if theta.shape != (self.n_params,):
            raise ValueError(
                f"theta must have {self.n_params} DMP weights for robot {robot.name!r} "
                f"({n_rows} learned rows x {self.n_basis}), got shape {theta.shape}"
            )
        self.theta = theta.astype(np.float32)
        self.weights = jnp.asarray(self.theta.reshape(n_rows, self.n_basis))
        self.state0 = robot.controller_init(params)
        self.dt = float(robot.control_dt)
        self.substeps = int(robot.controller_substeps)
        self.n_substeps = int(robot.n_substeps)
        self.n_steps = robot.n_steps(config.seconds)
        self.decision_steps = int(config.decision_steps)
        #: Decisions per episode: the episode's control steps, the last decision whole.
        self.n_decisions = -(-self.n_steps // self.decision_steps)
        # RK4 must stay stable at the highest frequency the action can ask for
        top = modulate(params, 1.0, 1.0 + config.frequency_bound)
        controller.check_step(top, self.dt, self.substeps)
        self.ctrl0 = np.asarray(robot.ctrl0, np.float64)
        self.ctrl_index = np.asarray(robot.ctrl_index, np.int32)
        self.forward = np.asarray(robot.forward_axis, np.float64)
        self.height0 = float(robot.qpos0[2])
        #: The torso-frame direction that points up at the keyframe: uprightness and falls
        #: are judged against the start's posture (a crawling NAO's torso is pitched 1.03 rad
        #: from vertical at rest), not against standing upright.
        self.up_local = up_local(robot.qpos0[3:7])
        self.perturbation = None if perturbation is None else perturb.Perturbation(*perturbation)
        from cpgjax.physics.options import PUSH_DURATION
        from cpgjax.physics.terrain import parse_terrain, terrain_model
        from cpgjax.rl.config import parse_pushes

        ground = parse_terrain(config.terrain)
        if not ground.is_flat:
            if model is not None:
                raise ValueError("CPGEnv takes a model= or a config.terrain, not both")
            model = terrain_model(robot, ground)
        model = robot.model if model is None else model
        self.base_model = model  # before a perturbation's incline
        push = None
        if self.perturbation is not None:
            self.perturbation.check()
            p = self.perturbation
            if p.incline != 0.0:
                if config.slopes > 0:
                    raise ValueError(
                        "an incline perturbation and training slopes exclude each other"
                    )
                model = perturb.inclined_model(model, p.incline, p.incline_heading, self.forward)
            push = perturb.episode_push(p, self.forward, robot.torso_body_id)
        self.model = model
        self.push = push
        #: Random pushes of training episodes (none in the evaluation episode).
        self.pushes = parse_pushes(config.pushes)
        self.push_duration = PUSH_DURATION
        self.left = perturb.horizontal_axes(self.forward)[1]
        key = jax.random.PRNGKey(int(config.variant_seed))
        self.variants = draw_variants(key, model, config, self.forward)
        if models is not None:
            if config.backend != "native" or self.variants is not None:
                raise ValueError("CPGEnv's models= are native variants without drawn ones")
            models = list(models)
        #: Physics variants besides the model (a state's ``variant`` 1..V picks one).
        self.n_variants = (
            len(models)
            if models is not None
            else (0 if self.variants is None else len(self.variants.gravity))
        )
        self._native = None
        if config.backend == "native":
            self._native = NativePhysics(
                robot,
                model,
                self.n_substeps,
                self.ctrl0,
                ep.DEFAULT_MAX_SPEED,
                contacts=contacts,
                nthread=config.nthread,
                pushable=push is not None or not self.pushes.is_none(),
                body=robot.torso_body_id,
                variants=self.variants,
                models=models,
            )
        else:
            self._setup_mjx(model, push)
        self._obs_size = int(self._obs(self.reset(jax.random.PRNGKey(0)).pipeline_state).shape[-1])

    # -- MJX ----------------------------------------------------------------------------------
    def _setup_mjx(self, model, push):
        from cpgjax.physics.engine import Engine, check_mjx_impl
        from cpgjax.physics.terrain import parse_terrain

        mjx = ep.import_mjx()
        impl = check_mjx_impl(self.config.mjx_impl) or "jax"
        data = self.robot.make_data(model)
        if impl == "warp":
            # the engine's sizing: the model's floor-contact bound, else C MuJoCo's own peak
            # in the gait's episodes with headroom (docs/design.md §5); its model carries the
            # graph mode and prints nothing per step
            sizing = Engine(self.robot, "mjx", mjx_impl="warp", model=model, seconds=4.0)
            self.mjx_model = sizing._put_model(mjx)
            worlds = max(1, int(self.config.warp_worlds))
            self.data0 = mjx.put_data(
                model,
                data,
                impl="warp",
                naconmax=sizing.warp_capacity() * worlds,
                njmax=sizing.warp_rows(),
            )
            sizing.close()
        else:
            self.mjx_model = mjx.put_model(model, impl=impl)
            self.data0 = mjx.put_data(model, data, impl=impl)
        self._bank = (
            None if self.variants is None else variant_fields(self.mjx_model, self.variants)
        )
        self.spec = ep.EpisodeSpec(
            ctrl_params=self.params,
            ctrl_state0=self.state0,
            n_basis=self.n_basis,
            dt=self.dt,
            substeps=self.substeps,
            n_substeps=self.n_substeps,
            n_steps=self.n_steps,
            ctrl0=self.ctrl0,
            ctrl_index=self.ctrl_index,
            spine_axis=None,
            forward_axis=self.forward,
            max_speed=ep.DEFAULT_MAX_SPEED,
            push=push,
        )
        self.sphere_feet = None
        if self.contacts:
            self.foot_of_geom, self.ground_geom = fbm.geom_maps(self.robot, model)
            if impl == "warp":
                if not parse_terrain(self.config.terrain).is_flat:
                    raise ValueError(
                        "contact observations on MuJoCo Warp assume flat ground; use "
                        "--no-contacts with --terrain rough, or --mjx-impl jax"
                    )
                self.sphere_feet = self._sphere_feet(model)

    def _sphere_feet(self, model):
        """MuJoCo Warp keeps its contacts in buffers shared by the worlds, not per world as
        MJX in JAX does: there a foot touches the (flat; an incline is tilted gravity) floor
        when its sphere's lowest point is within CONTACT_MARGIN of z = 0. ``(geoms, radii,
        foot of each)``."""
        import mujoco

        geoms = np.flatnonzero(self.foot_of_geom >= 0)
        if np.any(model.geom_type[geoms] != mujoco.mjtGeom.mjGEOM_SPHERE):
            raise ValueError(
                f"contact observations on MuJoCo Warp need sphere feet, and robot "
                f"{self.robot.name!r} has others; use --no-contacts or --mjx-impl jax"
            )
        return geoms, np.asarray(model.geom_size[geoms, 0]), self.foot_of_geom[geoms]

    def _mjx_contacts(self, d):
        if not self.contacts:
            return jnp.zeros((0,), jnp.float32)
        if self.sphere_feet is not None:
            # the flat floor at z = 0 (or tilted gravity): no contact observation on bumps
            geoms, radii, foot = self.sphere_feet
            low = d.geom_xpos[geoms, 2] - jnp.asarray(radii, d.geom_xpos.dtype)
            touch = (low <= CONTACT_MARGIN).astype(jnp.float32)
            onehot = jnp.asarray(np.eye(len(self.robot.feet))[foot], jnp.float32)
            return jnp.max(touch[:, None] * onehot, axis=0)
        c = fbm.foot_contacts(
            self.foot_of_geom, self.ground_geom, len(self.robot.feet), *fbm.mjx_contact_list(d)
        )
        return c.astype(jnp.float32)

    # -- brax Env -----------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return 2 * self.n_cells

    @property
    def backend(self) -> str:
        return self.config.backend

    def physics0(self):
        """The physics part of the start state (the keyframe)."""
        if self._native is not None:
            return self._native.initial()
        return self.data0

    def reset(self, rng) -> State:
        """A training episode's start: the keyframe with the CPG phase-locked, with the
        config's reset noise (none by default: the open-loop episode's start)."""
        noise = self.config.reset_noise
        if noise.is_none():
            return self._start(self.physics0(), self.state0, rng)
        k_phase, k_joints, k_heading = jax.random.split(rng, 3)
        c = self.state0.cpg
        shift = jax.random.uniform(k_phase, (), minval=-noise.phase, maxval=noise.phase)
        ctrl = self.state0._replace(cpg=c._replace(phase=c.phase + shift))
        qpos0 = jnp.asarray(self.robot.qpos0, jnp.float32)
        nj = qpos0.shape[0] - 7
        dq = jax.random.uniform(k_joints, (nj,), minval=-noise.joints, maxval=noise.joints)
        yaw = jax.random.uniform(k_heading, (), minval=-noise.heading, maxval=noise.heading)
        quat = turned(qpos0[3:7], yaw)
        qpos = jnp.concatenate([qpos0[:3], quat, qpos0[7:] + dq])
        return self._start(self._physics_at(qpos), ctrl, rng)

    def reset_nominal(self) -> State:
        """The keyframe with the CPG phase-locked (the open-loop episode's start)."""
        return self._start(self.physics0(), self.state0)

    def _physics_at(self, qpos):
        if self._native is not None:
            return self._native.start(qpos)
        mjx = ep.import_mjx()
        d = self.data0
        return mjx.forward(self.mjx_model, d.replace(qpos=qpos.astype(d.qpos.dtype)))

    @property
    def draws_episodes(self) -> bool:
        """Whether training episodes draw their own physics variant or pushes."""
        return self.n_variants > 0 or not self.pushes.is_none()

    def _start(self, physics, ctrl, rng=None) -> State:
        ps = {
            "physics": physics,
            "ctrl": ctrl,
            "weights": self.weights,  # in the state, so that a batch can vary them (vmap)
            "action": jnp.zeros((self.action_size,), jnp.float32),
            "t": jnp.zeros((), jnp.int32),
        }
        if self.n_variants:
            ps["variant"] = jnp.zeros((), jnp.int32)  # 0: the nominal model
        if not self.pushes.is_none():
            n = self.pushes.per_episode
            ps["push_times"] = jnp.full((n,), -1.0, jnp.float32)  # none before a draw
            ps["push_signs"] = jnp.zeros((n,), jnp.float32)
        zero = jnp.zeros(())
        metrics = {"progress": zero, "fall": zero}
        info = {}
        if self.draws_episodes:
            # the episodes' own key: brax's auto-reset restores the start state but keeps info
            key = jax.random.PRNGKey(0) if rng is None else jax.random.fold_in(rng, 1)
            info["episode_key"] = key
        return State(ps, self._obs(ps), zero, zero, metrics, info)

    def draw_episode(self, key) -> dict:
        """A training episode's own physics variant (1..V) and pushes (times uniform over the
        episode, sides even odds), as pipeline-state entries."""
        k_var, k_time, k_side = jax.random.split(key, 3)
        out = {}
        if self.n_variants:
            out["variant"] = jax.random.randint(k_var, (), 1, self.n_variants + 1, jnp.int32)
        if not self.pushes.is_none():
            n = self.pushes.per_episode
            last = max(self.n_steps * self.dt - self.push_duration, 0.0)
            out["push_times"] = jax.random.uniform(k_time, (n,), jnp.float32, 0.0, last)
            side = jax.random.bernoulli(k_side, 0.5, (n,))
            out["push_signs"] = jnp.where(side, 1.0, -1.0).astype(jnp.float32)
        return out

    def force(self, ps):
        """(3,) world force (N) on the torso over the control step ``ps["t"]``: the
        perturbation's push and the episode's pushes."""
        f = jnp.zeros((3,), jnp.float32)
        if self.push is not None:
            f = f + jnp.asarray(
                perturb.push_force(self.push, ps["t"].astype(jnp.float32), self.dt), jnp.float32
            )
        if "push_times" in ps:
            f = f + push_force(
                ps["push_times"],
                ps["push_signs"],
                self.pushes.impulse,
                self.push_duration,
                self.left,
                ps["t"],
                self.dt,
            )
        return f

    def qpos_qvel(self, physics):
        if self._native is not None:
            return physics["qpos"], physics["qvel"]
        return physics.qpos.astype(jnp.float32), physics.qvel.astype(jnp.float32)

    def act(self, physics):
        """The actuators' internal state (na,): a filtered actuator's output (empty if none)."""
        if self._native is not None:
            return physics["act"]
        return physics.act.astype(jnp.float32)

    @property
    def decision_seconds(self) -> float:
        """The time one decision lasts: ``decision_steps`` control steps (s)."""
        return self.decision_steps * self.dt

    @property
    def gait_period(self) -> float:
        """The unmodulated gait's cycle (s): half a cycle at the ascending frequency, half at
        the descending one (paper 2.1.1), the slowest cell's."""
        c = self.params.cpg
        asc, desc = np.asarray(c.ascending_freq, float), np.asarray(c.descending_freq, float)
        return float(np.max(0.5 / asc + 0.5 / desc))

    @property
    def actuation_lag(self) -> float:
        """From an action to the joints (s): the controller's lag (:data:`CONTROLLER_LAG`)
        plus the slowest first-order filter of the model's actuators (``dynprm[0]``)."""
        import mujoco

        m = self.model
        filt = np.isin(
            m.actuator_dyntype, [mujoco.mjtDyn.mjDYN_FILTER, mujoco.mjtDyn.mjDYN_FILTEREXACT]
        )
        tau = float(np.max(m.actuator_dynprm[filt, 0])) if filt.any() else 0.0
        return CONTROLLER_LAG + tau

    def contact(self, physics):
        if self._native is not None:
            return physics["contact"]
        return self._mjx_contacts(physics)

    def _obs(self, ps):
        qpos, qvel = self.qpos_qvel(ps["physics"])
        c = ps["ctrl"].cpg
        quat = qpos[3:7]
        # world vectors in the torso frame: rotate by the conjugate quaternion
        conj = quat * jnp.asarray([1.0, -1.0, -1.0, -1.0], quat.dtype)
        gravity = quat_rotate(conj, jnp.asarray([0.0, 0.0, -1.0], quat.dtype))
        parts = [
            jnp.cos(c.phase),
            jnp.sin(c.phase),
            c.amplitude,
            qpos[7:],
            qvel[6:],
            gravity,
            qvel[3:6],  # free joint: angular velocity, body frame
        ]
        if self.config.markov:
            # with these the state of the controller is observed whole: the action held
            # (which the action-rate term penalises changing), the DMPs' filter state and
            # the actuators' filter outputs, which lag the targets
            d = ps["ctrl"].dmp
            parts += [ps["action"], d.y, d.z, self.act(ps["physics"])]
        if self.contacts:
            parts.append(self.contact(ps["physics"]))
        obs = jnp.concatenate([jnp.asarray(p, jnp.float32).reshape(-1) for p in parts])
        return jnp.where(jnp.isfinite(obs), obs, 0.0)

    def controls(self, cstate, action, weights=None):
        """One controller step under ``action`` (clipped to [-1, 1]) with the DMP weights
        ``weights`` (L, N) (default the env's): ``(state, output, full ctrl row)``."""
        weights = self.weights if weights is None else weights
        a = jnp.clip(action, -1.0, 1.0)
        n = self.n_cells
        amp = 1.0 + self.config.amplitude_bound * a[:n]
        fre = 1.0 + self.config.frequency_bound * a[n:]
        cstate, out = modulated_step(self.params, cstate, weights, amp, fre, self.dt, self.substeps)
        ctrl0 = jnp.asarray(self.ctrl0, jnp.float32)
        return cstate, out, ctrl_from_targets(ctrl0, self.ctrl_index, out.targets)

    def physics_step(self, physics, ctrl, force, variant=None):
        """``(physics, diverged)`` after one control step under ``ctrl`` (nu,) with
        ``force`` (3,) on the torso (N, world frame) on physics variant ``variant`` (None
        or 0: the env's model)."""
        variant = jnp.zeros((), jnp.int32) if variant is None else variant
        if self._native is not None:
            bits, qpos, qvel, act, contact, div = self._native.step(
                physics["bits"], ctrl, force, variant
            )
            return {"bits": bits, "qpos": qpos, "qvel": qvel, "act": act, "contact": contact}, div
        d = physics
        if self.push is not None or not self.pushes.is_none():
            frc = jnp.zeros(d.xfrc_applied.shape, d.xfrc_applied.dtype)
            frc = frc.at[self.robot.torso_body_id, :3].set(force.astype(frc.dtype))
            d = d.replace(xfrc_applied=frc)
        m = self.mjx_model
        if self._bank is not None:
            m = m.tree_replace({k: v[variant] for k, v in self._bank.items()})
        d, _, div = ep.mjx_control_step(self.spec, m, d, ctrl)
        return d, div

    def control_step(self, ps, action):
        """One control step under ``action`` (clipped): ``(ps, progress (m), upright, fell)``;
        ``ps["action"]`` becomes the action held."""
        a = jnp.clip(action, -1.0, 1.0).astype(jnp.float32)
        cstate, _, ctrl = self.controls(ps["ctrl"], a, ps["weights"])
        qpos0, _ = self.qpos_qvel(ps["physics"])
        physics, diverged = self.physics_step(
            ps["physics"], ctrl, self.force(ps), ps.get("variant")
        )
        qpos, _ = self.qpos_qvel(physics)
        fwd = jnp.asarray(self.forward, jnp.float32)
        progress = jnp.dot(qpos[0:3] - qpos0[0:3], fwd)
        upright = quat_rotate(qpos[3:7], jnp.asarray(self.up_local, qpos.dtype))[2]
        fell = (
            diverged
            | (upright < math.cos(self.config.fall_tilt))
            | (qpos[2] < self.config.fall_height * self.height0)
            | ~jnp.isfinite(progress)
        )
        new = dict(ps, physics=physics, ctrl=cstate, action=a, t=ps["t"] + 1)
        return new, jnp.where(jnp.isfinite(progress), progress, 0.0), upright, fell

    def step(self, state: State, action) -> State:
        """One decision: ``action`` held for ``decision_steps`` control steps. The reward
        (m/s) is the decision's forward progress over its duration, less the shaping terms
        (module docstring); progress and shaping stop counting at a fall."""
        ps = state.pipeline_state
        info = state.info
        if self.draws_episodes:
            # a new episode (brax's auto-reset restored the start, t = 0) draws its own
            # physics variant and pushes from the episodes' key, which info keeps
            key, sub = jax.random.split(info["episode_key"])
            fresh = ps["t"] == 0
            draw = self.draw_episode(sub)
            ps = dict(ps, **{k: jnp.where(fresh, v, ps[k]) for k, v in draw.items()})
            info = dict(info, episode_key=jnp.where(fresh, key, info["episode_key"]))
        a = jnp.clip(action, -1.0, 1.0).astype(jnp.float32)
        rate = jnp.mean((a - ps["action"]) ** 2)

        def one(carry, _):
            ps, fell, progress, lean = carry
            ps, dx, upright, f = self.control_step(ps, a)
            alive = ~fell
            progress = progress + jnp.where(alive, dx, 0.0)
            lean = lean + jnp.where(alive, 1.0 - upright, 0.0)
            return (ps, fell | f, progress, lean), None

        zero = jnp.zeros((), jnp.float32)
        carry = (ps, jnp.zeros((), bool), zero, zero)
        if self.decision_steps == 1:
            (new, fell, progress, lean), _ = one(carry, None)
        else:
            (new, fell, progress, lean), _ = jax.lax.scan(
                one, carry, None, length=self.decision_steps
            )
        w = self.config.shaping
        tau = self.decision_seconds
        reward = progress / tau - w.tilt * lean / self.decision_steps - w.action_rate * rate
        reward = jnp.where(jnp.isfinite(reward), reward, 0.0) - (w.fall / tau) * fell
        metrics = {"progress": progress, "fall": fell.astype(jnp.float32)}
        return state.replace(
            pipeline_state=new,
            obs=self._obs(new),
            reward=reward,
            done=fell.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )

    def close(self):
        if self._native is not None:
            self._native.close()


def rollout(
    env: CPGEnv,
    policy,
    key,
    n_steps: int | None = None,
    *,
    record: bool = False,
    theta=None,
    start: dict | None = None,
):
    """One episode of ``n_steps`` control steps (default the env's) from the reset state
    under ``policy`` (``(obs, key) -> action``), which decides every ``decision_steps``
    control steps (the action held between), without termination: ``(distance, fell, qpos
    or None)``. ``distance`` is the torso's forward displacement at the end (m), as in
    ``cpgjax train``; ``fell`` whether a fall (or divergence) happened on the way; with
    ``record`` the qpos (T, nq) after each control step. ``theta`` (P,): other DMP weights
    than the env's. ``start``: entries of the start's pipeline state set (a ``variant``, the
    ``push_times`` and ``push_signs`` of pushes). Pure; vmap it over keys, policies, thetas
    or starts."""
    n = env.n_steps if n_steps is None else int(n_steps)
    state = env.reset_nominal()
    ps0 = state.pipeline_state
    if theta is not None:
        w = jnp.asarray(theta, jnp.float32).reshape(env.weights.shape)
        ps0 = dict(ps0, weights=w)
    if start:
        ps0 = dict(ps0, **start)
    k = env.decision_steps

    def body(carry, key):
        ps, fell = carry
        decide = ps["t"] % k == 0
        a = jnp.where(decide, jnp.clip(policy(env._obs(ps), key), -1.0, 1.0), ps["action"])
        ps, _, _, f = env.control_step(ps, a)
        qpos, _ = env.qpos_qvel(ps["physics"])
        return (ps, fell | f), (qpos if record else None)

    keys = jax.random.split(key, n)
    (final, fell), rec = jax.lax.scan(body, (ps0, jnp.zeros((), bool)), keys)
    qpos0, _ = env.qpos_qvel(ps0["physics"])
    qpos1, _ = env.qpos_qvel(final["physics"])
    dist = jnp.dot(qpos1[0:3] - qpos0[0:3], jnp.asarray(env.forward, jnp.float32))
    return dist, fell, rec


def zero_policy(env: CPGEnv):
    """The zero action: the open-loop controller (module docstring)."""
    return lambda obs, key: jnp.zeros((env.action_size,), jnp.float32)
