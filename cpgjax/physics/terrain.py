"""Rough ground: a heightfield of random bumps around the robot's path (beyond the paper).

The paper's gaits walk on flat ground (section 3). ``--terrain rough:H`` puts them on uneven
ground: a MuJoCo heightfield (``hfield``) whose vertex heights are drawn uniformly in
``[0, H]`` metres (``rough:0.03`` is bumps of up to 3 cm), on a grid of :data:`CELL` m,
covering :data:`FIELD_BACK` m behind the robot's start to :data:`FIELD_FRONT` m ahead of it
along its forward axis and :data:`FIELD_SIDE` m to either side. The floor plane stays (the
ground beyond the field); the ground is level (height 0) under each robot geom that is within
H + :data:`PAD_MARGIN` of the floor at the start, so every episode starts from the keyframe
standing as on the flat floor, and the first steps land on bumps. docs/design.md §9.

Why a heightfield and not a field of low boxes: every collision pair costs MJX-JAX contacts
in every step, touching or not (:mod:`cpgjax.physics.contacts`). A heightfield is one geom:
each robot geom that may touch the ground adds one pair of at most 4 contacts, whatever the
field's size, and MJX-JAX, MuJoCo Warp and C MuJoCo all collide a heightfield with spheres,
capsules and boxes (the robots' contact geoms). A field of N boxes adds N pairs per robot
geom (1-4 contacts each).

Spec syntax (``--terrain``): ``flat`` (the robot's own model, the default) or
``rough:H[:SEED]`` with H the largest bump height in metres (0 < H <= :data:`MAX_HEIGHT`) and
SEED a non-negative integer (default 0) that draws the heights: the same spec gives the same
ground. Parsing needs neither MuJoCo nor JAX (:func:`parse_terrain`), so a run's settings are
checked before the library loads; :func:`terrain_model` builds the ``MjModel`` that an
:class:`~cpgjax.physics.engine.Engine` takes as ``model=``.

The model is the robot's MJCF recompiled through ``mujoco.MjSpec`` with one static body
(``terrain``, massless, appended last) carrying the heightfield geom: every body and geom id of
the robot's model is unchanged (``[[feet]]``, the torso), ``nbody`` grows by one (draw
randomised physics for ``engine.model.nbody`` bodies), and the robot's contact bitmasks (e.g.
``contacts = "floor"``) and the floor's friction and solver settings carry over to the
heightfield.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: Terrain kinds: the robot's own floor, or random bumps.
KINDS = ("flat", "rough")
EXAMPLE = "rough:0.03"
#: Grid spacing of the heightfield (m).
CELL = 0.1
#: Extent of the field from the start (m): behind, ahead along the forward axis, to each side.
FIELD_BACK = 2.0
FIELD_FRONT = 10.0
FIELD_SIDE = 3.0
#: Depth of the heightfield's base below the floor (m): MuJoCo's prisms need a bottom.
BASE_DEPTH = 0.05
#: The highest bumps accepted (m): ground that rough is a different task for these robots.
MAX_HEIGHT = 0.2
#: Margin (m) around each of the robot's contacts at the start kept level.
PAD_MARGIN = 0.05
#: Name of the heightfield asset, its geom and its body in the model.
NAME = "terrain"


class Terrain(NamedTuple):
    """A terrain: ``kind`` ``"flat"`` or ``"rough"``, ``height`` the largest bump (m),
    ``seed`` the draw of the heights."""

    kind: str = "flat"
    height: float = 0.0
    seed: int = 0

    @property
    def is_flat(self) -> bool:
        return self.kind == "flat"


def _bad(text: str, why: str) -> ValueError:
    return ValueError(
        f"terrain {text!r}: {why}; write flat or rough:HEIGHT[:SEED] with HEIGHT in metres "
        f"(e.g. {EXAMPLE} for bumps of up to 3 cm)"
    )


def parse_terrain(text: str | None) -> Terrain:
    """``flat`` / ``rough:H[:SEED]`` -> :class:`Terrain`; None is flat. Refuses, in one line
    naming the fix, an unknown kind, a height that is not a number in (0, MAX_HEIGHT] metres
    and a seed that is not a non-negative integer."""
    if text is None:
        return Terrain()
    if not isinstance(text, str):
        raise ValueError(f"terrain must be a string like flat or {EXAMPLE}, got {text!r}")
    parts = text.strip().split(":")
    kind = parts[0].strip().lower()
    if kind not in KINDS:
        raise _bad(text, f"unknown kind {parts[0].strip()!r} (kinds: {', '.join(KINDS)})")
    if kind == "flat":
        if len(parts) > 1:
            raise _bad(text, "flat takes no height")
        return Terrain()
    if len(parts) not in (2, 3):
        raise _bad(text, "rough needs a height")
    try:
        height = float(parts[1])
    except ValueError:
        raise _bad(text, f"the height {parts[1].strip()!r} is not a number") from None
    if not (math.isfinite(height) and 0 < height <= MAX_HEIGHT):
        raise _bad(text, f"the height must be in (0, {MAX_HEIGHT:g}] m, got {parts[1].strip()}")
    seed = 0
    if len(parts) == 3:
        s = parts[2].strip()
        if not s.isdigit():
            raise _bad(text, f"the seed {s!r} is not a non-negative integer")
        seed = int(s)
    return Terrain("rough", height, seed)


def format_terrain(terrain: Terrain) -> str:
    """The canonical text of a terrain (``flat``, ``rough:0.03``, ``rough:0.03:2``)."""
    if terrain.is_flat:
        return "flat"
    seed = f":{terrain.seed}" if terrain.seed else ""
    return f"rough:{terrain.height:g}{seed}"


def canonical(text: str | None) -> str:
    """The canonical text of a terrain spec (equal grounds, equal text)."""
    return format_terrain(parse_terrain(text))


# --- the heightfield -------------------------------------------------------------------------


class Grid(NamedTuple):
    """Where the heightfield lies: centre (x, y) and yaw (rad) of its geom, its half-sizes
    (m), its vertex counts, and the heights (nrow, ncol) in metres (row = the field's y)."""

    centre: tuple[float, float]
    yaw: float
    half_x: float
    half_y: float
    nrow: int
    ncol: int
    heights: np.ndarray  # (nrow, ncol), m


def footprint(robot, reach: float) -> np.ndarray:
    """(K, 3) ``x, y, r``: the robot's collidable geoms whose lowest point is within
    ``reach`` m of the floor at the start pose, their positions and bounding radii (m)."""
    import mujoco

    from cpgjax.physics.contacts import robot_geoms

    m = robot.model
    d = robot.make_data()
    mujoco.mj_kinematics(m, d)
    rbound = np.asarray(m.geom_rbound)
    pos = np.asarray(d.geom_xpos)
    mine = robot_geoms(m, robot.torso_body_id)
    touch = mine & ((np.asarray(m.geom_contype) | np.asarray(m.geom_conaffinity)) != 0)
    low = pos[:, 2] - rbound <= reach
    sel = touch & low
    return np.column_stack([pos[sel, :2], rbound[sel]])


def grid(terrain: Terrain, start_xy, forward_axis, spots) -> Grid:
    """The heightfield of a rough terrain: heights uniform in ``[0, height]`` drawn from
    ``numpy.random.default_rng(seed)``, the ground level within ``r`` of each of the
    ``spots`` ``(x, y, r)`` (the robot's contacts at the start, :func:`footprint`); the field
    is aligned with the horizontal forward axis and placed from ``start_xy``."""
    f = np.asarray(forward_axis, np.float64)[:2]
    yaw = float(math.atan2(f[1], f[0]))
    half_x = 0.5 * (FIELD_BACK + FIELD_FRONT)
    half_y = FIELD_SIDE
    ncol = int(round(2 * half_x / CELL)) + 1
    nrow = int(round(2 * half_y / CELL)) + 1
    shift = 0.5 * (FIELD_FRONT - FIELD_BACK)  # the field's centre ahead of the start
    cx = float(start_xy[0]) + shift * math.cos(yaw)
    cy = float(start_xy[1]) + shift * math.sin(yaw)
    rng = np.random.default_rng(int(terrain.seed))
    heights = rng.uniform(0.0, float(terrain.height), size=(nrow, ncol))
    # world positions of the vertices
    u = np.linspace(-half_x, half_x, ncol)[None, :]
    v = np.linspace(-half_y, half_y, nrow)[:, None]
    wx = cx + u * math.cos(yaw) - v * math.sin(yaw)
    wy = cy + u * math.sin(yaw) + v * math.cos(yaw)
    # every cell that reaches within r of a spot is level: its vertices lie within one cell
    # diagonal of that disc
    for x, y, r in np.asarray(spots, np.float64).reshape(-1, 3):
        heights[np.hypot(wx - x, wy - y) <= r + PAD_MARGIN + math.sqrt(2.0) * CELL] = 0.0
    heights[0, 0] = 0.0  # keeps MuJoCo's elevation range [0, height] exact
    heights[-1, -1] = float(terrain.height)
    return Grid((cx, cy), yaw, half_x, half_y, nrow, ncol, heights)


def _floor_geom(model) -> int:
    """The world's floor: its first plane geom that the robot may touch."""
    import mujoco

    world = np.asarray(model.geom_bodyid) == 0
    plane = np.asarray(model.geom_type) == int(mujoco.mjtGeom.mjGEOM_PLANE)
    collides = (np.asarray(model.geom_contype) | np.asarray(model.geom_conaffinity)) != 0
    ids = np.flatnonzero(world & plane & collides)
    if not ids.size:
        raise ValueError(
            "rough terrain needs the robot's MJCF to have a floor (a plane geom of the "
            "worldbody that collides); use --terrain flat"
        )
    return int(ids[0])


def copy_contact_settings(geom, model, index: int) -> None:
    """Give the MjSpec geom ``geom`` the contact settings of geom ``index`` of ``model``
    (collision masks, condim, priority, friction, solver parameters, margin and gap), so a
    heightfield collides as the floor it replaces."""
    geom.contype = int(model.geom_contype[index])
    geom.conaffinity = int(model.geom_conaffinity[index])
    geom.condim = int(model.geom_condim[index])
    geom.priority = int(model.geom_priority[index])
    geom.friction = np.asarray(model.geom_friction[index], np.float64)
    geom.solref = np.asarray(model.geom_solref[index], np.float64)
    geom.solimp = np.asarray(model.geom_solimp[index], np.float64)
    geom.margin = float(model.geom_margin[index])
    geom.gap = float(model.geom_gap[index])


def terrain_model(robot, terrain: Terrain | str | None):
    """The ``MjModel`` of ``robot`` on ``terrain`` (a :class:`Terrain` or its text): the
    robot's own model for flat ground, else its MJCF with the heightfield of :func:`grid`
    (module docstring). Deterministic in the terrain's seed."""
    import mujoco

    from cpgjax.physics.contacts import robot_geoms

    t = terrain if isinstance(terrain, Terrain) else parse_terrain(terrain)
    if t.is_flat:
        return robot.model
    if robot.mjcf_path is None:
        raise ValueError(f"robot {robot.name!r} has no MJCF path to build rough terrain from")
    base = robot.model
    floor = _floor_geom(base)
    spots = footprint(robot, float(t.height) + PAD_MARGIN)
    g = grid(t, robot.qpos0[:2], robot.forward_axis, spots)
    spec = mujoco.MjSpec.from_file(str(robot.mjcf_path))
    if robot.contacts == "floor":  # the robot-robot <pair>s its model dropped
        mine = robot_geoms(base, robot.torso_body_id)
        names = {mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_GEOM, i) for i in np.flatnonzero(mine)}
        for pair in list(spec.pairs):
            if pair.geomname1 in names and pair.geomname2 in names:
                spec.delete(pair)
    spec.add_hfield(
        name=NAME,
        nrow=g.nrow,
        ncol=g.ncol,
        size=[g.half_x, g.half_y, float(t.height), BASE_DEPTH],
        userdata=(g.heights / float(t.height)).ravel().tolist(),
    )
    body = spec.worldbody.add_body(name=NAME)
    half = 0.5 * g.yaw
    geom = body.add_geom(
        name=NAME,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname=NAME,
        pos=[g.centre[0], g.centre[1], 0.0],
        quat=[math.cos(half), 0.0, 0.0, math.sin(half)],
        rgba=[0.45, 0.42, 0.38, 1.0],
        density=0.0,  # static: no mass for randomised physics to scale
    )
    copy_contact_settings(geom, base, floor)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ValueError(f"MuJoCo cannot build terrain {format_terrain(t)!r}: {exc}") from None
    n = base.ngeom
    same = (
        model.ngeom == n + 1
        and model.nbody == base.nbody + 1
        and (model.nq, model.nv, model.nu, model.na) == (base.nq, base.nv, base.nu, base.na)
        and np.array_equal(np.asarray(model.geom_bodyid)[:n], np.asarray(base.geom_bodyid))
    )
    if not same:
        raise ValueError(
            f"robot {robot.name!r}: its MJCF recompiled with the terrain does not match its "
            "model (was the model edited after loading?)"
        )
    model.geom_contype[:n] = base.geom_contype
    model.geom_conaffinity[:n] = base.geom_conaffinity
    model.opt.timestep = base.opt.timestep
    return model


def ground_height(model, x, y):
    """Height (m) of the ground under points (x, y) of ``model`` (NumPy arrays): a downward
    ray from 1 m up onto the world's geoms, the floor and the heightfield, with the robot's
    free joint moved 100 m below ground out of the way."""
    import mujoco

    x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
    d = mujoco.MjData(model)
    d.qpos[2] = -100.0  # the free joint's height: the robot is the root body's subtree
    mujoco.mj_kinematics(model, d)
    out = np.empty(x.shape)
    geomid = np.zeros(1, np.int32)
    down = np.array([0.0, 0.0, -1.0])
    top = 1.0
    for i, (px, py) in enumerate(zip(x.ravel(), y.ravel(), strict=True)):
        dist = mujoco.mj_ray(model, d, np.array([px, py, top]), down, None, 1, -1, geomid)
        out.flat[i] = top - dist if dist >= 0 else np.nan
    return out
