"""The runtime robot: a validated spec's compiled MuJoCo model, keyframe state and controller map.

The engine needs nothing robot-specific beyond a :class:`Robot`: the torso carries the free
joint and is the root body, so its pose is ``qpos[0:7]`` (:func:`torso_pose`); the controller's
targets (DMP joints first, then followers, in the order of :func:`controller.make_params`) are
scattered into the keyframe's ``ctrl`` at :attr:`Robot.ctrl_index`; every actuator not named
in the spec keeps its keyframe ctrl (held); the physics steps ``n_substeps`` =
round(control_dt / timestep) times per control step.

:func:`load_robot` builds one from ``robots/<name>/robot.toml``; the spec's reading and
checking are :mod:`cpgjax.physics.spec` (its names are re-exported here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np

from cpgjax.control import controller, dmp
from cpgjax.control.gaits import Gait
from cpgjax.physics import geometry
from cpgjax.physics.actuation import ctrl_from_targets
from cpgjax.physics.geometry import (  # noqa: F401  (re-exported for tools and tests)
    quat_rotate,
    spine_angle,
    tilt_angle,
    torso_pose,
)
from cpgjax.physics.spec import (  # noqa: F401  (re-exported: the spec's public names)
    REWARD_KINDS,
    ROBOTS_DIR,
    SPEC_FILE,
    TOUCHDOWN_MIN_AIR,
    Foot,
    list_robots,
    load_model,
    load_spec,
    obj_name,
    read_robot,
    resolve_spec,
)


@dataclass(frozen=True, eq=False)
class Robot:
    """A validated robot: its spec, compiled MuJoCo model, keyframe state and controller map.

    Arrays are read-only. ``ctrl_index[k]`` is the actuator id receiving controller target
    ``k`` (DMP joints first, then followers, the order of :func:`controller.make_params` and of
    ``ControllerOutput.targets``).
    """

    name: str
    spec: dict = field(repr=False)
    model: mujoco.MjModel = field(repr=False)
    keyframe_id: int
    qpos0: np.ndarray = field(repr=False)
    qvel0: np.ndarray = field(repr=False)
    ctrl0: np.ndarray = field(repr=False)
    act0: np.ndarray = field(repr=False)  # (na,) keyframe actuator activations (filters)
    ctrl_index: np.ndarray
    torso_body_id: int
    spine_axis: np.ndarray | None
    forward_axis: np.ndarray
    control_dt: float
    n_substeps: int
    episode_seconds: float
    gait: Gait = field(repr=False)
    ascending_freq: float
    descending_freq: float
    reward_kind: str
    target_spine_angle: float | None
    learned_rows: tuple[str, ...]
    joint_names: tuple[str, ...]
    # The controller map in the order of controller.make_params (0-based cells, row indices).
    joint_cell: tuple[int, ...] = field(repr=False)
    weight_row: tuple[int, ...] = field(repr=False)
    offset: tuple[float, ...] = field(repr=False)
    scale: tuple[float, ...] = field(repr=False)
    joint_phase: tuple[float, ...] = field(repr=False)  # rad, each joint's lead over its cell
    follower_names: tuple[str, ...] = field(repr=False)  # follower actuator names
    follower_leader: tuple[int, ...] = field(repr=False)
    follower_gain: tuple[float, ...] = field(repr=False)
    follower_offset: tuple[float, ...] = field(repr=False)
    spec_path: Path | None = field(default=None, repr=False)
    mjcf_path: Path | None = field(default=None, repr=False)
    feet: tuple = field(default=(), repr=False)  # tuple[Foot, ...], the spec's [[feet]]
    touchdown_min_air: float = field(default=TOUCHDOWN_MIN_AIR, repr=False)  # s
    contacts: str = "model"  # "floor": only robot-world contacts (cpgjax.physics.contacts)
    contact_info: dict | None = field(default=None, repr=False)  # what "floor" removed
    settled: bool = False  # the start state is the spec's [start] (a settled pose)

    # -- derived sizes --------------------------------------------------------------------
    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def controller_substeps(self) -> int:
        """RK4 substeps per control step (:func:`controller.substeps_for`)."""
        return controller.substeps_for(self.control_dt)

    @property
    def n_targets(self) -> int:
        """J + F: controller targets per control step."""
        return len(self.ctrl_index)

    @property
    def target_names(self) -> tuple[str, ...]:
        """Actuator names of the controller targets, in ``ctrl_index`` order."""
        return tuple(obj_name(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in self.ctrl_index)

    def n_params(self, n_basis: int = dmp.N_BASIS) -> int:
        """Policy size P = learned rows x basis functions (crawl: 4 x 50 = 200)."""
        return len(self.learned_rows) * int(n_basis)

    def n_steps(self, seconds: float | None = None) -> int:
        """Control steps in an episode of ``seconds`` (default: the spec's episode_seconds)."""
        s = self.episode_seconds if seconds is None else float(seconds)
        if not (s > 0 and math.isfinite(s)):
            raise ValueError(f"episode length must be a positive number of seconds, got {s}")
        return max(1, int(round(s / self.control_dt)))

    def initial_phases(self) -> np.ndarray:
        """The gait's locked phases (rad, cell 1 = 0): the CPG starts already phase-locked."""
        return np.asarray(self.gait.target_phases(), np.float64)

    def controller_params(
        self,
        amp_mode: str = "unit",
        n_basis: int = dmp.N_BASIS,
        ascending_freq: float | None = None,
        descending_freq: float | None = None,
        dtype=jnp.float32,
    ) -> controller.ControllerParams:
        """Controller parameters for this robot (:func:`controller.make_params`); the
        frequencies default to the spec's ``[gait]`` values."""
        asc = self.ascending_freq if ascending_freq is None else float(ascending_freq)
        if descending_freq is not None:
            desc = float(descending_freq)
        elif ascending_freq is not None:
            desc = asc
        else:
            desc = self.descending_freq
        return controller.make_params(
            self.gait,
            self.joint_cell,
            self.weight_row,
            self.offset,
            self.scale,
            joint_phase=self.joint_phase,
            follower_leader=self.follower_leader,
            follower_gain=self.follower_gain,
            follower_offset=self.follower_offset,
            ascending_freq=asc,
            descending_freq=desc,
            n_basis=n_basis,
            amp_mode=amp_mode,
            dtype=dtype,
        )

    def controller_init(self, params: controller.ControllerParams) -> controller.ControllerState:
        """Controller start state: CPG at :meth:`initial_phases`, DMPs at rest (y = 0)."""
        return controller.init_state(params, self.initial_phases())

    def make_data(self, model: mujoco.MjModel | None = None) -> mujoco.MjData:
        """A fresh ``MjData`` of ``model`` (default: the robot's; else one of the same
        structure, e.g. a perturbed copy) reset to the robot's keyframe (qpos, qvel, act,
        ctrl) with derived quantities. Resetting qpos/qvel/ctrl alone leaves ``act`` at 0,
        which is wrong for actuators with dynamics (the GhostDog's filtered hip servos): use
        this or set ``data.act[:] = robot.act0`` too."""
        model = self.model if model is None else model
        data = mujoco.MjData(model)
        if self.keyframe_id < model.nkey:
            mujoco.mj_resetDataKeyframe(model, data, self.keyframe_id)
        data.qpos[:] = self.qpos0  # the robot's keyframe, whatever ``model``'s says
        data.qvel[:] = self.qvel0
        data.act[:] = self.act0
        data.ctrl[:] = self.ctrl0
        mujoco.mj_forward(model, data)
        return data

    def ctrl_from_targets(self, targets):
        """Full ctrl (..., nu) from controller targets (..., J + F): the keyframe ctrl with the
        targets scattered in at ``ctrl_index`` (numpy or jax;
        :func:`cpgjax.physics.actuation.ctrl_from_targets`)."""
        return ctrl_from_targets(self.ctrl0, self.ctrl_index, targets)

    def torso_height(self, qpos):
        return torso_pose(qpos)[0][..., 2]

    def forward_distance(self, qpos_start, qpos_end):
        """Torso displacement along ``forward_axis`` (m) between two states (the paper's D)."""
        return geometry.forward_distance(
            torso_pose(qpos_start)[0], torso_pose(qpos_end)[0], self.forward_axis
        )

    def spine_angle(self, qpos):
        """Spine-line angle (rad) of states ``qpos`` (..., nq); needs ``spine_axis``."""
        if self.spine_axis is None:
            raise ValueError(f"robot {self.name!r} has no spine_axis in its spec")
        return spine_angle(torso_pose(qpos)[1], self.spine_axis)

    list_robots = staticmethod(list_robots)


def load_robot(name_or_path: str | Path) -> Robot:
    """Load and validate a robot by bundled name (``"nao"``, ``"ghostdog"``) or spec path
    (:func:`cpgjax.physics.spec.read_robot`; the first problem raises a one-line
    ValueError)."""
    return Robot(**read_robot(name_or_path))
