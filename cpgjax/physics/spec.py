"""Robot specs on disk: find, parse and check ``robots/<name>/robot.toml`` and its MJCF file.

The spec format (field reference: ``robots/README.md``): which MJCF joints the controller of
:mod:`cpgjax.control.controller` drives, through which position actuators (or torque motors
with the ``kp``, ``kd`` of a PD law, made servos of that law on the loaded model), clocked by which
CPG cell of which gait, with which learned-weight row, offset and scale; which joints follow
another joint's DMP output (paper section 3.1: the NAO's elbows follow the shoulder pitch);
the posture keyframe an episode starts from; the torso body whose pose the rewards read
(paper section 3: the forward distance D and the spine-line angle); the reward kind; the feet
of contact feedback. :func:`read_robot` reads the sections in order and returns the fields of
the runtime :class:`cpgjax.physics.robot.Robot`; :func:`cpgjax.physics.robot.load_robot`
builds it.

Every problem with a spec is a ``ValueError`` (``FileNotFoundError`` for a missing file) whose
first line names the file, the field and what exists, so that ``cpgjax`` can print it as one
line.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from cpgjax.control import controller
from cpgjax.control.gaits import GAITS, Gait, get_gait
from cpgjax.physics.actuation import is_motor, motor_to_pd
from cpgjax.physics.bundled import (  # noqa: F401 (re-exported)
    ROBOTS_DIR,
    SPEC_FILE,
    list_robots,
    resolve_spec,
)

REWARD_KINDS = ("crawl", "gallop")

_TOP_KEYS = {
    "name",
    "description",
    "mjcf",
    "keyframe",
    "torso_body",
    "spine_axis",
    "forward_axis",
    "control_dt",
    "episode_seconds",
    "gait",
    "reward",
    "joints",
    "followers",
    "feet",
    "touchdown_min_air",
    "contacts",
    "start",
    "learner",
}
_GAIT_KEYS = {"name", "ascending_freq", "descending_freq"}
_REWARD_KEYS = {"kind", "target_spine_angle"}
_JOINT_KEYS = {"joint", "actuator", "cell", "weights", "offset", "scale", "phase", "kp", "kd"}
_START_KEYS = {"qpos", "act", "from_keyframe", "seconds"}
#: ``[learner]``: this robot's defaults for the learners' settings, used where the command
#: line leaves them unset (``robot fit`` writes ``sigma``, see docs/design.md).
LEARNER_DEFAULT_KEYS = ("sigma",)
#: ``contacts``: "model" keeps the MJCF's collision filter as written; "floor" keeps only the
#: robot's contacts with the world (:func:`cpgjax.physics.contacts.floor_only`), so that MJX
#: never allocates robot-robot pairs.
CONTACT_MODES = ("model", "floor")
_FOLLOWER_KEYS = {"actuator", "leader", "gain", "offset"}
_FOOT_KEYS = {"geom", "body", "cells", "phase_reset"}
#: Default of ``touchdown_min_air`` (s): a foot must have been off the ground this long for its
#: next contact to count as a touchdown (shorter gaps are bounces or a dragging foot).
TOUCHDOWN_MIN_AIR = 0.1


def _readonly(a, dtype=None) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


class Foot(NamedTuple):
    """A foot of the spec's ``[[feet]]`` (contact feedback, :mod:`cpgjax.physics.feedback`)."""

    name: str  # the geom or body name the spec gives
    geoms: tuple[int, ...]  # ids of the collidable geoms whose ground contact is this foot's
    cells: tuple[int, ...]  # 0-based CPG cells a touchdown shifts; cells[0] is the reference
    phase_reset: float | None  # rad, the reference cell's set phase; None = measured


def obj_name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    """The MJCF name of object ``i``, or ``#i`` (its index) where the model leaves it unnamed:
    the one form robot.toml, messages and listings use for a part, read back by
    :func:`obj_id`."""
    return mujoco.mj_id2name(model, obj, int(i)) or f"#{int(i)}"


