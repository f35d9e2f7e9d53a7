"""Where the batches of a multi-batch job run, and running them on every device at once.

A job of several batches (``cpgjax paper``'s one batch per robot and learner, an arena, a
width study) can keep the accelerator and the host's cores busy at the same time. Each batch
is a :class:`Work`: its runs and a prediction of its wall time on each candidate physics
(:data:`cpgjax.physics.calibrate.CANDIDATES`, from the measured step models). :func:`plan`
assigns batches to devices (``"gpu"``: the best of MJX-JAX and MuJoCo Warp; ``"cpu"``: native
threads) longest first, each to the device that would finish it first, and then splits the
batch that ends last between both devices when that shortens the job (runs are independent:
a run's result does not depend on the batch it trained in). :func:`run_plan` runs each
device's queue in a thread of its own, so GPU batches and native batches train concurrently.

The step models are measured one candidate at a time. Run beside a GPU batch, whose host
threads feed the accelerator, a native batch takes longer than they predict, and every batch
pays a start (its engine, the learner's compilation) that a per-step model does not see: on
one H100 host the CPU batches took 2-3x their predictions. So a device's predictions in a
plan that keeps both devices busy go through a :class:`Correction` ``scale * t + offset_s``,
fitted (:func:`fit_correction`) to the predicted and measured times of the last such job on
the same machine and kept with the step models (:func:`recorded_corrections`,
:func:`record_corrections`): the first concurrent job on a machine runs uncorrected, the
next ones are predicted from it.

Results do not depend on the plan beyond the agreement between backends (MJX and native
MuJoCo agree to ~1e-5 m per episode; docs/design.md §5); on one backend a run is the same
bits whatever its batch.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import NamedTuple

#: Device of each candidate physics.
DEVICE_OF = {"native": "cpu", "mjx-jax": "gpu", "mjx-warp": "gpu"}
#: A split must shorten the predicted job by this fraction at least to be taken.
MIN_SPLIT_GAIN = 0.05


class Work(NamedTuple):
    """One batch of a job: ``n_runs`` runs, and ``seconds(candidate, n)`` the predicted wall
    time of ``n`` of them on a candidate physics."""

    name: str
    n_runs: int
    seconds: Callable[[str, int], float]


class Correction(NamedTuple):
    """A device's measured-against-predicted line in a concurrent job: ``scale * t +
    offset_s`` for a predicted ``t`` (identity by default)."""

    scale: float = 1.0
    offset_s: float = 0.0

    def __call__(self, seconds: float) -> float:
        return self.scale * float(seconds) + self.offset_s


#: Bounds of a fitted correction: a scale in [0.5, 10], an offset in [0, 600] s.
SCALE_RANGE = (0.5, 10.0)
OFFSET_RANGE = (0.0, 600.0)


def fit_correction(pairs) -> Correction:
    """The least-squares line ``measured = scale * predicted + offset_s`` through
    ``(predicted_s, measured_s)`` pairs of one device; one pair (or pairs of one prediction)
    gives the ratio alone. Bounded by :data:`SCALE_RANGE` and :data:`OFFSET_RANGE`."""
    import numpy as np

    pts = np.asarray([(float(p), float(m)) for p, m in pairs if p and m and p > 0], float)
    if len(pts) == 0:
        return Correction()
    x, y = pts[:, 0], pts[:, 1]
    if len(pts) == 1 or np.ptp(x) < 1e-9:
        scale, offset = float(np.sum(y) / np.sum(x)), 0.0
    else:
        scale, offset = (float(v) for v in np.polyfit(x, y, 1))
        if offset < OFFSET_RANGE[0]:  # the line through the origin instead
            scale, offset = float(np.dot(x, y) / np.dot(x, x)), 0.0
    scale = min(max(scale, SCALE_RANGE[0]), SCALE_RANGE[1])
    offset = min(max(offset, OFFSET_RANGE[0]), OFFSET_RANGE[1])
    return Correction(round(scale, 4), round(offset, 2))


class Placement(NamedTuple):
    """Runs ``[start, stop)`` of work ``work`` (its index) on ``candidate``'s device;
    ``predicted_s`` after the device's :class:`Correction`, ``uncorrected_s`` before it."""

    work: int
    start: int
    stop: int
    device: str
    candidate: str
    predicted_s: float
    uncorrected_s: float | None = None

    @property
    def n_runs(self) -> int:
        return self.stop - self.start


