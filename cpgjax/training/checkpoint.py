"""Checkpoints of a batch of learning runs, with orbax-checkpoint.

A checkpoint directory holds one orbax step per saved trial (``<dir>/<trial>/``) with the
learner states (a pytree of arrays over runs), the per-run PRNG keys and the trial
histories, plus ``run.json`` naming the config and the runs, so a mismatched resume is
refused with a clear message instead of silently mixing two experiments. orbax writes each
step to a temporary directory and renames it on completion, so an interrupted save never
leaves a half-written step behind; older steps are pruned (``max_to_keep``).

``digests.json`` holds the SHA-256 of every file of every kept step, written (atomically) once
orbax has finished the step. A resume checks the latest step against it *before* orbax reads
it, so a corrupted step is refused with one clear message (orbax's own failure on corrupt data
surfaces from its background threads, after the fact, as a cascade of tracebacks).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import jax
import numpy as np

from cpgjax.io import atomic_write_text

#: The per-trial histories of a batch of runs, each (trials, runs): the one list, used by the
#: trainer (what it records) and here (what a checkpoint holds).
HISTORY_KEYS = ("mean_return", "accepted", "delta", "value", "stopped")
#: Those of them that are boolean.
BOOL_HISTORY_KEYS = ("accepted", "stopped")
DIGESTS = "digests.json"


def step_digest(step_dir: Path) -> dict[str, str]:
    """{relative path: sha256} of every file of an orbax step directory."""
    return {
        str(p.relative_to(step_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(step_dir.rglob("*"))
        if p.is_file()
    }


def _manager(directory: Path, max_to_keep: int = 3):
    import orbax.checkpoint as ocp

    return ocp.CheckpointManager(
        directory.resolve(),
        options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True),
    )


def save_pytree(path: str | Path, tree) -> None:
    """Save a pytree of arrays to ``path`` (a new directory) with orbax."""
    import orbax.checkpoint as ocp

    with ocp.StandardCheckpointer() as ckptr:
        ckptr.save(Path(path).resolve(), tree)


def load_pytree(path: str | Path, like):
    """Restore a pytree saved by :func:`save_pytree` into the structure of ``like``."""
    import orbax.checkpoint as ocp

    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    with ocp.StandardCheckpointer() as ckptr:
        return ckptr.restore(Path(path).resolve(), abstract)


class RunCheckpointer:
    """Saves and restores (trial, learner states, keys, histories) of a batch of runs."""

    def __init__(self, directory: str | Path, config, runs: list[dict], max_to_keep: int = 3):
        self.dir = Path(directory)
        self.meta = {"config": config.to_dict(), "runs": runs}
        meta_path = self.dir / "run.json"
        if meta_path.exists():
            try:
                old = json.loads(meta_path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ValueError(
                    f"checkpoint metadata {meta_path} is unreadable ({exc}); remove the "
                    "directory or choose another --out"
                ) from None
            old = _with_new_defaults(old)
            if old != json.loads(json.dumps(self.meta)):
                raise _another_run(self.dir, old, json.loads(json.dumps(self.meta)))
        else:
            self.dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(meta_path, json.dumps(self.meta, indent=2))
        self.manager = _manager(self.dir / "steps", max_to_keep)

    def save(self, trial: int, states, keys, history: dict, physics_steps: int) -> None:
        import orbax.checkpoint as ocp

        n_runs = len(self.meta["runs"])
        hist = {
            k: np.asarray(history[k], np.float64).reshape(len(history[k]), n_runs)
            for k in HISTORY_KEYS
        }
        tree = _pack(
            {
                "states": states,
                "keys": keys,
                "history": hist,
                "physics_steps": np.asarray(physics_steps, np.int64),
            }
        )
        self.manager.save(trial, args=ocp.args.StandardSave(tree), force=True)
        self.manager.wait_until_finished()
        digests = self._digests()
        digests[str(trial)] = step_digest(self.dir / "steps" / str(trial))
        kept = {str(s) for s in self.manager.all_steps()}
        digests = {k: v for k, v in digests.items() if k in kept}
        atomic_write_text(self.dir / DIGESTS, json.dumps(digests, indent=1))

    def _digests(self) -> dict:
        try:
            return json.loads((self.dir / DIGESTS).read_text())
        except (OSError, ValueError):  # none yet, or unreadable: verify nothing
            return {}

    def verify(self, step: int) -> None:
        """Refuse a step whose files differ from the digests written when it was saved."""
        want = self._digests().get(str(step))
        if want is None:  # saved before digests existed, or killed before they were written
            return
        step_dir = self.dir / "steps" / str(step)
        have = step_digest(step_dir)
        bad = sorted(k for k in want if have.get(k) != want[k])
        if bad:
            what = "missing" if bad[0] not in have else "changed since it was written"
            raise ValueError(
                f"checkpoint {step_dir} is corrupt or incomplete ({bad[0]} {what}); delete that "
                "directory to resume from the previous step"
            )

    def latest_trial(self) -> int | None:
        return self.manager.latest_step()

    def restore_latest(self, states_like, keys_like):
        """(trial, states, keys, history lists, physics_steps) of the latest step, or None."""
        import orbax.checkpoint as ocp

        step = self.manager.latest_step()
        if step is None:
            return None
        self.verify(step)
        n_runs = len(self.meta["runs"])
        like = {
            "states": states_like,
            "keys": keys_like,
            "history": {k: np.zeros((step, n_runs)) for k in HISTORY_KEYS},
            "physics_steps": np.asarray(0, np.int64),
        }
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _pack(like))
        try:
            packed = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
            tree = _unpack(packed, like)
        except Exception as exc:  # orbax raises many types for a corrupt or foreign step
            detail = " ".join(str(exc).split())[:160]
            raise ValueError(
                f"checkpoint {self.dir / 'steps' / str(step)} is corrupt or incomplete; delete "
                f"that directory to resume from the previous step ({type(exc).__name__}: "
                f"{detail})"
            ) from None
        hist = {
            k: [
                np.asarray(row, np.bool_ if k in BOOL_HISTORY_KEYS else np.float64)
                for row in np.asarray(tree["history"][k])
            ]
            for k in HISTORY_KEYS
        }
        return step, tree["states"], tree["keys"], hist, int(tree["physics_steps"])

    def close(self) -> None:
        self.manager.close()


def _with_new_defaults(meta: dict) -> dict:
    """Stored metadata with the config fields it predates (added to :class:`TrainConfig`
    after it was written, e.g. ``learn_frequency``) set to their defaults, which is what such
    a run used; so a run checkpointed by an older version still resumes."""
    import dataclasses

    from cpgjax.training.config import TrainConfig

    cfg = meta.get("config") if isinstance(meta, dict) else None
    if not isinstance(cfg, dict):
        return meta
    defaults = {
        f.name: f.default
        for f in dataclasses.fields(TrainConfig)
        if f.default is not dataclasses.MISSING and f.name not in cfg
    }
    return {**meta, "config": {**cfg, **defaults}}


def _another_run(directory: Path, old: dict, new: dict) -> ValueError:
    """The refusal of a checkpoint of other settings, naming the settings that differ as the
    user sets them (a config field as its CLI flag when printed by the CLI: ``--learner power
    there vs enac now``; :func:`_differences`)."""
    from cpgjax.training.config import ConfigError

    diffs = _differences(old, new)

    def render(name):
        shown = [f"{name(f[7:]) if f.startswith('config.') else f}{d}" for f, d in diffs]
        more = f"; and {len(shown) - 3} more" if len(shown) > 3 else ""
        return (
            f"checkpoints in {directory} belong to another run ({'; '.join(shown[:3])}{more}); "
            "use a new --out directory or the same settings"
        )

    return ConfigError(render)


def _shown(value) -> str:
    """A setting's value as the user writes it (``enac``, ``0.1``; ``not set`` for None)."""
    if value is None:
        return "not set"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


