"""Calibrate the NAO crawl's posture: candidate offsets, scales and keyframe -> unlearned gait.

Each candidate is a set of left-side values (the right side is mirrored as in
``robots/nao/robot.toml``: pitch values equal, roll values and the elbow negated). For each
one the script

1. builds the keyframe: holds the candidate's joint targets (the ``ctrl`` of the new keyframe,
   so that offset = keyframe ctrl and the episode starts at rest), ramping them in from the
   bundled keyframe over 2 s, until the robot is at rest (``max |qvel| < 2e-5``), as the bundled
   keyframe was built; the torso is moved back to x = y = 0;
2. runs the unlearned gait (theta = 0) and, with ``--random N``, N random policies (weights
   ~ N(0, sigma^2)) through :class:`cpgjax.physics.engine.Engine` (native backend, one batch), at
   every floor friction of ``--friction`` (all geoms' sliding friction set to it), after the model's
   own (0.9; ``"friction": null`` in the JSON); each friction gets its own random draws;
3. prints the keyframe's spine angle, the gait's mean spine angle, the distance, whether any
   rollout diverged or tipped (torso below half its keyframe height or tilted by > 1 rad, the
   ``cpgjax robot check`` criteria), and the worst case over the random policies and
   frictions.

    PYTHONPATH=$PWD .venv/bin/python tools/calibrate_nao.py                      # bundled values
    PYTHONPATH=$PWD .venv/bin/python tools/calibrate_nao.py --set hip_pitch_offset=-0.9 \\
        --grid elbow_offset=-0.3,-0.38,-0.45 --random 8 --friction 0.7,0.9,1.2
    ... --write     # write the (single) candidate into robot.toml and nao.xml

``--set`` fixes values, ``--grid`` gives comma-separated alternatives (their product is
searched). ``--json`` prints one JSON line per candidate. Run one at a time on a small machine:
the native engine uses every core.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import itertools
import json
import re
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from cpgjax.physics.check import FALL_HEIGHT_FRACTION, FALL_TILT_RAD
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot, tilt_angle

REPO = Path(__file__).resolve().parents[1]
NAO_DIR = REPO / "robots" / "nao"

#: Candidate fields (left side) -> how they map onto the spec and keyframe.
FIELDS = (
    "shoulder_pitch_offset",
    "shoulder_pitch_scale",
    "shoulder_roll_offset",
    "shoulder_roll_scale",
    "hip_pitch_offset",
    "hip_pitch_scale",
    "hip_roll_offset",
    "hip_roll_scale",
    "elbow_offset",
    "elbow_gain",
    "knee",
    "ankle",
)
#: spec joint -> (candidate field prefix, right-side sign)
JOINTS = {
    "LShoulderPitch": ("shoulder_pitch", 1.0),
    "RShoulderPitch": ("shoulder_pitch", 1.0),
    "LShoulderRoll": ("shoulder_roll", 1.0),
    "RShoulderRoll": ("shoulder_roll", -1.0),
    "LHipPitch": ("hip_pitch", 1.0),
    "RHipPitch": ("hip_pitch", 1.0),
    "LHipRoll": ("hip_roll", 1.0),
    "RHipRoll": ("hip_roll", -1.0),
}
FOLLOWERS = {"LElbowRoll": 1.0, "RElbowRoll": -1.0}
HELD = {"LKneePitch": "knee", "RKneePitch": "knee", "LAnklePitch": "ankle", "RAnklePitch": "ankle"}


def current_values(robot) -> dict:
    """The bundled robot's values as a candidate (left side)."""
    v = {}
    for k, name in enumerate(robot.joint_names):
        prefix, _ = JOINTS[name]
        if name.startswith("L"):
            v[prefix + "_offset"] = robot.offset[k]
            v[prefix + "_scale"] = robot.scale[k]
    i = robot.follower_names.index("LElbowRoll")
    v["elbow_offset"] = robot.follower_offset[i]
    v["elbow_gain"] = robot.follower_gain[i]
    m = robot.model
    for act, key in HELD.items():
        v[key] = float(robot.ctrl0[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, act)])
    return v


def _side(name: str) -> float:
    return 1.0 if name.startswith("L") else -1.0