def _count(model: mujoco.MjModel, obj: mujoco.mjtObj) -> int:
    O = mujoco.mjtObj
    counts = {
        O.mjOBJ_BODY: model.nbody,
        O.mjOBJ_JOINT: model.njnt,
        O.mjOBJ_GEOM: model.ngeom,
        O.mjOBJ_ACTUATOR: model.nu,
        O.mjOBJ_KEY: model.nkey,
        O.mjOBJ_CAMERA: model.ncam,
    }
    return int(counts[obj])


def obj_id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    """The id of the object called ``name``: its MJCF name, or ``#i`` for the unnamed object
    of index ``i`` (as :func:`obj_name` writes it); -1 if there is none."""
    i = mujoco.mj_name2id(model, obj, name)
    if i >= 0:
        return int(i)
    match = re.fullmatch(r"#(\d+)", name)
    if match and int(match[1]) < _count(model, obj):
        k = int(match[1])
        if not mujoco.mj_id2name(model, obj, k):
            return k
    return -1


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    return [obj_name(model, obj, i) for i in range(count)]


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


class _Checker:
    """Field readers that raise ValueError naming the spec file and the field."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, msg: str):
        raise ValueError(f"{self.path}: {msg}")

    def unknown_keys(self, table: dict, allowed: set[str], where: str):
        extra = sorted(set(table) - allowed)
        if extra:
            self.fail(
                f"unknown field(s) {', '.join(extra)} in {where}; "
                f"allowed: {', '.join(sorted(allowed))}"
            )

    def get(self, table: dict, key: str, kind, where: str, default: Any = ...):
        if key not in table:
            if default is ...:
                self.fail(f"{where} is missing the required field {key!r}")
            return default
        value = table[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                self.fail(f"{where}.{key} must be a number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                self.fail(f"{where}.{key} must be finite, got {value!r}")
            return value
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(f"{where}.{key} must be an integer, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str) or not value:
                self.fail(f"{where}.{key} must be a non-empty string, got {value!r}")
            return value
        if kind == "vec3":
            ok = (
                isinstance(value, list)
                and len(value) == 3
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            )
            if not ok:
                self.fail(f"{where}.{key} must be a list of 3 numbers, got {value!r}")
            v = np.asarray(value, np.float64)
            n = float(np.linalg.norm(v))
            if not (n > 0 and math.isfinite(n)):
                self.fail(f"{where}.{key} must be a non-zero finite vector, got {value!r}")
            return v / n
        if kind is dict:
            if not isinstance(value, dict):
                self.fail(f"{where}.{key} must be a table [{key}], got {value!r}")
            return value
        if kind is list:
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                self.fail(f"{key} must be an array of tables [[{key}]], got {value!r}")
            return value
        raise AssertionError(kind)


def load_spec(path: Path) -> dict:
    """Parse a robot.toml; malformed TOML raises ValueError naming the file and line."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: malformed TOML: {_one_line(exc)}") from None


def load_model(mjcf: Path, spec_path: Path | None = None) -> mujoco.MjModel:
    """Compile an MJCF file; MuJoCo's error message becomes a one-line ValueError."""
    where = f"{spec_path}: " if spec_path else ""
    if not mjcf.is_file():
        raise FileNotFoundError(f"{where}MJCF file {mjcf} does not exist")
    try:
        return mujoco.MjModel.from_xml_path(str(mjcf))
    except ValueError as exc:
        raise ValueError(f"{where}MuJoCo cannot load {mjcf}: {_one_line(exc)}") from None


class _Timing(NamedTuple):
    control_dt: float
    n_substeps: int
    episode_seconds: float


class _GaitSpec(NamedTuple):
    gait: Gait
    asc: float
    desc: float


class _RewardSpec(NamedTuple):
    kind: str
    target_spine: float | None