def _best(work: Work, candidates: list[str], n: int, fix=None) -> tuple[str, float]:
    fix = fix or Correction()
    times = {c: fix(work.seconds(c, n)) for c in candidates}
    name = min(times, key=times.__getitem__)
    return name, times[name]


def plan(
    works: list[Work],
    candidates: list[str],
    *,
    split: bool = True,
    corrections: dict[str, Correction] | None = None,
) -> list[Placement]:
    """Placements of ``works`` over the devices of ``candidates`` (longest-processing-time
    first, each batch to the device that finishes it earliest; then the batch that ends the
    job split between both devices where that is :data:`MIN_SPLIT_GAIN` faster).
    ``corrections``: per device, applied where the plan keeps both devices busy (a plan
    that uses one device is predicted from the step models alone)."""
    if corrections:
        out = _plan(works, candidates, split, corrections)
        if len({p.device for p in out}) > 1:
            return out
    return _plan(works, candidates, split, {})


def _plan(works, candidates, split, corrections) -> list[Placement]:
    fixes = {d: corrections.get(d) or Correction() for d in DEVICE_OF.values()}
    by_device: dict[str, list[str]] = {}
    for c in candidates:
        by_device.setdefault(DEVICE_OF[c], []).append(c)
    if not works:
        return []
    load = dict.fromkeys(by_device, 0.0)
    order = sorted(
        range(len(works)),
        key=lambda i: -min(_best(works[i], cs, works[i].n_runs)[1] for cs in by_device.values()),
    )
    out: list[Placement] = []
    for i in order:
        w = works[i]
        options = {d: _best(w, cs, w.n_runs, fixes[d]) for d, cs in by_device.items()}
        device = min(options, key=lambda d: load[d] + options[d][1])
        cand, t = options[device]
        out.append(Placement(i, 0, w.n_runs, device, cand, t, float(w.seconds(cand, w.n_runs))))
        load[device] += t
    if split and len(by_device) == 2:
        out = _split_last(works, out, by_device, load, fixes)
    return sorted(out, key=lambda p: (p.work, p.start))


def _split_last(works, placements, by_device, load, fixes) -> list[Placement]:
    """The plan with the largest batch on the device that ends last split between both
    devices, if that shortens the predicted job enough."""
    makespan = max(load.values())
    last = max(load, key=load.__getitem__)
    other = next(d for d in by_device if d != last)
    mine = [p for p in placements if p.device == last]
    p = max(mine, key=lambda q: q.predicted_s)
    w = works[p.work]
    if w.n_runs < 2:
        return placements
    best = (makespan, None)
    for k in range(1, w.n_runs):  # k runs move to the other device
        c_last, t_last = _best(w, by_device[last], w.n_runs - k, fixes[last])
        c_other, t_other = _best(w, by_device[other], k, fixes[other])
        span = max(load[last] - p.predicted_s + t_last, load[other] + t_other)
        if span < best[0]:
            best = (span, (k, c_last, t_last, c_other, t_other))
    if best[1] is None or best[0] > (1 - MIN_SPLIT_GAIN) * makespan:
        return placements
    k, c_last, t_last, c_other, t_other = best[1]
    n = w.n_runs
    rest = [q for q in placements if q is not p]
    return rest + [
        Placement(p.work, 0, n - k, last, c_last, t_last, float(w.seconds(c_last, n - k))),
        Placement(p.work, n - k, n, other, c_other, t_other, float(w.seconds(c_other, k))),
    ]


def predicted_wall(placements: list[Placement]) -> float:
    """The plan's predicted wall time: its busiest device's total."""
    load: dict[str, float] = {}
    for p in placements:
        load[p.device] = load.get(p.device, 0.0) + p.predicted_s
    return max(load.values(), default=0.0)


def run_plan(placements: list[Placement], run: Callable[[Placement], object]) -> list[dict]:
    """``run(placement)`` for every placement, each device's in plan order in a thread of its
    own (the devices concurrently). Returns, in plan order, ``{"placement", "result",
    "measured_s"}``. The first error is raised once every thread has finished its current
    item; the items after it on every device are skipped."""
    done: dict[int, dict] = {}
    failed: list[BaseException] = []
    queues: dict[str, list[int]] = {}
    for i, p in enumerate(placements):
        queues.setdefault(p.device, []).append(i)

    def worker(indices):
        for i in indices:
            if failed:
                return
            t0 = time.perf_counter()
            try:
                result = run(placements[i])
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                failed.append(exc)
                return
            done[i] = {
                "placement": placements[i],
                "result": result,
                "measured_s": time.perf_counter() - t0,
            }

    threads = [threading.Thread(target=worker, args=(q,), daemon=True) for q in queues.values()]
    if len(threads) == 1:
        worker(next(iter(queues.values())))  # one device: in this thread (signals, tracebacks)
    else:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    if failed:
        raise failed[0]
    return [done[i] for i in range(len(placements))]


