"""``cpgjax robot new``: infer a robot spec (robot.toml) from an MJCF model never seen before.

What a spec needs (robots/README.md) is read off the model's structure:

* **torso**: the body carrying the model's single free joint (a child of the world, first in
  ``qpos``); **keyframe**: the model's keyframe (the first, or the one named ``--keyframe``).
* **floor**: a collidable geom of the world that the robot can touch.
* **legs**: the robot settles from the keyframe for :data:`SETTLE_SECONDS` under its keyframe
  ctrl (keyframes often hold the feet a few mm up) and every robot body that then touches the
  floor ends a leg. A leg is the kinematic chain from the last body it shares with another
  leg (the torso, or a pelvis behind a spine joint) down to that foot; joints of the shared
  part (a spine) are held at their keyframe ctrl.
* **cells**: legs are placed by where they are attached in the torso frame (the anchor of
  their first joint: public models often root every leg body at the torso's origin), along
  ``forward_axis`` (front to rear) and across it (left before right), and numbered as the
  gaits number their cells (:mod:`cpgjax.control.gaits`: four legs 1 LF, 2 RF, 3 LR, 4 RR;
  six legs 1 LF, 2 RF, 3 LM, 4 RM, 5 LR, 6 RR).
* **joints**: each leg's hinges with a position actuator (joint transmission), proximal to
  distal, clocked by the leg's cell; offsets from the keyframe ctrl. A hinge driven by a
  torque motor is driven through a PD law whose ``kp`` and ``kd`` are written into its
  entry (:func:`pd_gains`; :func:`cpgjax.physics.actuation.motor_to_pd`), its offset the
  keyframe's joint angle. Legs at the same place
  along the body (a left and a right one) share one learned row per joint role, as the
  bundled robots' mirrored joints do; the right joint's scale sign mirrors the left one's
  motion about the body's sagittal plane (a hinge axis along the body, an abduction, flips;
  one across it, a hip pitch, does not). Hinges without an actuator (passive knees) stay
  passive. The scales written are placeholders for ``cpgjax robot fit``.
* **feet**: the floor-touching geoms at each chain's end (``[[feet]]``, contact feedback).
* ``contacts = "floor"``: only robot-floor pairs remain for MJX (:mod:`cpgjax.physics.contacts`).

A model cpgjax cannot drive raises one ``ValueError`` line saying why and what to change: no
free joint, no floor, no keyframe, legs whose actuators are neither position servos nor
plain torque motors, a leg count no gait has. Unnamed parts are written ``#<index>``
(:func:`cpgjax.physics.spec.obj_name`), the form the spec reader takes.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from cpgjax.control.gaits import LEG_GAITS, get_gait
from cpgjax.physics.actuation import is_motor, is_position_servo
from cpgjax.physics.contacts import contact_pairs, robot_geoms
from cpgjax.physics.spec import load_model, obj_name

#: Simulated seconds the robot settles from its keyframe before its floor contacts are read.
SETTLE_SECONDS = 1.0
#: A body counts as touching the floor when one of its geoms is within this of it (m).
TOUCH_MARGIN = 0.005
#: Placeholder amplitude of a driven joint before ``robot fit`` (rad).
PLACEHOLDER_SCALE = 0.1
#: The controller period ``robot new`` aims for (s); it takes the nearest whole multiple of
#: the model's timestep.
CONTROL_DT = 0.01

_AXIS_KINDS = ("roll", "pitch", "yaw")  # hinge axis along forward, lateral, vertical


@dataclass
class Leg:
    """A leg as inferred: its foot body and geoms, its chain's bodies, where it sits."""

    foot_body: int
    foot_geoms: list[int]
    chain: list[int]  # bodies, first below the shared part down to the foot
    forward: float = 0.0  # position of chain[0] along forward (m, torso frame)
    lateral: float = 0.0  # ... and to the left
    cell: int = 0  # 1-based
    place: str = ""  # front / middle / rear
    side: str = ""  # left / right
    joints: list[int] = field(default_factory=list)  # driven hinges, proximal to distal
    actuators: list[int] = field(default_factory=list)
    passive: list[int] = field(default_factory=list)  # hinges without an actuator
    motors: list[int] = field(default_factory=list)  # hinges with actuators cpgjax cannot drive
    torque: list[int] = field(default_factory=list)  # driven hinges of torque motors (PD law)