class _Joints(NamedTuple):
    """The [[joints]] map in spec order (0-based cells, learned-row indices, -1 = none)."""

    names: list[str]
    act: list[int]
    cell: list[int]
    row: list[int]
    offset: list[float]
    scale: list[float]
    phase: list[float]  # rad, each joint's phase lead over its cell
    rows: list[str]  # learned-row names in order of first use
    used_act: dict[int, str]  # actuator id -> the entry using it
    pd: dict[int, tuple[float, float]]  # motor actuator id -> (kp, kd) of its PD law


class _Followers(NamedTuple):
    names: list[str]
    act: list[int]
    leader: list[int]
    gain: list[float]
    offset: list[float]


def _parse_keyframe(ck: _Checker, spec: dict, m: mujoco.MjModel, mjcf: Path) -> int:
    key_name = ck.get(spec, "keyframe", str, "robot")
    key_id = obj_id(m, mujoco.mjtObj.mjOBJ_KEY, key_name)
    if key_id < 0:
        ck.fail(
            f"keyframe {key_name!r} is not in {mjcf.name}; keyframes: "
            f"{', '.join(_names(m, mujoco.mjtObj.mjOBJ_KEY, m.nkey)) or 'none'}"
        )
    return int(key_id)


def _parse_torso(ck: _Checker, spec: dict, m: mujoco.MjModel, mjcf: Path) -> int:
    """The torso: the free-joint root body, qpos[0:7]."""
    torso_name = ck.get(spec, "torso_body", str, "robot")
    torso_id = obj_id(m, mujoco.mjtObj.mjOBJ_BODY, torso_name)
    if torso_id < 0:
        ck.fail(
            f"torso_body {torso_name!r} is not a body of {mjcf.name}; bodies: "
            f"{', '.join(_names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)[1:])}"
        )
    free = [j for j in range(m.njnt) if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)]
    jadr = int(m.body_jntadr[torso_id])
    is_root = (
        m.body_parentid[torso_id] == 0
        and m.body_jntnum[torso_id] == 1
        and jadr >= 0
        and int(m.jnt_type[jadr]) == int(mujoco.mjtJoint.mjJNT_FREE)
        and m.jnt_qposadr[jadr] == 0
        and len(free) == 1
    )
    if not is_root:
        free_bodies = [obj_name(m, mujoco.mjtObj.mjOBJ_BODY, m.jnt_bodyid[j]) for j in free]
        ck.fail(
            f"torso_body {torso_name!r} is not the free-joint root body (it must be a child of "
            f"the world whose only joint is the model's single freejoint, first in qpos); "
            f"bodies with a free joint: {', '.join(map(str, free_bodies)) or 'none'}"
        )
    return int(torso_id)


def _parse_timing(ck: _Checker, spec: dict, m: mujoco.MjModel) -> _Timing:
    control_dt = ck.get(spec, "control_dt", float, "robot")
    ts = float(m.opt.timestep)
    if control_dt <= 0:
        ck.fail(f"control_dt must be positive, got {control_dt}")
    n_sub = int(round(control_dt / ts))
    if n_sub < 1 or abs(n_sub * ts - control_dt) > 1e-9 * max(1.0, control_dt):
        ck.fail(
            f"control_dt {control_dt:g} s is not a whole multiple of the MJCF timestep {ts:g} s "
            f"(nearest multiples: {max(1, n_sub) * ts:g}, {(max(1, n_sub) + 1) * ts:g})"
        )
    episode_seconds = ck.get(spec, "episode_seconds", float, "robot", 10.0)
    if episode_seconds <= 0:
        ck.fail(f"episode_seconds must be positive, got {episode_seconds}")
    return _Timing(float(control_dt), n_sub, float(episode_seconds))


