"""Which geoms may touch: the robot-world and robot-robot collision pairs of a model, and the
``contacts = "floor"`` transform that keeps only the robot's contacts with the world.

MJX decides at ``put_model`` which geom pairs it will collide, from the geoms' ``contype`` /
``conaffinity`` bitmasks and the explicit ``<pair>`` list, and then allocates contacts for every
such pair in every step, touching or not. A public model whose capsule links may collide with
each other (as most do, for realism on hardware) therefore costs MJX hundreds of contacts per
world even while only the feet touch the floor; a locomotion controller without self-collision
never needs them. :func:`floor_only` rewrites the loaded model's bitmasks, and drops explicit
robot-robot ``<pair>``s, so that only the pairs between the robot and the world remain. The
user's MJCF file is never edited.

The robot is the subtree of the free-joint root (the spec's ``torso_body``); the world is every
other geom (the floor plane, static obstacles, other free bodies).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

#: The bitmask bit that :func:`floor_only` gives the robot-world pairs (bit 30: bit 31 would be
#: the sign of MuJoCo's int and most models use the low bits).
FLOOR_BIT = 1 << 30


def _name(m: mujoco.MjModel, g: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"


def robot_geoms(m: mujoco.MjModel, torso_id: int) -> np.ndarray:
    """Bool (ngeom,): the geom belongs to the subtree of ``torso_id`` (the robot)."""
    return np.asarray(m.body_rootid)[np.asarray(m.geom_bodyid)] == int(torso_id)


def _passes(m: mujoco.MjModel, a: int, b: int) -> bool:
    ct, ca = m.geom_contype, m.geom_conaffinity
    return bool((ct[a] & ca[b]) or (ct[b] & ca[a]))


def _excluded(m: mujoco.MjModel) -> set[tuple[int, int]]:
    """Body pairs of ``<exclude>`` (signature = body1 << 16 + body2)."""
    sig = np.asarray(m.exclude_signature, np.int64)
    return {(int(s >> 16), int(s & 0xFFFF)) for s in sig}


def _body_pair_filtered(m: mujoco.MjModel, b1: int, b2: int, excluded) -> bool:
    """MuJoCo's body filters for a dynamic pair: one weld body, a parent-child weld pair
    (unless the filter is disabled or the parent is the world), an ``<exclude>``."""
    w1, w2 = int(m.body_weldid[b1]), int(m.body_weldid[b2])
    if w1 == w2:
        return True
    if not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT:
        p1 = int(m.body_weldid[m.body_parentid[w1]])
        p2 = int(m.body_weldid[m.body_parentid[w2]])
        if (w1 == p2 and w1 != 0) or (w2 == p1 and w2 != 0):
            return True
    return (b1, b2) in excluded or (b2, b1) in excluded


def contact_pairs(m: mujoco.MjModel, torso_id: int) -> dict:
    """The model's candidate collision pairs: ``robot_world`` (robot geom with world geom,
    dynamic and explicit), ``robot_robot`` (between two robot geoms that MuJoCo's filters let
    through, and explicit robot-robot pairs), the robot geoms that can touch the world, and
    an example robot-robot pair by name."""
    robot = robot_geoms(m, torso_id)
    excluded = _excluded(m)
    robot_world = robot_robot = 0
    touching: set[str] = set()
    example = None
    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            if not (robot[a] or robot[b]) or not _passes(m, a, b):
                continue
            ba, bb = int(m.geom_bodyid[a]), int(m.geom_bodyid[b])
            if robot[a] and robot[b]:
                if not _body_pair_filtered(m, ba, bb, excluded):
                    robot_robot += 1
                    example = example or (_name(m, a), _name(m, b))
            elif not _body_pair_filtered(m, ba, bb, excluded):
                robot_world += 1
                touching.add(_name(m, a if robot[a] else b))
    for p in range(m.npair):
        a, b = int(m.pair_geom1[p]), int(m.pair_geom2[p])
        if robot[a] and robot[b]:
            robot_robot += 1
            example = example or (_name(m, a), _name(m, b))
        elif robot[a] or robot[b]:
            robot_world += 1
            touching.add(_name(m, a if robot[a] else b))
    return {
        "robot_world_pairs": robot_world,
        "robot_robot_pairs": robot_robot,
        "robot_geoms_touching_world": sorted(touching),
        "robot_robot_example": None if example is None else list(example),
    }


def floor_only(m: mujoco.MjModel, torso_id: int, mjcf: Path | None = None):
    """``(model, info)``: ``m`` with only robot-world contacts (a new model when explicit
    robot-robot ``<pair>``s had to be dropped, recompiled from ``mjcf`` through
    ``mujoco.MjSpec``; else ``m`` itself, its bitmasks rewritten).

    A robot geom that could touch some world geom keeps exactly one collision bit,
    :data:`FLOOR_BIT`, in its ``conaffinity`` (``contype`` 0), so no two robot geoms pass
    MuJoCo's filter; a world geom that could touch the robot gains that bit in its
    ``contype`` (and loses it from ``conaffinity``), so world-world pairs stay as they were.
    Geoms that could touch nothing keep 0/0. ``info`` counts what was removed and, should
    the bitmasks now let through a robot-world pair the model did not have (possible only
    where the model's own masks separated some robot geoms from some world geoms), how many.
    """
    before = contact_pairs(m, torso_id)
    robot = robot_geoms(m, torso_id)
    explicit_rr = [
        (_name(m, int(m.pair_geom1[p])), _name(m, int(m.pair_geom2[p])))
        for p in range(m.npair)
        if robot[m.pair_geom1[p]] and robot[m.pair_geom2[p]]
    ]
    if explicit_rr:
        if mjcf is None:
            raise ValueError("dropping explicit robot-robot <pair>s needs the MJCF path")
        spec = mujoco.MjSpec.from_file(str(mjcf))
        drop = {tuple(sorted(p)) for p in explicit_rr}
        for pair in list(spec.pairs):
            if tuple(sorted((pair.geomname1, pair.geomname2))) in drop:
                spec.delete(pair)
        m = spec.compile()
        robot = robot_geoms(m, torso_id)
    world = ~robot
    meets = np.zeros(m.ngeom, bool)  # robot geom that can touch some world geom, or vice versa
    excluded = _excluded(m)
    old_pairs = set()
    for a in np.flatnonzero(robot):
        for b in np.flatnonzero(world):
            ok = _passes(m, a, b) and not _body_pair_filtered(
                m, int(m.geom_bodyid[a]), int(m.geom_bodyid[b]), excluded
            )
            if ok:
                meets[a] = meets[b] = True
                old_pairs.add((int(a), int(b)))
    ct = np.asarray(m.geom_contype).copy()
    ca = np.asarray(m.geom_conaffinity).copy()
    for g in range(m.ngeom):
        if robot[g]:
            ct[g], ca[g] = 0, (FLOOR_BIT if meets[g] else 0)
        elif meets[g]:
            ct[g], ca[g] = ct[g] | FLOOR_BIT, ca[g] & ~FLOOR_BIT
    m.geom_contype[:] = ct
    m.geom_conaffinity[:] = ca
    added = 0
    for a in np.flatnonzero(robot & meets):
        for b in np.flatnonzero(world & meets):
            if (int(a), int(b)) not in old_pairs and not _body_pair_filtered(
                m, int(m.geom_bodyid[a]), int(m.geom_bodyid[b]), excluded
            ):
                added += 1
    after = contact_pairs(m, torso_id)
    info = {
        "robot_robot_pairs_removed": before["robot_robot_pairs"] - after["robot_robot_pairs"],
        "explicit_pairs_removed": len(explicit_rr),
        "robot_world_pairs": after["robot_world_pairs"],
        "robot_world_pairs_added": added,
    }
    return m, info


#: The most contacts MuJoCo Warp's narrowphase makes between a plane and one geom of each type
#: (its ``plane_sphere`` ... ``plane_box`` kernels: a box's 8 corners, a cylinder's 4 rim
#: points, a capsule's 2 end caps). Meshes and other types have no such small bound.
PLANE_CONTACTS = {
    mujoco.mjtGeom.mjGEOM_SPHERE: 1,
    mujoco.mjtGeom.mjGEOM_CAPSULE: 2,
    mujoco.mjtGeom.mjGEOM_ELLIPSOID: 1,
    mujoco.mjtGeom.mjGEOM_CYLINDER: 4,
    mujoco.mjtGeom.mjGEOM_BOX: 8,
}


def _rows_per_contact(m: mujoco.MjModel, a: int, b: int) -> int:
    """Constraint rows of one contact between geoms a and b: its condim (the pair's larger,
    MuJoCo's rule without priorities) as a pyramidal cone's 2 (condim - 1) edges, or condim
    rows of an elliptic cone; a frictionless contact is 1 row either way."""
    condim = int(max(m.geom_condim[a], m.geom_condim[b]))
    if condim == 1:
        return 1
    return 2 * (condim - 1) if m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL else condim


def other_rows(m: mujoco.MjModel) -> int:
    """Constraint rows besides contacts that can be active at once: every limited joint and
    tendon, every dof with friction loss, every equality's rows (connect 3, weld 6, else 1)."""
    eq_rows = {mujoco.mjtEq.mjEQ_CONNECT: 3, mujoco.mjtEq.mjEQ_WELD: 6}
    rows = int(np.count_nonzero(m.jnt_limited)) + int(np.count_nonzero(m.tendon_limited))
    rows += int(np.count_nonzero(np.asarray(m.dof_frictionloss) > 0))
    rows += sum(eq_rows.get(int(t), 1) for t in m.eq_type)
    return rows


def warp_contact_bound(m: mujoco.MjModel, torso_id: int) -> tuple[int, int] | None:
    """``(contacts, rows)``: the most contacts and constraint rows one world of ``m`` can hold
    in MuJoCo Warp, whatever the robot does (a fall included), where that is small and known:
    every candidate pair joins a robot geom of a type in :data:`PLANE_CONTACTS` to a world
    plane, and no robot geom may touch another. None otherwise (robot-robot pairs, meshes,
    heightfields or boxes in the world): the caller then sizes from a measurement."""
    if contact_pairs(m, torso_id)["robot_robot_pairs"]:
        return None
    robot = robot_geoms(m, torso_id)
    excluded = _excluded(m)
    plane = mujoco.mjtGeom.mjGEOM_PLANE
    contacts, rows = 0, 0
    pairs = [
        (a, b)
        for a in np.flatnonzero(robot)
        for b in np.flatnonzero(~robot)
        if _passes(m, int(a), int(b))
        and not _body_pair_filtered(m, int(m.geom_bodyid[a]), int(m.geom_bodyid[b]), excluded)
    ]
    pairs += [
        (int(m.pair_geom1[p]), int(m.pair_geom2[p]))
        if robot[m.pair_geom1[p]]
        else (int(m.pair_geom2[p]), int(m.pair_geom1[p]))
        for p in range(m.npair)
    ]
    for a, b in pairs:
        n = PLANE_CONTACTS.get(int(m.geom_type[a]))
        if int(m.geom_type[b]) != plane or n is None:
            return None
        contacts += n
        rows += n * _rows_per_contact(m, int(a), int(b))
    return contacts, rows + other_rows(m)