@dataclass
class Inferred:
    """What :func:`infer_spec` found: the spec (a dict in robot.toml's layout) and the lines
    that say what it inferred and what it could not."""

    spec: dict
    lines: list[str]
    missing: list[str]
    legs: list[Leg]
    warnings: list[str] = field(default_factory=list)


def _name(m, obj, i) -> str:
    return obj_name(m, obj, i)


def _fail(mjcf: Path, msg: str):
    raise ValueError(f"{mjcf}: {msg}")


def _torso(m, mjcf: Path) -> int:
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        _fail(
            mjcf,
            "has no free joint: cpgjax needs a floating base (put <freejoint/> in the robot's "
            "root body, a child of <worldbody>)",
        )
    if len(free) > 1:
        names = ", ".join(_name(m, mujoco.mjtObj.mjOBJ_BODY, m.jnt_bodyid[j]) for j in free)
        _fail(mjcf, f"has {len(free)} free joints ({names}); cpgjax drives one floating robot")
    body = int(m.jnt_bodyid[free[0]])
    if m.body_parentid[body] != 0 or m.jnt_qposadr[free[0]] != 0:
        _fail(
            mjcf,
            f"the free joint of body {_name(m, mujoco.mjtObj.mjOBJ_BODY, body)!r} must be "
            "the first joint of a child of <worldbody> (qpos[0:7])",
        )
    return body


def _keyframe(m, mjcf: Path, name: str | None) -> int:
    if m.nkey == 0:
        _fail(
            mjcf,
            "has no keyframe: add one with the robot standing, e.g. <keyframe><key "
            'name="home" qpos="..." ctrl="..."/></keyframe> (qpos: torso position and '
            "quaternion, then the joints; ctrl: every actuator's target)",
        )
    if name is None:
        return 0
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, name)
    if k < 0:
        keys = ", ".join(_name(m, mujoco.mjtObj.mjOBJ_KEY, i) for i in range(m.nkey))
        _fail(mjcf, f"has no keyframe {name!r}; keyframes: {keys}")
    return int(k)


def _floor(m, robot: np.ndarray, mjcf: Path) -> list[int]:
    world = [g for g in np.flatnonzero(~robot) if m.geom_contype[g] or m.geom_conaffinity[g]]
    meets = [
        g
        for g in world
        if any(
            (m.geom_contype[g] & m.geom_conaffinity[r])
            or (m.geom_contype[r] & m.geom_conaffinity[g])
            for r in np.flatnonzero(robot)
        )
    ]
    if not meets:
        _fail(
            mjcf,
            'has no floor the robot can touch: add <geom name="floor" type="plane" '
            'size="0 0 0.05"/> to <worldbody> (or include the model in a scene that has one)',
        )
    return meets


def _settle(m, key: int, seconds: float) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, key)
    for _ in range(max(1, int(round(seconds / m.opt.timestep)))):
        mujoco.mj_step(m, d)
        if not np.isfinite(d.qpos).all():
            break
    mujoco.mj_forward(m, d)
    return d


def _touching_bodies(m, d, robot: np.ndarray, floor: list[int], torso: int) -> dict[int, list]:
    """Robot bodies (not the torso) with a geom within :data:`TOUCH_MARGIN` of a floor geom
    beyond the pair's contact margin: body -> its touching geoms. MuJoCo makes a contact
    active once the geoms are closer than the larger of their margins (less the larger
    ``gap``), so a foot with ``margin="0.01"`` stands that far above the floor."""
    out: dict[int, list[int]] = {}
    fromto = np.zeros(6)
    for g in np.flatnonzero(robot):
        if not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        b = int(m.geom_bodyid[g])
        if b == torso:
            continue
        for f in floor:
            margin = max(float(m.geom_margin[g]), float(m.geom_margin[f]))
            gap = max(float(m.geom_gap[g]), float(m.geom_gap[f]))
            reach = TOUCH_MARGIN + max(margin - gap, 0.0)
            dist = mujoco.mj_geomDistance(m, d, int(g), int(f), reach + 0.05, fromto)
            if dist < reach:
                out.setdefault(b, []).append(int(g))
                break
    return out