def _parse_gait(ck: _Checker, spec: dict) -> _GaitSpec:
    gt = ck.get(spec, "gait", dict, "robot")
    ck.unknown_keys(gt, _GAIT_KEYS, "[gait]")
    gait_name = ck.get(gt, "name", str, "[gait]")
    if gait_name not in GAITS:
        ck.fail(f"[gait] name {gait_name!r} is not a known gait; gaits: {', '.join(sorted(GAITS))}")
    gait = get_gait(gait_name)
    asc = ck.get(gt, "ascending_freq", float, "[gait]", 1.0)
    desc = ck.get(gt, "descending_freq", float, "[gait]", asc)
    if asc <= 0 or desc <= 0:
        ck.fail(f"[gait] frequencies must be positive (Hz), got {asc} and {desc}")
    return _GaitSpec(gait, float(asc), float(desc))


def _parse_reward(ck: _Checker, spec: dict, spine_axis) -> _RewardSpec:
    rw = ck.get(spec, "reward", dict, "robot")
    ck.unknown_keys(rw, _REWARD_KEYS, "[reward]")
    kind = ck.get(rw, "kind", str, "[reward]")
    if kind not in REWARD_KINDS:
        ck.fail(f"[reward] kind {kind!r} is not known; kinds: {', '.join(REWARD_KINDS)}")
    target_spine = None
    if kind == "crawl":
        target_spine = ck.get(rw, "target_spine_angle", float, "[reward]")
        if spine_axis is None:
            ck.fail("[reward] kind 'crawl' needs spine_axis (torso-local hips -> shoulders)")
        if not 0.0 <= target_spine <= math.pi:
            ck.fail(f"[reward] target_spine_angle must be in [0, pi] rad, got {target_spine}")
    elif "target_spine_angle" in rw:
        target_spine = ck.get(rw, "target_spine_angle", float, "[reward]")
    return _RewardSpec(kind, target_spine)


def _parse_actuator(ck: _Checker, m: mujoco.MjModel, mjcf: Path, entry: dict, where: str) -> int:
    a = ck.get(entry, "actuator", str, where)
    aid = obj_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    if aid < 0:
        act_names = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)
        ck.fail(
            f"{where} actuator {a!r} is not in {mjcf.name}; actuators: "
            f"{', '.join(act_names) or 'none'}"
        )
    return aid