def plan_record(works: list[Work], placements: list[Placement], measured=None) -> list[dict]:
    """The plan as JSON rows (batch, runs, device, candidate, predicted and measured s)."""
    rows = []
    for i, p in enumerate(placements):
        rows.append(
            {
                "batch": works[p.work].name,
                "runs": [p.start, p.stop],
                "device": p.device,
                "physics": p.candidate,
                "predicted_s": round(p.predicted_s, 2),
                "uncorrected_s": None if p.uncorrected_s is None else round(p.uncorrected_s, 2),
                "measured_s": None if measured is None else round(measured[i], 2),
            }
        )
    return rows


def corrections_from(placements: list[Placement], measured) -> dict[str, Correction]:
    """Per device, the :class:`Correction` fitted to a concurrent job's uncorrected
    predictions and measured times; ``{}`` for a job that used one device (nothing ran
    beside anything)."""
    if len({p.device for p in placements}) < 2:
        return {}
    pairs: dict[str, list] = {}
    for p, m in zip(placements, measured, strict=True):
        if p.uncorrected_s is not None and m is not None:
            pairs.setdefault(p.device, []).append((p.uncorrected_s, m))
    return {d: fit_correction(v) for d, v in pairs.items()}


def correction_key() -> str:
    """The cache entry of this machine's corrections (its host, cores, accelerator and
    library versions: :func:`cpgjax.physics.calibrate.machine_key`)."""
    from cpgjax.physics.calibrate import machine_key

    return machine_key("placement-concurrency")


def recorded_corrections() -> dict[str, Correction]:
    """This machine's corrections from the calibration cache (``{}`` if none yet)."""
    from cpgjax.physics.calibrate import _read_cache, cache_path

    entry = _read_cache(cache_path()).get(correction_key()) or {}
    return {d: Correction(*v) for d, v in entry.items() if d in DEVICE_OF.values()}


def record_corrections(corrections: dict[str, Correction]) -> None:
    """Keep ``corrections`` in the calibration cache for this machine's next plans."""
    import json

    from cpgjax.io import atomic_write_text
    from cpgjax.physics.calibrate import _read_cache, cache_path

    if not corrections:
        return
    path = cache_path()
    cache = _read_cache(path)
    cache[correction_key()] = {d: list(c) for d, c in corrections.items()}
    try:
        atomic_write_text(path, json.dumps(cache, indent=1))
    except OSError:  # a read-only cache: the next plan is simply uncorrected
        pass


def join_results(parts: list):
    """One :class:`cpgjax.training.trainer.TrainResult` of a batch trained in parts (run
    ranges in order): runs concatenated. Where the parts ran different numbers of trials
    (every run of one part stopped earlier), the shorter histories repeat their last trial:
    a stopped run's state no longer changes. ``wall_s`` is the longest part's (they trained
    concurrently)."""
    import numpy as np

    if len(parts) == 1:
        return parts[0]
    n = max(int(p.n_trials_run) for p in parts)

    def padded(v):
        v = np.asarray(v)
        if v.shape[0] == n:
            return v
        return np.concatenate([v, np.repeat(v[-1:], n - v.shape[0], axis=0)])

    first = parts[0]
    return first._replace(
        hypers=[h for p in parts for h in p.hypers],
        thetas=np.concatenate([np.asarray(p.thetas) for p in parts]),
        history={
            k: np.concatenate([padded(p.history[k]) for p in parts], axis=1) for k in first.history
        },
        accepted_updates=np.concatenate([np.asarray(p.accepted_updates) for p in parts]),
        n_trials_run=n,
        wall_s=max(float(p.wall_s) for p in parts),
        physics_steps=sum(int(p.physics_steps) for p in parts),
        initial_returns=np.concatenate([np.asarray(p.initial_returns) for p in parts]),
    )