def candidate_maps(robot, v: dict):
    """(offset, scale, follower_offset, follower_gain, ctrl0) of candidate ``v``."""
    offset, scale = [], []
    for name in robot.joint_names:
        prefix, rsign = JOINTS[name]
        sign = 1.0 if name.startswith("L") else rsign
        offset.append(sign * v[prefix + "_offset"])
        # roll scales are mirrored (negated on the right), pitch scales equal: same rsign
        scale.append(sign * v[prefix + "_scale"])
    f_off = tuple(_side(n) * v["elbow_offset"] for n in robot.follower_names)
    f_gain = tuple(_side(n) * v["elbow_gain"] for n in robot.follower_names)
    ctrl0 = np.array(robot.ctrl0, np.float64)
    m = robot.model
    for names, vals in ((robot.joint_names, offset), (robot.follower_names, f_off)):
        for n, x in zip(names, vals, strict=True):
            ctrl0[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)] = x
    for act, key in HELD.items():
        ctrl0[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, act)] = v[key]
    return tuple(offset), tuple(scale), f_off, f_gain, ctrl0


def settle(robot, ctrl0, ramp_s=2.0, max_s=60.0, tol=2e-5):
    """Rest state under the held ``ctrl0``, reached from the bundled keyframe with the targets
    ramped in over ``ramp_s``; x, y recentred to 0. Returns (qpos, seconds, at_rest)."""
    m = robot.model
    d = robot.make_data()
    start = np.array(d.ctrl)
    n_ramp = int(round(ramp_s / m.opt.timestep))
    for k in range(n_ramp):
        d.ctrl[:] = start + (ctrl0 - start) * (k + 1) / n_ramp
        mujoco.mj_step(m, d)
    d.ctrl[:] = ctrl0
    t, at_rest = ramp_s, False
    while t < max_s:
        mujoco.mj_step(m, d, nstep=20)
        t += 20 * m.opt.timestep
        if np.abs(d.qvel).max() < tol:
            at_rest = True
            break
    q = np.array(d.qpos)
    q[0:2] = 0.0
    return q, t, at_rest


def candidate_robot(robot, v: dict, model=None):
    offset, scale, f_off, f_gain, ctrl0 = candidate_maps(robot, v)
    qpos0, _, at_rest = settle(robot, ctrl0)
    new = dataclasses.replace(
        robot,
        offset=offset,
        scale=scale,
        follower_offset=f_off,
        follower_gain=f_gain,
        ctrl0=ctrl0,
        qpos0=qpos0,
        qvel0=np.zeros_like(robot.qvel0),
        **({} if model is None else {"model": model}),
    )
    return new, at_rest


def friction_model(robot, friction: float):
    m = copy.copy(robot.model)
    m.geom_friction[:, 0] = friction
    return m


def evaluate(robot, v: dict, *, n_random=0, sigma=0.1, frictions=(None,), seconds=10.0, seed=0):
    rob, at_rest = candidate_robot(robot, v)
    key_angle = float(rob.spine_angle(rob.qpos0))
    h0 = float(rob.qpos0[2])
    out = {
        "values": v,
        "keyframe_spine": key_angle,
        "keyframe_height": h0,
        "keyframe_at_rest": at_rest,
        "runs": [],
    }
    rng = np.random.default_rng(seed)
    for fr in frictions:
        model = None if fr is None else friction_model(rob, fr)
        eng = Engine(rob, backend="native", seconds=seconds, model=model)
        thetas = np.zeros((1 + n_random, eng.n_params))
        thetas[1:] = sigma * rng.standard_normal((n_random, eng.n_params))
        res = eng.rollout(thetas, record=True)
        eng.close()
        qpos = res.trajectories["qpos"]
        tilt = tilt_angle(qpos[..., 3:7], rob.qpos0[3:7]).max(axis=-1)
        low = qpos[..., 2].min(axis=-1)
        tipped = (tilt > FALL_TILT_RAD) | (low < FALL_HEIGHT_FRACTION * h0)
        out["runs"].append(
            {
                "friction": fr,
                "distance": res.distance.tolist(),
                "spine": res.spine_angle.tolist(),
                "diverged": res.diverged.tolist(),
                "tipped": tipped.tolist(),
                "max_tilt": tilt.tolist(),
                "min_height": low.tolist(),
            }
        )
    nominal = out["runs"][0]
    out["spine"] = nominal["spine"][0]
    out["distance"] = nominal["distance"][0]
    allr = out["runs"]
    out["min_distance"] = min(min(r["distance"]) for r in allr)
    out["spine_range"] = [min(min(r["spine"]) for r in allr), max(max(r["spine"]) for r in allr)]
    out["any_bad"] = any(any(r["diverged"]) or any(r["tipped"]) for r in allr)
    return out


def _num(x: float) -> str:
    """A short TOML number: 0.0 not -0, -0.6 not -0.6000000001."""
    return repr(round(float(x), 4) + 0.0)