def _parse_joints(ck: _Checker, spec: dict, m: mujoco.MjModel, mjcf: Path, gait: Gait) -> _Joints:
    joint_names = _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    hinge_like = [joint_names[j] for j in range(m.njnt) if int(m.jnt_type[j]) in one_dof]
    act_names = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)

    joints = ck.get(spec, "joints", list, "robot")
    if not joints:
        ck.fail("[[joints]] is empty; a controller needs at least one joint")
    out = _Joints([], [], [], [], [], [], [], [], {}, {})
    for k, entry in enumerate(joints):
        where = f"[[joints]] #{k + 1}"
        ck.unknown_keys(entry, _JOINT_KEYS, where)
        jn = ck.get(entry, "joint", str, where)
        jid = obj_id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
        if jid < 0 or jn not in hinge_like:
            ck.fail(
                f"{where} joint {jn!r} is not a hinge/slide joint of {mjcf.name}; joints: "
                f"{', '.join(hinge_like)}"
            )
        if jn in out.names:
            ck.fail(f"{where} joint {jn!r} is listed twice in [[joints]]")
        where = f"[[joints]] {jn!r}"
        aid = _parse_actuator(ck, m, mjcf, entry, where)
        on_joint = int(m.actuator_trntype[aid]) == int(mujoco.mjtTrn.mjTRN_JOINT)
        if not on_joint or m.actuator_trnid[aid, 0] != jid:
            driven = joint_names[m.actuator_trnid[aid, 0]] if on_joint else "no joint"
            ck.fail(f"{where} actuator {act_names[aid]!r} drives {driven!r}, not {jn!r}")
        if aid in out.used_act:
            ck.fail(f"{where} actuator {act_names[aid]!r} is already used by {out.used_act[aid]}")
        out.used_act[aid] = where
        cell = ck.get(entry, "cell", int, where)
        if not 1 <= cell <= gait.n_cells:
            ck.fail(
                f"{where} cell {cell} is out of range: gait {gait.name!r} has cells "
                f"1..{gait.n_cells}"
            )
        row = ck.get(entry, "weights", str, where, None)
        if row is not None and row not in out.rows:
            out.rows.append(row)
        offset = ck.get(entry, "offset", float, where)
        scale = ck.get(entry, "scale", float, where)
        phase = ck.get(entry, "phase", float, where, 0.0)
        if _parse_pd(ck, m, entry, aid, act_names[aid], where, out.pd):
            if m.jnt_limited[jid]:
                lo, hi = m.jnt_range[jid]
                if not lo - 1e-9 <= offset <= hi + 1e-9:
                    ck.fail(
                        f"{where} offset {offset:g} is outside joint {jn!r}'s range "
                        f"[{lo:.4g}, {hi:.4g}]"
                    )
        elif m.actuator_ctrllimited[aid]:
            lo, hi = m.actuator_ctrlrange[aid]
            if not lo - 1e-9 <= offset <= hi + 1e-9:
                ck.fail(
                    f"{where} offset {offset:g} is outside actuator {act_names[aid]!r} ctrlrange "
                    f"[{lo:.4g}, {hi:.4g}]"
                )
        out.names.append(jn)
        out.act.append(aid)
        out.cell.append(cell - 1)
        out.row.append(-1 if row is None else out.rows.index(row))
        out.offset.append(offset)
        out.scale.append(scale)
        out.phase.append(phase)
    return out


def _parse_pd(ck: _Checker, m, entry: dict, aid: int, act: str, where: str, pd: dict) -> bool:
    """``kp`` and ``kd`` of a joint driven by a torque motor (its PD law,
    :func:`cpgjax.physics.actuation.motor_to_pd`), recorded in ``pd``; False for a position
    servo, which takes neither."""
    motor = is_motor(m, aid)
    if not motor:
        if "kp" in entry or "kd" in entry:
            ck.fail(
                f"{where} kp and kd apply to a torque motor; actuator {act!r} is not one (a "
                "position servo's gains are the MJCF's): remove kp and kd"
            )
        return False
    if "kp" not in entry:
        ck.fail(
            f"{where} actuator {act!r} is a torque motor: give kp (N m/rad) and kd (N m s/rad) "
            "so that cpgjax drives it through a PD law (cpgjax robot new infers them)"
        )
    kp = ck.get(entry, "kp", float, where)
    kd = ck.get(entry, "kd", float, where, 0.0)
    if not kp > 0 or kd < 0:
        ck.fail(f"{where} needs kp > 0 and kd >= 0, got kp {kp:g}, kd {kd:g}")
    pd[aid] = (kp, kd)
    return True