def _path(m, body: int, torso: int) -> list[int]:
    """Bodies from just below the torso down to ``body``."""
    path = [body]
    while m.body_parentid[path[-1]] != torso:
        path.append(int(m.body_parentid[path[-1]]))
    return path[::-1]


def _legs(m, touching: dict[int, list], torso: int) -> list[Leg]:
    """One leg per touching chain end; a touching body with a touching descendant is not one
    (a calf whose foot touches too)."""
    ends = [
        b
        for b in touching
        if not any(o != b and b in _path(m, o, torso) for o in touching)  # a touching descendant
    ]
    paths = {b: _path(m, b, torso) for b in ends}
    legs = []
    for b, p in paths.items():
        shared = 0  # the chain starts below the deepest body shared with another leg
        for o, q in paths.items():
            if o == b:
                continue
            k = 0
            while k < min(len(p), len(q)) and p[k] == q[k]:
                k += 1
            shared = max(shared, k)
        legs.append(Leg(foot_body=b, foot_geoms=touching[b], chain=p[shared:]))
    return legs


def _frame(m, d, torso: int, forward_world: np.ndarray):
    """Torso-frame unit vectors (forward, left, up) from the world forward axis."""
    rot = d.xmat[torso].reshape(3, 3)
    up = rot.T @ np.array([0.0, 0.0, 1.0])
    fwd = rot.T @ forward_world
    fwd = fwd - (fwd @ up) * up
    fwd /= np.linalg.norm(fwd)
    left = np.cross(up, fwd)
    return fwd, left, up


