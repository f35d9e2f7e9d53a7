"""Spread the MJX rollout's batch over every device: one ``'batch'`` mesh axis.

Every rollout of :meth:`cpgjax.physics.engine.Engine.rollout` is independent (no cross-world
collective), so multi-device is plain data parallelism: the flattened run axis (rollouts x
seeds x hyperparameters, whatever leading axes ``thetas`` has) is split in equal slices, one
per device, with ``jax.sharding``:

* a 1-D :class:`jax.sharding.Mesh` over the devices, axis name ``'batch'``;
* the inputs placed with ``NamedSharding(mesh, PartitionSpec('batch'))`` (leading axis split,
  the rest whole) and the jitted episode function re-jitted with that sharding for its inputs
  and every output (all outputs have the batch as their leading axis);
* the batch padded to a multiple of the device count by repeating the last row (a valid
  theta, so the padding cannot diverge or produce NaNs), the padding stripped afterwards.

The model and the initial state are closed-over constants, so XLA replicates them on every
device; nothing is communicated during the episode. On one device this is the plain path.

The sharded function is built from the pure episode (:func:`sharded_episodes` takes any
function of one theta, e.g. :func:`cpgjax.physics.episode.mjx_episode` closed over
:meth:`Engine.episode_parts`), never from an engine's internals. Use it as
``Engine(robot, "mjx", shard=True)`` (then :meth:`Engine.rollout` shards) or as a function,
:func:`sharded_rollout` ``(engine, thetas)`` (compiled once per engine, record flag and
device set). The native backend is already parallel over C threads and is not sharded.

Try it on a CPU-only machine by faking devices before JAX initialises::

    XLA_FLAGS=--xla_force_host_platform_device_count=4 python -c "..."

Multi-host recipe (several GPU hosts, one process per host; untested here, as no multi-host
machine was available):

1. On every host, before any other JAX call::

       import jax
       jax.distributed.initialize()  # Slurm/Open MPI/TPU: detected; else pass
       # coordinator_address="host0:1234", num_processes=N, process_id=i

   ``jax.devices()`` then lists the devices of all hosts; ``jax.local_devices()`` this
   host's.
2. Every process runs the same program with the **same global** ``thetas`` (the learners are
   deterministic given their seed, so replicated learner state stays identical). The mesh
   here is built over ``jax.devices()`` (global); :func:`place` builds the global array with
   ``jax.make_array_from_callback``, each process filling only its addressable shards.
3. Results are gathered to every host with
   ``jax.experimental.multihost_utils.process_allgather`` (:func:`gather`), so the learner
   update that follows sees the whole batch on every host.
4. Keep the global batch a multiple of the global device count to avoid wasted padding.
"""

from __future__ import annotations

from functools import partial

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from cpgjax.physics.episode import mjx_episode

AXIS = "batch"


def batch_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``'batch'`` over ``devices`` (default: every device, all hosts)."""
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("no devices to shard over")
    return Mesh(np.asarray(devices), (AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over ``'batch'``, every other axis whole."""
    return NamedSharding(mesh, PartitionSpec(AXIS))


def pad_rows(x: np.ndarray, multiple: int) -> tuple[np.ndarray, int]:
    """Pad the leading axis of ``x`` up to a multiple of ``multiple`` by repeating its last
    row; returns the padded array and the original length."""
    n = x.shape[0]
    if n == 0:
        raise ValueError("cannot shard an empty batch")
    extra = (-n) % multiple
    if extra:
        x = np.concatenate([x, np.repeat(x[-1:], extra, axis=0)], axis=0)
    return x, n


def place(x: np.ndarray, sharding: NamedSharding) -> jax.Array:
    """A global array sharded by ``sharding`` from a host array every process holds whole."""
    if jax.process_count() == 1:
        return jax.device_put(x, sharding)
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


def gather(tree):
    """Host numpy copies of (possibly multi-host) global arrays."""
    if jax.process_count() == 1:
        return jax.tree_util.tree_map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))


def shard_fn(fn, mesh: Mesh):
    """``fn`` (a function of a (B, ...) batch whose outputs all lead with B) re-jitted with its
    input and every output split over the mesh's ``'batch'`` axis."""
    sharding = batch_sharding(mesh)
    return jax.jit(fn, in_shardings=sharding, out_shardings=sharding)


def shard_call(sharded, mesh: Mesh, thetas):
    """Call a :func:`shard_fn` function on a host batch: pad, place, run, gather, strip."""
    x, n = pad_rows(np.asarray(thetas), mesh.size)
    out = sharded(place(x, batch_sharding(mesh)))
    return jax.tree_util.tree_map(lambda a: a[:n], gather(out))


def sharded_episodes(episode, mesh: Mesh):
    """``jit(vmap(episode))`` over a (B, ...) batch split over the mesh's ``'batch'`` axis;
    ``episode`` is a pure function of one rollout's input whose outputs are arrays (e.g.
    :func:`cpgjax.physics.episode.mjx_episode` with its spec, model and data closed over)."""
    return shard_fn(jax.vmap(episode), mesh)


def sharded_rollout(engine, thetas, *, record: bool = False, devices=None):
    """:meth:`Engine.rollout` of an MJX engine with the batch sharded over ``devices``
    (default: all). Same result shape (``thetas.shape[:-1]``) and values as the unsharded
    call up to float rounding. Built from :meth:`Engine.episode_parts` and cached with
    :meth:`Engine.cached`."""
    if engine.backend != "mjx":
        raise ValueError(
            f"sharded rollouts need the mjx backend (this engine is {engine.backend!r}; the "
            "native backend is parallel over C threads already)"
        )
    thetas = np.asarray(thetas, np.float32)
    if thetas.ndim == 0 or thetas.shape[-1] != engine.n_params:
        raise ValueError(
            f"thetas must have shape (..., {engine.n_params}), got {tuple(thetas.shape)}"
        )
    lead = thetas.shape[:-1]
    flat = thetas.reshape(-1, engine.n_params)
    mesh = batch_mesh(devices)

    def build():
        spec, mjx_model, data0 = engine.episode_parts()
        one = partial(mjx_episode, spec, mjx_model, data0, record=record)
        return sharded_episodes(lambda theta: one(theta)._replace(final=None), mesh)

    key = ("mjx-sharded", record, tuple(int(d.id) for d in mesh.devices.flat))
    fn = engine.cached(key, build)
    res = engine.finish(shard_call(fn, mesh, flat))
    return jax.tree_util.tree_map(lambda x: np.asarray(x).reshape(lead + x.shape[1:]), res)