def _parse_followers(
    ck: _Checker, spec: dict, m: mujoco.MjModel, mjcf: Path, joints: _Joints
) -> _Followers:
    """[[followers]]; marks their actuators used in ``joints.used_act``."""
    act_names = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)
    used_act = joints.used_act
    followers = ck.get(spec, "followers", list, "robot", [])
    out = _Followers([], [], [], [], [])
    for k, entry in enumerate(followers):
        where = f"[[followers]] #{k + 1}"
        ck.unknown_keys(entry, _FOLLOWER_KEYS, where)
        aid = _parse_actuator(ck, m, mjcf, entry, where)
        where = f"[[followers]] {act_names[aid]!r}"
        if is_motor(m, aid):
            ck.fail(
                f"{where}: actuator {act_names[aid]!r} is a torque motor; a follower needs a "
                "position servo (or make the joint a [[joints]] entry with kp and kd)"
            )
        if aid in used_act:
            ck.fail(f"{where}: actuator {act_names[aid]!r} is already used by {used_act[aid]}")
        used_act[aid] = where
        leader = ck.get(entry, "leader", str, where)
        if leader not in joints.names:
            ck.fail(
                f"{where} leader {leader!r} is not a joint of [[joints]]; "
                f"joints: {', '.join(joints.names)}"
            )
        offset = ck.get(entry, "offset", float, where)
        if m.actuator_ctrllimited[aid]:
            lo, hi = m.actuator_ctrlrange[aid]
            if not lo - 1e-9 <= offset <= hi + 1e-9:
                ck.fail(
                    f"{where} offset {offset:g} is outside the actuator's ctrlrange "
                    f"[{lo:.4g}, {hi:.4g}]"
                )
        out.names.append(act_names[aid])
        out.act.append(aid)
        out.leader.append(joints.names.index(leader))
        out.gain.append(ck.get(entry, "gain", float, where))
        out.offset.append(offset)
    return out


def _parse_feet(ck: _Checker, spec: dict, m: mujoco.MjModel, mjcf: Path, gait: Gait):
    """[[feet]] (optional): the geoms whose floor contact is each leg's touchdown, the CPG
    cells the leg's touchdown resets, and ``touchdown_min_air``; ``((), min_air)`` without."""
    min_air = ck.get(spec, "touchdown_min_air", float, "robot", TOUCHDOWN_MIN_AIR)
    if min_air <= 0:
        ck.fail(f"touchdown_min_air must be positive (s), got {min_air}")
    entries = ck.get(spec, "feet", list, "robot", [])
    geom_names = _names(m, mujoco.mjtObj.mjOBJ_GEOM, m.ngeom)
    collides = [bool(m.geom_contype[g] or m.geom_conaffinity[g]) for g in range(m.ngeom)]
    feet: list[Foot] = []
    used_geom: dict[int, str] = {}
    used_cell: dict[int, str] = {}
    for k, entry in enumerate(entries):
        where = f"[[feet]] #{k + 1}"
        ck.unknown_keys(entry, _FOOT_KEYS, where)
        if ("geom" in entry) == ("body" in entry):
            ck.fail(f"{where} needs exactly one of 'geom' or 'body' (the foot's MJCF name)")
        if "geom" in entry:
            name = ck.get(entry, "geom", str, where)
            gid = obj_id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid < 0:
                named = [n for n in geom_names if not n.startswith("#")]
                ck.fail(f"{where} geom {name!r} is not in {mjcf.name}; geoms: {', '.join(named)}")
            geoms = (int(gid),) if collides[gid] else ()
        else:
            name = ck.get(entry, "body", str, where)
            bid = obj_id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid <= 0:
                ck.fail(
                    f"{where} body {name!r} is not a body of {mjcf.name}; bodies: "
                    f"{', '.join(_names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)[1:])}"
                )
            geoms = tuple(g for g in range(m.ngeom) if m.geom_bodyid[g] == bid and collides[g])
        where = f"[[feet]] {name!r}"
        if not geoms:
            ck.fail(
                f"{where} has no collidable geom (contype and conaffinity are 0): it can "
                "never touch down"
            )
        for g in geoms:
            if g in used_geom:
                ck.fail(f"{where}: geom {geom_names[g]!r} is already a geom of {used_geom[g]}")
            used_geom[g] = where
        cells = entry.get("cells")
        ok = (
            isinstance(cells, list)
            and cells
            and all(isinstance(c, int) and not isinstance(c, bool) for c in cells)
        )
        if not ok:
            ck.fail(f"{where} cells must be a non-empty list of 1-based CPG cells, got {cells!r}")
        for c in cells:
            if not 1 <= c <= gait.n_cells:
                ck.fail(
                    f"{where} cell {c} is out of range: gait {gait.name!r} has cells "
                    f"1..{gait.n_cells}"
                )
            if c in used_cell:
                ck.fail(f"{where}: cell {c} is already reset by {used_cell[c]}")
            used_cell[c] = where
        phase_reset = ck.get(entry, "phase_reset", float, where, None)
        feet.append(Foot(name, geoms, tuple(c - 1 for c in cells), phase_reset))
    return tuple(feet), float(min_air)


