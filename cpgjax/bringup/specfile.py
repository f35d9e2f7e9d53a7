"""Writing robot.toml files: a new spec (``cpgjax robot new``) and fitted values written into an
existing one (``cpgjax robot fit``), with tomlkit, which keeps a file's comments, order and
layout when it edits it. Reading and checking a spec is :mod:`cpgjax.physics.spec`."""

from __future__ import annotations

from pathlib import Path

import tomlkit

from cpgjax.io import atomic_write_text

#: Decimals written for fitted joint values (rad) and for the settled start state; ``robot
#: fit`` verifies the values rounded so, so the written spec is the verified robot exactly.
JOINT_DECIMALS = 4
STATE_DECIMALS = 6

_TOP_COMMENTS = {
    "mjcf": "relative to this file",
    "keyframe": "the episode starts here ([start], once fitted, is the settled pose)",
    "torso_body": "the free-joint root; rewards read its pose",
    "forward_axis": "world direction of the forward distance D",
    "control_dt": "s; a whole multiple of the MJCF timestep",
    "contacts": '"floor": only robot-floor contacts (MJX); "model": the MJCF\'s own',
}


def _array(values, digits: int):
    arr = tomlkit.array()
    arr.extend(round(float(v), digits) + 0.0 for v in values)
    return arr


def new_spec_text(spec: dict, header: list[str]) -> str:
    """robot.toml text of an inferred spec (:func:`cpgjax.bringup.infer.infer_spec`), with
    ``header`` as comment lines on top and a comment on each field that needs one."""
    doc = tomlkit.document()
    for line in header:
        doc.add(tomlkit.comment(line))
    doc.add(tomlkit.nl())
    for key in (
        "name",
        "description",
        "mjcf",
        "keyframe",
        "torso_body",
        "forward_axis",
        "control_dt",
        "episode_seconds",
        "contacts",
    ):
        value = spec[key]
        item = _array(value, 6) if isinstance(value, list) else tomlkit.item(value)
        if key in _TOP_COMMENTS:
            item.comment(_TOP_COMMENTS[key])
        doc.add(key, item)
    doc.add(tomlkit.nl())
    gait = tomlkit.table()
    for k, v in spec["gait"].items():
        gait.add(k, v)
    doc.add("gait", gait)
    reward = tomlkit.table()
    reward.add("kind", spec["reward"]["kind"])
    reward["kind"].comment("distance only: r = exp(D/2) - 1")
    doc.add("reward", reward)
    doc.add("joints", _aot(spec["joints"]))
    if spec.get("feet"):
        doc.add("feet", _aot(spec["feet"]))
    return tomlkit.dumps(doc)


def _aot(entries: list[dict]):
    """An array of tables ([[name]] ...) of ``entries``, their keys in order."""
    aot = tomlkit.aot()
    for entry in entries:
        t = tomlkit.table()
        for k, v in entry.items():
            t.add(k, v)
        aot.append(t)
    return aot


def fitted_spec_text(
    text: str,
    joints: dict[str, dict[str, float]],
    *,
    start: dict | None = None,
    comment: list[str] = (),
    learner: dict | None = None,
) -> str:
    """``text`` (a robot.toml) with each ``[[joints]]`` entry named in ``joints`` given the
    values there (``offset``, ``scale``, ``phase``), the ``[start]`` table replaced by
    ``start`` (``qpos``, ``act``, ``from_keyframe``, ``seconds``), and
    ``comment`` lines added at the top (earlier fit lines are replaced); ``start=None``
    removes a ``[start]`` (the keyframe is the start); ``learner`` (``{"sigma": ...}``) sets
    those keys of ``[learner]``. Everything else, comments included, is kept."""
    doc = tomlkit.parse(text)
    seen = set()
    for entry in doc.get("joints", []):
        values = joints.get(str(entry.get("joint")))
        if values is None:
            continue
        seen.add(str(entry["joint"]))
        for key, v in values.items():
            entry[key] = round(float(v), JOINT_DECIMALS) + 0.0
    missing = sorted(set(joints) - seen)
    if missing:
        raise ValueError(f"joints {', '.join(missing)} are not in the spec's [[joints]]")
    if "start" in doc:
        del doc["start"]
    if start is not None:
        table = tomlkit.table()
        table.add(tomlkit.comment("the pose the robot settles into from its keyframe (robot fit)"))
        table.add("from_keyframe", str(start["from_keyframe"]))
        table.add("seconds", float(start["seconds"]))
        table.add("qpos", _array(start["qpos"], STATE_DECIMALS))
        if len(start.get("act", ())):
            table.add("act", _array(start["act"], STATE_DECIMALS))
        doc.add("start", table)
    if learner:
        if "learner" not in doc:
            table = tomlkit.table()
            table.add(tomlkit.comment("the learners' defaults for this robot (robot fit)"))
            doc.add("learner", table)
        for key, v in learner.items():
            doc["learner"][key] = float(v)
    out = tomlkit.dumps(doc)
    lines = out.splitlines()
    # drop earlier fit comments at the top, then put the new ones there
    k = 0
    while k < len(lines) and lines[k].startswith("# robot fit"):
        k += 1
    head = [f"# robot fit: {c}" for c in comment]
    return "\n".join(head + lines[k:]) + "\n"


def write_text(path: str | Path, text: str) -> Path:
    """Write a spec atomically (a reader never sees half a file)."""
    path = Path(path)
    atomic_write_text(path, text)
    return path