#: Config fields whose difference follows from another's: a learner's own hyperparameters
#: are filled with that learner's defaults (TrainConfig.resolved), so with another learner
#: they differ although the user set none of them.
_LEARNER_DERIVED = ("lr", "sigma", "feature", "ridge", "baseline", "memory", "transform")


def _differences(old: dict, new: dict) -> list[tuple[str, str]]:
    """``(setting, " <value there> there vs <value now> now")`` of every setting in which two
    checkpoint metadata differ: config fields (``config.<field>``) in :class:`TrainConfig`'s
    order, less those that only follow from another learner; then the runs' seeds; then any
    other run setting; else the first difference as stored."""
    import dataclasses

    from cpgjax.training.config import TrainConfig

    def pair(a, b) -> str:
        return f" {_shown(a)} there vs {_shown(b)} now"

    oc, nc = old.get("config") or {}, new.get("config") or {}
    changed = [f.name for f in dataclasses.fields(TrainConfig) if oc.get(f.name) != nc.get(f.name)]
    if "learner" in changed:
        changed = [f for f in changed if f not in _LEARNER_DERIVED]
    out = [(f"config.{f}", pair(oc.get(f), nc.get(f))) for f in changed]
    old_runs, new_runs = old.get("runs") or [], new.get("runs") or []
    seeds = [", ".join(str(r.get("seed")) for r in runs) for runs in (old_runs, new_runs)]
    if seeds[0] != seeds[1]:
        out.append(("seeds", f" {seeds[0]} there vs {seeds[1]} now"))
    elif not out:
        for a, b in zip(old_runs, new_runs, strict=True):
            for k in sorted(set(a) | set(b)):
                if a.get(k) != b.get(k):
                    out.append((f"seed {a.get('seed')}'s {k}", pair(a.get(k), b.get(k))))
    if not out and old != new:
        out.append((_first_difference(old, new), ""))
    return out


def _first_difference(a, b, path="") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} entries there vs {len(b)} now"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if x != y:
                return _first_difference(x, y, f"{path}[{i}]")
    return f"{path}: {a!r} there vs {b!r} now"


def _pack(tree) -> dict:
    """Flatten a pytree to ``{index: leaf}`` without zero-size leaves (orbax refuses them;
    e.g. PoWER's empty importance memory). :func:`_unpack` restores them from ``like``."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {f"{i:04d}": leaf for i, leaf in enumerate(leaves) if np.size(leaf) > 0}


def _unpack(packed: dict, like):
    leaves, treedef = jax.tree_util.tree_flatten(like)
    out = [packed.get(f"{i:04d}", leaf) for i, leaf in enumerate(leaves)]
    return jax.tree_util.tree_unflatten(treedef, out)