def _parse_contacts(ck: _Checker, spec: dict) -> str:
    mode = ck.get(spec, "contacts", str, "robot", "model")
    if mode not in CONTACT_MODES:
        ck.fail(
            f'contacts {mode!r} is not known; use "floor" (only the robot\'s contacts with '
            'the world) or "model" (the MJCF\'s collision filter as written)'
        )
    return mode


class _Start(NamedTuple):
    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray


def _parse_start(ck: _Checker, spec: dict, m: mujoco.MjModel, key_id: int) -> _Start:
    """The episode's start state: the keyframe's, or ``[start]`` (the pose the robot settled
    into from it under the held offsets, as ``cpgjax robot fit`` writes it) with zero
    velocity."""
    keyframe = _Start(m.key_qpos[key_id], m.key_qvel[key_id], m.key_act[key_id])
    if "start" not in spec:
        return keyframe
    st = ck.get(spec, "start", dict, "robot")
    ck.unknown_keys(st, _START_KEYS, "[start]")
    out = []
    for key, n, default in (("qpos", m.nq, None), ("act", m.na, keyframe.act)):
        value = st.get(key)
        if value is None:
            if default is None:
                ck.fail("[start] is missing the required field 'qpos' (nq numbers)")
            out.append(np.asarray(default, np.float64))
            continue
        ok = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
        arr = np.asarray(value, np.float64) if ok else None
        if arr is None or arr.shape != (n,) or not np.isfinite(arr).all():
            ck.fail(
                f"[start] {key} must be a list of {n} finite numbers (the model's n{key[0]}"
                f"{'q' if key == 'qpos' else 'a'}), got {value!r:.60}"
            )
        out.append(arr)
    qpos, act = out
    if not float(np.linalg.norm(qpos[3:7])) > 0.5:
        ck.fail(f"[start] qpos[3:7] must be the torso's unit quaternion, got {qpos[3:7].tolist()}")
    return _Start(normalised_start(qpos), np.zeros(m.nv), act)


def normalised_start(qpos) -> np.ndarray:
    """A start ``qpos`` with the torso's quaternion made unit length (as ``[start]`` is read)."""
    qpos = np.array(qpos, np.float64)
    qpos[3:7] = qpos[3:7] / np.linalg.norm(qpos[3:7])
    return qpos


def _check_controller_map(ck: _Checker, g: _GaitSpec, j: _Joints, f: _Followers) -> None:
    """Every entry is validated; let the controller validate the assembled map once too."""
    try:
        controller.make_params(
            g.gait,
            j.cell,
            j.row,
            j.offset,
            j.scale,
            joint_phase=j.phase,
            follower_leader=f.leader,
            follower_gain=f.gain,
            follower_offset=f.offset,
            ascending_freq=g.asc,
            descending_freq=g.desc,
        )
    except ValueError as exc:
        ck.fail(f"invalid controller map: {exc}")


def _parse_learner(ck: _Checker, spec: dict) -> dict:
    """``[learner]``: the robot's learner defaults (each a positive number)."""
    table = spec.get("learner", {})
    if not isinstance(table, dict):
        ck.fail("learner must be a table ([learner] with sigma = ...)")
    ck.unknown_keys(table, set(LEARNER_DEFAULT_KEYS), "[learner]")
    out = {}
    for key in LEARNER_DEFAULT_KEYS:
        value = ck.get(table, key, float, "[learner]", None)
        if value is not None and value <= 0:
            ck.fail(f"[learner].{key} must be positive, got {value}")
        if value is not None:
            out[key] = value
    return out