def write_values(robot, v: dict) -> None:
    """Write candidate ``v`` into robot.toml (offsets, scales, gains) and nao.xml (keyframe)."""
    offset, scale, f_off, f_gain, ctrl0 = candidate_maps(robot, v)
    qpos0, _, at_rest = settle(robot, ctrl0)
    if not at_rest:
        raise SystemExit("candidate does not come to rest; not written")
    toml = robot.spec_path.read_text()
    blocks = re.split(r"(?m)^(?=\[\[)", toml)
    for i, b in enumerate(blocks):
        mj = re.search(r'(?m)^joint = "(\w+)"', b)
        ma = re.search(r'(?m)^actuator = "(\w+)"', b)
        if b.startswith("[[joints]]") and mj:
            k = robot.joint_names.index(mj.group(1))
            b = re.sub(r"(?m)^offset = .*$", f"offset = {_num(offset[k])}", b)
            b = re.sub(r"(?m)^scale = .*$", f"scale = {_num(scale[k])}", b)
        elif b.startswith("[[followers]]") and ma:
            k = robot.follower_names.index(ma.group(1))
            b = re.sub(r"(?m)^offset = .*$", f"offset = {_num(f_off[k])}", b)
            b = re.sub(r"(?m)^gain = .*$", f"gain = {_num(f_gain[k])}", b)
        blocks[i] = b
    robot.spec_path.write_text("".join(blocks))
    xml = robot.mjcf_path.read_text()
    qs = " ".join(f"{x + 0.0:.6g}" for x in qpos0)
    cs = " ".join(f"{x + 0.0:.4g}" for x in ctrl0)
    xml, n = re.subn(
        r'(<key name="crawl"\s+qpos=")[^"]*("\s+ctrl=")[^"]*(")', rf"\g<1>{qs}\g<2>{cs}\g<3>", xml
    )
    if n != 1:
        raise SystemExit("keyframe 'crawl' not found in the MJCF")
    robot.mjcf_path.write_text(xml)


def _parse_kv(items, many: bool) -> dict:
    out = {}
    for it in items or ():
        k, _, val = it.partition("=")
        if k not in FIELDS:
            raise SystemExit(f"unknown field {k!r}; fields: {', '.join(FIELDS)}")
        vals = [float(x) for x in val.split(",")]
        out[k] = vals if many else vals[0]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", nargs="*", metavar="FIELD=VALUE")
    p.add_argument("--grid", nargs="*", metavar="FIELD=V1,V2,...")
    p.add_argument("--random", type=int, default=0, help="random policies per friction")
    p.add_argument("--sigma", type=float, default=0.1)
    p.add_argument("--friction", default="", help="comma-separated floor frictions")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--write", action="store_true", help="write the single candidate")
    a = p.parse_args(argv)
    robot = load_robot(NAO_DIR / "robot.toml")
    base = current_values(robot) | _parse_kv(a.set, False)
    grid = _parse_kv(a.grid, True)
    frictions = [None] + [float(x) for x in a.friction.split(",") if x]
    combos = [dict(zip(grid, c, strict=True)) for c in itertools.product(*grid.values())] or [{}]
    if a.write:
        if len(combos) != 1:
            raise SystemExit("--write takes one candidate (no --grid)")
        write_values(robot, base | combos[0])
        print("written", json.dumps(base | combos[0]))
        return 0
    for c in combos:
        v = base | c
        t0 = time.perf_counter()
        r = evaluate(
            robot,
            v,
            n_random=a.random,
            sigma=a.sigma,
            frictions=frictions,
            seconds=a.seconds,
            seed=a.seed,
        )
        r["wall_s"] = time.perf_counter() - t0
        if a.json:
            print(json.dumps(r), flush=True)
            continue
        tag = " ".join(f"{k}={x:g}" for k, x in c.items()) or "base"
        worst = (
            (
                f" | worst of {sum(len(x['distance']) for x in r['runs'])}: "
                f"D>={r['min_distance']:.3f} spine {r['spine_range'][0]:.3f}-"
                f"{r['spine_range'][1]:.3f} bad={r['any_bad']}"
            )
            if len(r["runs"]) > 1 or a.random
            else ""
        )
        print(
            f"{tag}: key {r['keyframe_spine']:.3f} (h {r['keyframe_height']:.3f}"
            f"{'' if r['keyframe_at_rest'] else ' NOT AT REST'}) gait spine {r['spine']:.4f} "
            f"D {r['distance']:.3f}{worst} [{r['wall_s']:.1f}s]",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