def _body_axis(local: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The torso-frame forward direction (horizontal, unit): the torso axis (+x, +y or +z)
    closest to the line the legs' roots spread along, seen from above. Quadrupeds built
    x-forward give +x; a crawling humanoid, whose torso z runs from the hips to the
    shoulders, gives +z."""
    h = local - np.outer(local @ up, up)
    h = h - h.mean(axis=0)
    vals, vecs = np.linalg.eigh(h.T @ h)
    spread = vecs[:, -1]  # principal direction of the roots, horizontal
    axes = np.eye(3)
    if vals[-1] - vals[-2] < 0.05 * vals[-1]:  # roots on a square (an Ant): the torso's x
        spread = axes[0] if abs(up[0]) < 0.9 else axes[1]
    k = int(np.argmax([abs(a @ spread) - abs(a @ up) for a in axes]))
    fwd = axes[k] - (axes[k] @ up) * up
    return fwd / np.linalg.norm(fwd)


def _leg_root(m, d, leg: Leg) -> np.ndarray:
    """Where a leg is attached (world frame): the anchor of the first joint of its chain; for
    a chain without joints, the centre of its first body's geoms; else that body's origin.
    Public models often put every leg body at the torso's origin and place the hip by the
    joint's ``pos`` and the geoms' ``fromto``, so the body origin alone tells nothing."""
    for b in leg.chain:
        if m.body_jntnum[b]:
            return np.array(d.xanchor[m.body_jntadr[b]])
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == leg.chain[0]]
    if geoms:
        return np.mean([d.geom_xpos[g] for g in geoms], axis=0)
    return np.array(d.xpos[leg.chain[0]])


def _place_legs(m, d, legs: list[Leg], torso: int, gait_name: str, mjcf: Path) -> str:
    """Cells by place (front to rear, left before right); returns the world forward direction."""
    n = len(legs)
    if n not in LEG_GAITS:
        which = (
            " ("
            + ", ".join(_name(m, mujoco.mjtObj.mjOBJ_BODY, leg.foot_body) for leg in legs)
            + ")"
            if legs
            else ""
        )
        _fail(
            mjcf,
            f"{'no' if n == 0 else n} {'body reaches' if n == 1 else 'bodies reach'} the floor "
            f"once the robot has settled from its keyframe for {SETTLE_SECONDS:g} s{which}; "
            "cpgjax's gaits drive 4 or 6 legs: check that the keyframe stands the robot on its "
            "feet",
        )
    gait = get_gait(gait_name)
    if gait_name not in LEG_GAITS[n]:
        _fail(
            mjcf,
            f"has {n} legs but gait {gait_name!r} has {gait.n_cells} cells; gaits for {n} "
            f"legs: {', '.join(LEG_GAITS[n])}",
        )
    pos = d.xpos[torso]
    rot = d.xmat[torso].reshape(3, 3)
    local = np.array([rot.T @ (_leg_root(m, d, leg) - pos) for leg in legs])
    fwd_local = _body_axis(local, rot.T @ np.array([0.0, 0.0, 1.0]))
    up = rot.T @ np.array([0.0, 0.0, 1.0])
    left_local = np.cross(up, fwd_local)
    for leg, p in zip(legs, local, strict=True):
        leg.forward, leg.lateral = float(p @ fwd_local), float(p @ left_local)
    order = sorted(legs, key=lambda leg: -leg.forward)  # front first
    places = ("front", "rear") if n == 4 else ("front", "middle", "rear")
    for k, name in enumerate(places):
        pair = order[2 * k : 2 * k + 2]
        left, right = sorted(pair, key=lambda leg: -leg.lateral)
        if not left.lateral > right.lateral:
            _fail(mjcf, "cannot tell the left legs from the right ones (they sit on one line)")
        for leg, side, cell in ((left, "left", 2 * k + 1), (right, "right", 2 * k + 2)):
            leg.place, leg.side, leg.cell = name, side, cell
    world_fwd = rot @ fwd_local
    return world_fwd


def _joints(m, legs: list[Leg], mjcf: Path) -> None:
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    on_joint = {}
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            on_joint.setdefault(int(m.actuator_trnid[a, 0]), []).append(a)
    motors = []
    for leg in legs:
        for b in leg.chain:
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if m.jnt_type[j] != hinge:
                    continue
                acts = on_joint.get(j, [])
                servo = [a for a in acts if is_position_servo(m, a)]
                motor = [a for a in acts if is_motor(m, a)]
                if servo:
                    leg.joints.append(j)
                    leg.actuators.append(servo[0])
                elif motor:  # driven through a PD law (:func:`pd_gains`)
                    leg.joints.append(j)
                    leg.actuators.append(motor[0])
                    leg.torque.append(j)
                elif acts:
                    motors.append(_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, acts[0]))
                    leg.motors.append(j)
                else:
                    leg.passive.append(j)
    if motors and not any(leg.joints for leg in legs):
        _fail(
            mjcf,
            f"the legs' actuators ({', '.join(motors[:4])}{', ...' if len(motors) > 4 else ''})"
            " are neither position servos nor plain torque motors (they have activation "
            'dynamics or a bias): cpgjax sends joint targets; use <position joint="..." '
            'kp="..."/> or <motor joint="..."/> actuators',
        )
    empty = [leg for leg in legs if not leg.joints]
    if empty:
        names = ", ".join(_name(m, mujoco.mjtObj.mjOBJ_BODY, leg.foot_body) for leg in empty)
        _fail(
            mjcf,
            f"legs ending in {names} have no hinge with a position servo or a torque motor "
            "to drive",
        )


#: The PD law of a torque motor (:func:`pd_gains`): the static deflection the stiffness
#: allows under the robot's weight shared by its legs, at the leg's length (rad) ...
PD_DEFLECTION_RAD = 0.05
#: ... and the largest stiffness the timestep integrates well (the spring is explicit):
#: omega * timestep <= this.
PD_OMEGA_DT = 0.5


def pd_gains(m, d0, legs: list[Leg], leg: Leg, j: int) -> tuple[float, float]:
    """``(kp, kd)`` for the torque motor of joint ``j`` of ``leg``:

    * kp holds the robot's weight shared by its legs at the leg's length with a deflection of
      :data:`PD_DEFLECTION_RAD`: kp = M g L / (n_legs x 0.05 rad), M the robot's mass, L the
      distance from the leg's first joint to its foot; at most the stiffness the timestep
      integrates well, kp <= I (0.5 / dt)^2, I the joint's inertia at the keyframe (its
      diagonal of the joint-space mass matrix, with armature);
    * kd damps that spring critically for the same inertia: kd = 2 sqrt(kp I).

    The motor's torque range still bounds the torque."""
    mass = float(m.body_subtreemass[m.body_rootid[leg.foot_body]])
    g = float(np.linalg.norm(m.opt.gravity)) or 9.81
    root = _leg_root(m, d0, leg)
    length = max(float(np.linalg.norm(d0.xipos[leg.foot_body] - root)), 0.02)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d0, M)
    dof = int(m.jnt_dofadr[j])
    inertia = float(M[dof, dof])
    kp = min(
        mass * g * length / (len(legs) * PD_DEFLECTION_RAD),
        inertia * (PD_OMEGA_DT / m.opt.timestep) ** 2,
    )
    kd = 2.0 * math.sqrt(kp * inertia)
    return float(kp), float(kd)