def read_robot(name_or_path: str | Path) -> dict:
    """Read and validate a robot spec by bundled name (``"nao"``, ``"ghostdog"``) or spec
    path: the keyword arguments of :class:`cpgjax.physics.robot.Robot` (its compiled model,
    keyframe state and controller map).

    The spec's sections are read in order (top level, model, keyframe, torso, axes, timing,
    [gait], [reward], [[joints]], [[followers]], the assembled controller map, [[feet]]); the
    first problem raises."""
    path = resolve_spec(name_or_path).resolve()
    spec = load_spec(path)
    ck = _Checker(path)
    ck.unknown_keys(spec, _TOP_KEYS, "the top level")

    name = ck.get(spec, "name", str, "robot")
    mjcf = path.parent / ck.get(spec, "mjcf", str, "robot")
    contacts = _parse_contacts(ck, spec)
    model = m = load_model(mjcf, path)
    key_id = _parse_keyframe(ck, spec, m, mjcf)
    torso_id = _parse_torso(ck, spec, m, mjcf)
    contact_info = None
    if contacts == "floor":
        from cpgjax.physics.contacts import floor_only

        model, contact_info = floor_only(m, torso_id, mjcf)
        m = model
    start = _parse_start(ck, spec, m, key_id)
    spine_axis = ck.get(spec, "spine_axis", "vec3", "robot", None)
    forward_axis = ck.get(spec, "forward_axis", "vec3", "robot", np.array([1.0, 0.0, 0.0]))
    timing = _parse_timing(ck, spec, m)
    g = _parse_gait(ck, spec)
    rw = _parse_reward(ck, spec, spine_axis)
    j = _parse_joints(ck, spec, m, mjcf, g.gait)
    f = _parse_followers(ck, spec, m, mjcf, j)
    _check_controller_map(ck, g, j, f)
    for aid, (kp, kd) in j.pd.items():  # the loaded model's motors become PD servos
        motor_to_pd(m, aid, kp, kd)
    feet, min_air = _parse_feet(ck, spec, m, mjcf, g.gait)
    _parse_learner(ck, spec)
    # The hold: every actuator at its keyframe ctrl, the driven ones at their offsets (y = 0).
    ctrl0 = np.array(m.key_ctrl[key_id], np.float64)
    ctrl0[j.act + f.act] = j.offset + f.offset

    return dict(
        name=name,
        spec=spec,
        model=model,
        keyframe_id=key_id,
        qpos0=_readonly(start.qpos),
        qvel0=_readonly(start.qvel),
        ctrl0=_readonly(ctrl0),
        act0=_readonly(start.act),
        ctrl_index=_readonly(j.act + f.act, np.int32),
        torso_body_id=torso_id,
        spine_axis=None if spine_axis is None else _readonly(spine_axis),
        forward_axis=_readonly(forward_axis),
        control_dt=timing.control_dt,
        n_substeps=timing.n_substeps,
        episode_seconds=timing.episode_seconds,
        gait=g.gait,
        ascending_freq=g.asc,
        descending_freq=g.desc,
        reward_kind=rw.kind,
        target_spine_angle=rw.target_spine,
        learned_rows=tuple(j.rows),
        joint_names=tuple(j.names),
        joint_cell=tuple(j.cell),
        weight_row=tuple(j.row),
        offset=tuple(j.offset),
        scale=tuple(j.scale),
        joint_phase=tuple(j.phase),
        follower_names=tuple(f.names),
        follower_leader=tuple(f.leader),
        follower_gain=tuple(f.gain),
        follower_offset=tuple(f.offset),
        spec_path=path,
        mjcf_path=mjcf.resolve(),
        feet=feet,
        touchdown_min_air=min_air,
        contacts=contacts,
        contact_info=contact_info,
        settled="start" in spec,
    )
