"""TensorBoard scalars of training runs, written while they train:
``<out>/tb/<run>/events.out.tfevents.*``.

Every training command (``train``, ``demo``, ``sweep``, ``arena``, ``width``, ``paper``)
writes one event stream per run (a learner and seed, and where a batch's runs differ in a
setting, that setting) from its per-trial callback (the trainer's ``callback``, the trial
loop's ``on_trial``), so ``tensorboard --logdir runs/`` shows a run's curves while it trains,
and an interrupted run keeps the curves of every trial it finished. Each trial's scalars are
one event, flushed to the file before the next trial starts; on the MJX backend a chunk of
trials runs as one program, so its trials arrive together, once per chunk. A resumed run
(``--resume``, a paper batch or sweep taken up from its checkpoints) appends to the same
stream: before it writes its first trial, it trims from the stream what an earlier,
interrupted process had written from that trial on (the trials after its last checkpoint,
which it runs again), so every trial appears once (:class:`LiveLog`).

The events are written here, synchronously (tensorboardX's writer queues them for a thread
of its own, and its ``flush`` does not wait for that queue); their protocol buffers and
checksums are tensorboardX's, and TensorBoard's own reader reads them back
(:func:`read_scalars`).

Tags, step = trial (1, 2, ...):

=====================  =====================================================================
``return/mean``        mean return of the trial's H rollouts
``return/best``        best ``return/mean`` so far
``distance``           mean forward distance (m) of the trial's H rollouts (a diverged
                       rollout counts 0, docs/design.md §3)
``accepted_updates``   Cacla updates accepted so far (gated runs)
``sigma``              exploration std of the run's settings
``steps_per_s``        physics steps of the trial / its wall time (the batch's)
=====================  =====================================================================

Run names (:func:`run_names`): ``<learner>_seed<seed>`` (``cpgjax train``, an arena),
with the settings that differ between a batch's runs after its batch where a job has
several (``H10/enac_lr0.2_seed3`` in a sweep, ``<batch>/enac_x01.03_seed10`` in ``cpgjax
paper``), ``<learner>_H<h>_seed<seed>`` in a width study.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

TB_DIR = "tb"
#: The event file format TensorBoard reads (tensorboardX writes the same).
FILE_VERSION = "brain.Event:2"
#: How :func:`run_names` abbreviates a run setting.
SHORT = {"target_spine_angle": "x0"}


# ---------------------------------------------------------------- event files (TFRecord)


def _frame(payload: bytes) -> bytes:
    """One TFRecord: length, its masked CRC-32C, the payload, its masked CRC-32C."""
    from tensorboardX.record_writer import masked_crc32c

    header = struct.pack("<Q", len(payload))
    crc = struct.pack("<I", masked_crc32c(header))
    return header + crc + payload + struct.pack("<I", masked_crc32c(payload))


def _records(data: bytes):
    """The framed records of an event file's bytes: ``(record, payload)``; a record cut
    short at the end (a writer killed mid-write) is left out."""
    i = 0
    while i + 12 <= len(data):
        (n,) = struct.unpack("<Q", data[i : i + 8])
        end = i + 12 + n + 4
        if end > len(data):
            return
        yield data[i:end], data[i + 12 : i + 12 + n]
        i = end


def _event(step: int | None = None, values: Mapping[str, float] | None = None):
    from tensorboardX.proto.event_pb2 import Event
    from tensorboardX.proto.summary_pb2 import Summary

    if values is None:
        return Event(wall_time=time.time(), file_version=FILE_VERSION)
    summary = Summary(value=[Summary.Value(tag=t, simple_value=v) for t, v in values.items()])
    return Event(wall_time=time.time(), step=int(step), summary=summary)


def trim(logdir: Path, first_step: int) -> None:
    """Remove from a run's event files every scalar event of step ``first_step`` or later
    (what an interrupted process wrote past the checkpoint a resumed run starts from, or a
    whole earlier attempt of a run that starts again at trial 1); a file left without
    scalars is removed. Each file is replaced atomically."""
    from tensorboardX.proto.event_pb2 import Event

    for path in sorted(Path(logdir).glob("*tfevents*")):
        kept, scalars, dropped = [], 0, False
        for record, payload in _records(data := path.read_bytes()):
            event = Event.FromString(payload)
            if event.HasField("summary"):
                if event.step >= first_step:
                    dropped = True
                    continue
                scalars += 1
            kept.append(record)
        if not scalars:
            path.unlink()
        elif dropped or sum(map(len, kept)) != len(data):
            tmp = path.with_name(f".trimmed-{os.getpid()}")  # no "tfevents": no reader takes it
            tmp.write_bytes(b"".join(kept))
            os.replace(tmp, path)


class LiveLog:
    """The event streams of a batch's runs under ``root`` (one folder per run name), written
    while it trains: :meth:`write` appends one trial's scalars of every run and flushes each
    file, so a reader (TensorBoard) sees the trial at once and an interrupted process loses
    none. A run's first :meth:`write` in this process trims its stream from that trial on
    (:func:`trim`), so a resumed or restarted run appends without repeating a step. A
    context manager (closes its files)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._files: dict[str, object] = {}

    def _open(self, name: str, first_step: int):
        logdir = self.root / name
        logdir.mkdir(parents=True, exist_ok=True)
        trim(logdir, first_step)
        # the name TensorBoard sorts by (time first); the nanoseconds keep two streams opened
        # within one second apart, in order
        stamp = f"{int(time.time()):010d}.{socket.gethostname()}.{time.time_ns()}"
        fh = open(logdir / f"events.out.tfevents.{stamp}.cpgjax", "ab")  # noqa: SIM115
        fh.write(_frame(_event().SerializeToString()))
        self._files[name] = fh
        return fh

    def write(self, trial: int, scalars: Mapping[str, Mapping[str, float | None]]) -> None:
        """Trial ``trial``'s scalars, ``{run name: {tag: value}}`` (None or a non-finite value:
        not recorded), one event per run, flushed."""
        for name, tags in scalars.items():
            values = {t: float(v) for t, v in tags.items() if v is not None and math.isfinite(v)}
            fh = self._files.get(name) or self._open(name, int(trial))
            fh.write(_frame(_event(trial, values).SerializeToString()))
            fh.flush()  # to the OS: readers see it, and it outlives this process

    def close(self) -> None:
        for fh in self._files.values():
            fh.close()
        self._files.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def run_names(learner: str, runs: Sequence[Mapping], prefix: str = "") -> list[str]:
    """One name per run of a batch: ``<prefix><learner>_<the settings that differ between
    the batch's runs>_seed<seed>`` (``enac_lr0.2_seed3``; ``enac_seed3`` where only the seeds
    differ). Computed over the whole batch, so every part of a split batch names its runs
    alike; made unique by a suffix where two runs would share a name."""
    keys = [k for k in dict.fromkeys(k for r in runs for k in r) if k != "seed"]
    keys = [k for k in keys if len({repr(r.get(k)) for r in runs}) > 1]

    def part(k, v) -> str:
        short = SHORT.get(k, k)
        return f"{short}{v:g}" if isinstance(v, int | float) else f"{short}-{v}"

    names, seen = [], set()
    for r in runs:
        name = "_".join([learner, *(part(k, r[k]) for k in keys if k in r), f"seed{r['seed']}"])
        while name in seen:
            name += "_"
        seen.add(name)
        names.append(prefix + name)
    return names