def _mirror_sign(m, d, torso: int, j_left: int, j_right: int, fwd, left) -> float:
    """+1 if the same angle on both joints mirrors the motion about the sagittal plane, -1 if
    the right joint must turn the other way (hinge axes are pseudo-vectors: a reflection
    flips them)."""
    rot = d.xmat[torso].reshape(3, 3)
    a_l = rot.T @ d.xaxis[j_left]
    a_r = rot.T @ d.xaxis[j_right]
    mirrored = a_l - 2.0 * (a_l @ left) * left  # reflect across the sagittal plane
    return 1.0 if float(-mirrored @ a_r) >= 0.0 else -1.0


def _axis_kind(m, d, torso: int, j: int, fwd, left, up) -> str:
    a = d.xmat[torso].reshape(3, 3).T @ d.xaxis[j]
    return _AXIS_KINDS[int(np.argmax(np.abs([a @ fwd, a @ left, a @ up])))]


#: The name MuJoCo gives a model whose ``<mujoco>`` has no ``model`` attribute.
_UNNAMED_MODEL = "MuJoCo Model"


def model_name(mjcf: Path) -> str:
    """A robot's name from its MJCF: ``<mujoco model="...">``, else the model's folder (a
    model is often loaded as ``scene.xml``, which names nothing), in the characters a file
    name takes (letters, digits, ``-``, ``_``, ``.``)."""
    try:
        name = mujoco.MjSpec.from_file(str(mjcf)).modelname
    except Exception:  # a model MuJoCo cannot parse fails with MuJoCo's message later
        name = ""
    if not name or name == _UNNAMED_MODEL:
        name = mjcf.resolve().parent.name or mjcf.stem
    clean = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.")
    return clean or mjcf.stem


def _round(x: float, digits: int = 4) -> float:
    """``x`` to ``digits`` significant digits (gains span orders of magnitude)."""
    return float(f"{x:.{digits}g}")


def infer_spec(
    mjcf: str | Path,
    gait: str = "trot",
    *,
    out_dir: str | Path | None = None,
    keyframe: str | None = None,
    name: str | None = None,
    frequency: float = 1.0,
) -> Inferred:
    """Infer a robot spec for ``mjcf`` with the gait ``gait`` (see the module docstring).
    ``out_dir`` (default: the model's folder) is where robot.toml will be written: the spec's
    ``mjcf`` path is relative to it."""
    mjcf = Path(mjcf).expanduser().resolve()
    get_gait(gait)  # an unknown gait: one line listing the library
    if gait == "crawl8":
        raise ValueError(
            "gait 'crawl8' is the NAO's 8-cell pitch-and-roll network; for a new robot use "
            f"one cell per leg: {', '.join(LEG_GAITS[4])} (4 legs) or "
            f"{', '.join(LEG_GAITS[6])} (6 legs)"
        )
    if not (frequency > 0 and math.isfinite(frequency)):
        raise ValueError(f"--frequency must be a positive number of Hz, got {frequency}")
    m = load_model(mjcf)
    torso = _torso(m, mjcf)
    key = _keyframe(m, mjcf, keyframe)
    robot = robot_geoms(m, torso)
    floor = _floor(m, robot, mjcf)
    d0 = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d0, key)
    mujoco.mj_forward(m, d0)
    d = _settle(m, key, SETTLE_SECONDS)
    if not np.isfinite(d.qpos).all():
        _fail(mjcf, f"the robot's state became NaN within {SETTLE_SECONDS:g} s of its keyframe")
    touching = _touching_bodies(m, d, robot, floor, torso)
    legs = _legs(m, touching, torso)
    fwd_world = _place_legs(m, d0, legs, torso, gait, mjcf)
    _joints(m, legs, mjcf)
    fwd, left, up = _frame(m, d0, torso, fwd_world)

    out_dir = Path(out_dir).expanduser().resolve() if out_dir is not None else mjcf.parent
    robot_name = name or model_name(mjcf)
    ts = float(m.opt.timestep)
    n_sub = max(1, int(round(CONTROL_DT / ts)))
    legs.sort(key=lambda leg: leg.cell)
    ctrl0 = m.key_ctrl[key]

    joints, rows = [], []
    by_place = {}
    for leg in legs:
        by_place.setdefault(leg.place, []).append(leg)
    for leg in legs:
        mate = next(o for o in by_place[leg.place] if o is not leg)
        ref = leg if leg.side == "left" else mate
        kinds: dict[str, int] = {}
        for k, (j, a) in enumerate(zip(leg.joints, leg.actuators, strict=True)):
            kind = _axis_kind(m, d0, torso, j, fwd, left, up)
            kinds[kind] = kinds.get(kind, 0) + 1
            row = f"{leg.place}_{kind}" + (str(kinds[kind]) if kinds[kind] > 1 else "")
            sign = 1.0
            if leg is not ref and k < len(ref.joints):
                sign = _mirror_sign(m, d0, torso, ref.joints[k], j, fwd, left)
            entry = {
                "joint": _name(m, mujoco.mjtObj.mjOBJ_JOINT, j),
                "actuator": _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a),
                "cell": leg.cell,
                "weights": row,
            }
            if j in leg.torque:  # a motor: the target is the keyframe's joint angle
                offset = float(m.key_qpos[key, m.jnt_qposadr[j]])
                lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-np.inf, np.inf)
                kp, kd = pd_gains(m, d0, legs, leg, j)
                entry["kp"], entry["kd"] = _round(kp), _round(kd)
            else:
                offset = float(ctrl0[a])
                lo, hi = m.actuator_ctrlrange[a] if m.actuator_ctrllimited[a] else (-np.inf, np.inf)
            if row not in rows:
                rows.append(row)
            entry |= {
                "offset": round(float(np.clip(offset, lo, hi)), 6),
                "scale": round(sign * PLACEHOLDER_SCALE, 6),
                "phase": 0.0,
            }
            joints.append(entry)
    feet = []
    for leg in legs:
        geoms = leg.foot_geoms
        if len(geoms) == 1:
            feet.append({"geom": _name(m, mujoco.mjtObj.mjOBJ_GEOM, geoms[0]), "cells": [leg.cell]})
        else:
            feet.append(
                {"body": _name(m, mujoco.mjtObj.mjOBJ_BODY, leg.foot_body), "cells": [leg.cell]}
            )
    fwd_vec = [round(float(v), 6) + 0.0 for v in fwd_world]
    spec = {
        "name": robot_name,
        "description": f"inferred by cpgjax robot new from {mjcf.name}",
        "mjcf": os.path.relpath(mjcf, out_dir),
        "keyframe": _name(m, mujoco.mjtObj.mjOBJ_KEY, key),
        "torso_body": _name(m, mujoco.mjtObj.mjOBJ_BODY, torso),
        "forward_axis": fwd_vec,
        "control_dt": round(n_sub * ts, 9),
        "episode_seconds": 10.0,
        "contacts": "floor",
        "gait": {
            "name": gait,
            "ascending_freq": float(frequency),
            "descending_freq": float(frequency),
        },
        "reward": {"kind": "gallop"},
        "joints": joints,
        "feet": feet,
    }
    lines, missing = _report(m, d0, d, mjcf, torso, key, floor, legs, rows, spec, robot)
    return Inferred(spec, lines, missing, legs, _warnings(m))