def report_scalars(names: Sequence[str], report, sigma: Sequence[float | None]) -> dict:
    """The scalars of a trainer's :class:`~cpgjax.training.trainer.TrialReport` (arrays over
    the batch's runs, in the order of ``names``), ``{name: {tag: value}}``."""
    accepted = np.asarray(report.accepted_updates)
    distance = getattr(report, "mean_distance", None)
    out = {}
    for i, name in enumerate(names):
        tags = {
            "return/mean": float(report.mean_return[i]),
            "return/best": float(report.best_return[i]),
            "sigma": sigma[i],
            "steps_per_s": float(report.steps_per_s),
        }
        if accepted.size:
            tags["accepted_updates"] = float(accepted[i])
        if distance is not None:
            tags["distance"] = float(distance[i])
        out[name] = tags
    return out


def events(run_dir: str | Path) -> list[tuple[int, dict[str, float]]]:
    """Every scalar event of a run's folder as written, ``[(step, {tag: value}), ...]``, file
    by file in TensorBoard's order (by name), each file in the order of its records: what a
    reader gets, repeats included (:func:`read_scalars` is TensorBoard's own view)."""
    from tensorboardX.proto.event_pb2 import Event

    out = []
    for path in sorted(Path(run_dir).glob("*tfevents*")):
        for _, payload in _records(path.read_bytes()):
            event = Event.FromString(payload)
            if event.HasField("summary"):
                out.append((int(event.step), {v.tag: v.simple_value for v in event.summary.value}))
    return out


def read_scalars(run_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of the event file(s) in ``run_dir`` (one run's folder),
    read back with TensorBoard's own event reader."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


__all__ = [
    "TB_DIR",
    "LiveLog",
    "events",
    "read_scalars",
    "report_scalars",
    "run_names",
    "trim",
]