def _warnings(m) -> list[str]:
    """What the model's settings make likely without running it: MJX drifting from C
    (``robot check`` measures it)."""
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        return []
    from cpgjax.bringup.check import drift_cause

    return [
        f"MJX and C MuJoCo are likely to drift apart on this model (robot check measures it): "
        f"{drift_cause(m)}"
    ]


def _report(m, d0, d, mjcf, torso, key, floor, legs, rows, spec, robot) -> tuple[list, list]:
    B, J, G, A = (
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_JOINT,
        mujoco.mjtObj.mjOBJ_GEOM,
        mujoco.mjtObj.mjOBJ_ACTUATOR,
    )
    keys = [_name(m, mujoco.mjtObj.mjOBJ_KEY, i) for i in range(m.nkey)]
    sink = float(d0.qpos[2] - d.qpos[2])
    lines = [
        f"torso: {_name(m, B, torso)} (free joint, {m.body_subtreemass[torso]:.2f} kg, "
        f"{m.nu} actuators, {m.nv} dof)",
        f"keyframe: {keys[key]}"
        + (f" (of {', '.join(keys)})" if len(keys) > 1 else "")
        + f"; torso at {d0.qpos[2]:.3f} m, {sink * 100:+.1f} cm lower after "
        f"{SETTLE_SECONDS:g} s",
        f"floor: {', '.join(_name(m, G, g) for g in floor)}",
        f"forward axis: {spec['forward_axis']} (the axis the legs spread along)",
        f"gait: {spec['gait']['name']}, {len(legs)} legs:",
    ]
    for leg in legs:
        joints = ", ".join(_name(m, J, j) for j in leg.joints)
        extra = (
            f"; passive: {', '.join(_name(m, J, j) for j in leg.passive)}" if leg.passive else ""
        )
        lines.append(
            f"  cell {leg.cell} {leg.side} {leg.place}: foot {_name(m, B, leg.foot_body)}, "
            f"joints {joints}{extra}"
        )
    leg_joints = {j for leg in legs for j in leg.joints + leg.passive}
    held = [
        _name(m, A, a)
        for a in range(m.nu)
        if not (
            m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
            and m.actuator_trnid[a, 0] in leg_joints
        )
    ]
    if held:
        lines.append(f"held at their keyframe ctrl (not in a leg): {', '.join(held)}")
    lines.append(
        f"learned rows: {', '.join(rows)} ({len(rows)} x 50 = {50 * len(rows)} parameters; "
        "left and right legs share a row)"
    )
    lines.append(
        f"control_dt: {spec['control_dt']:g} s ({spec['control_dt'] / m.opt.timestep:.0f} "
        f"x the {m.opt.timestep:g} s timestep)"
    )
    pairs = contact_pairs(m, torso)
    lines.append(
        f'contacts = "floor": {pairs["robot_robot_pairs"]} robot-robot pairs of the model are '
        f"dropped for the episodes, {pairs['robot_world_pairs']} robot-floor pairs kept"
    )
    missing = [
        f"scales ({PLACEHOLDER_SCALE:g} rad placeholders) and phases (0): run cpgjax robot fit "
        "on the written robot.toml",
        'reward: distance only (kind "gallop"); a posture term needs spine_axis and kind '
        '"crawl" by hand',
    ]
    return lines, missing
