"""A job's batches as tasks on a Ray cluster (``--cluster ADDRESS``).

The batch runner (:func:`cpgjax.experiments.batches.train_placed`) plans a job's batches as
on one machine; with a cluster address each placement becomes one Ray task instead of an
item of a device's queue. A native task asks Ray for ``num_cpus`` cores
(``RunnerSettings.cpus_per_task``, default 1) and runs its native thread pool on that many
threads; a GPU placement asks for ``num_gpus=1``. Ray starts the tasks wherever a node has
the resources free, and retries a task whose worker process died (``max_retries``); the
retried task resumes from the batch's last checkpoint in ``out/batches/<name>``, which is
why ``out`` must be on storage every node sees under the same path (an NFS export or any
shared file system; on one machine any folder). The driver gathers every task's result and
writes the job's artefacts exactly as a one-machine run does; on the native backend the
numbers are the same bits, since a run's result does not depend on its batch or on being
resumed.

A task that fails for good (its own error, or its worker lost more than ``max_retries``
times) ends the job with one line naming the batch and the cause, once the other tasks have
finished: their checkpoints stay on disk and ``--resume`` continues from them.

Progress: every task reports its trials to one small actor (:class:`ProgressBoard`); the
driver polls it and shows one bar per batch with its trial, where it runs and its steps/s.

Nothing here imports Ray until a job asks for a cluster: Ray is the optional extra
``cluster`` (``pip install 'cpgjax[cluster]'``).
"""

from __future__ import annotations

import os
import re
import socket

#: The one line printed when Ray is missing.
INSTALL_HINT = "--cluster needs Ray, which is not installed: pip install 'cpgjax[cluster]'"
#: The addresses ``--cluster`` takes.
ADDRESS_HELP = "ray://HOST:PORT, auto (the cluster this machine is attached to) or local"
#: Environment variables (by prefix) every task gets from the driver: JAX's settings (the
#: persistent compilation cache the ``cpgjax`` command turns on) and cpgjax's own.
FORWARDED_ENV = ("JAX_", "CPGJAX_", "MUJOCO_GL")
#: Seconds between two polls of the progress board.
POLL_S = 0.5


class BatchFailed(RuntimeError):
    """A batch that failed on the cluster for good; its message is the one line to print."""

    one_line = True  # the command prints str(exc) alone and exits 1 (cpgjax.cli.common)


def check_address(address: str) -> str:
    """``address`` if it is one ``--cluster`` takes (:data:`ADDRESS_HELP`), else a ValueError
    naming it."""
    text = str(address).strip()
    if text in ("local", "auto"):
        return text
    m = re.fullmatch(r"ray://([^:/\s]+):(\d+)", text)
    if m and 0 < int(m.group(2)) < 65536:
        return text
    raise ValueError(f"--cluster {address!r} is not a Ray address; use {ADDRESS_HELP}")


def import_ray():
    """The ``ray`` module, or a ValueError with :data:`INSTALL_HINT`."""
    try:
        import ray
    except ImportError:
        raise ValueError(INSTALL_HINT) from None
    return ray


def connect(address: str):
    """Ray, attached to ``address``: ``local`` starts a cluster on this machine (ended with
    the job), ``auto`` joins the one this machine belongs to (``ray start``), ``ray://``
    connects as a client. A process already attached keeps its cluster. Returns ``(ray,
    started)``: whether this call started the connection (and so should end it)."""
    address = check_address(address)
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    # the workers import cpgjax as this process does (a checkout on PYTHONPATH, or installed)
    # and get the driver's JAX and cpgjax settings (the compilation cache, CPGJAX_CACHE)
    kw = {"include_dashboard": False, "log_to_driver": True}
    forwarded = {k: v for k, v in os.environ.items() if k.startswith(FORWARDED_ENV)}
    if forwarded:
        kw["runtime_env"] = {"env_vars": forwarded}
    if address == "local":
        ray.init(**kw)
    else:
        ray.init(address=address, **kw)
    return ray, True


def where() -> str:
    """This process's host and pid, as the progress display and the plan rows show it."""
    return f"{socket.gethostname()}:{os.getpid()}"


class NeverStop:
    """The ``should_stop`` of a cluster task: the driver, not a signal on the worker, ends a
    job (Ray cancels its tasks)."""

    signum = 0

    def __call__(self) -> bool:
        return False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class ProgressBoard:
    """The latest report of every task, by label: trial, trials, where, steps/s (a Ray actor
    on the cluster; the driver polls :meth:`snapshot`)."""

    def __init__(self):
        self.rows: dict[str, dict] = {}

    def report(self, label: str, row: dict) -> None:
        self.rows[label] = row

    def snapshot(self) -> dict:
        return dict(self.rows)


class RemoteBar:
    """A task's progress bar: each trial's report sent to the board (fire and forget), with
    the steps/s over the trials so far (the harmonic mean of the trials' rates, as the
    one-machine bars)."""

    def __init__(self, board, label: str, n_trials: int):
        self.board, self.label, self.n_trials = board, label, int(n_trials)
        self.n_timed, self.inv_rate = 0, 0.0
        self.where = where()

    def update(self, rep) -> None:
        self.n_timed += 1
        self.inv_rate += 1.0 / max(float(rep.steps_per_s), 1e-9)
        row = {
            "trial": int(rep.trial),
            "n_trials": self.n_trials,
            "where": self.where,
            "steps_per_s": self.n_timed / self.inv_rate,
        }
        try:
            self.board.report.remote(self.label, row)
        except Exception:  # noqa: BLE001 - a lost board costs the display, never the run
            pass

    def close(self) -> None:
        pass


class _Display:
    """One rich display of every task's bar, fed from the board's snapshots."""

    def __init__(self, labels: list[str], n_trials: list[int], enabled: bool):
        self.progress = None
        self.tasks = {}
        if not enabled:
            return
        # here, not at the top: the command line imports this module for its address check,
        # and runs.py brings JAX (`cpgjax --help` must start without it)
        from cpgjax.experiments.runs import batch_bars

        self.progress = batch_bars()
        for label, n in zip(labels, n_trials, strict=True):
            self.tasks[label] = self.progress.add_task(label, total=n, info="queued")
        self.progress.start()

    def update(self, rows: dict, finished: dict) -> None:
        if self.progress is None:
            return
        for label, task in self.tasks.items():
            row = rows.get(label)
            info = (
                "queued"
                if row is None
                else (f"on {row['where']}  {row['steps_per_s'] / 1e3:.0f}k steps/s")
            )
            if label in finished:
                info = finished[label] + ("" if row is None else f"  on {row['where']}")
            self.progress.update(task, completed=0 if row is None else row["trial"], info=info)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def run_placements(settings, tasks: list[tuple], labels: list[str], names: list[str], task_fn):
    """Run ``task_fn(*args, board)`` for every ``args`` of ``tasks`` as a Ray task on the
    cluster ``settings.cluster`` (``labels``: each task's bar, ``names``: the batch each
    belongs to); return, in order, each task's result dict (``result``, ``measured_s``,
    ``node``). Waits for every task, then raises :class:`BatchFailed` naming the first batch
    that failed."""
    ray, started = connect(settings.cluster)
    try:
        board = ray.remote(num_cpus=0)(ProgressBoard).remote()
        refs = {}
        for i, (args, resources) in enumerate(tasks):
            remote = ray.remote(task_fn).options(
                max_retries=int(settings.max_retries),
                retry_exceptions=False,  # an error of the batch itself would fail again
                name=f"cpgjax:{labels[i]}",
                **resources,
            )
            refs[remote.remote(*args, board)] = i
        n_trials = [int(args[0].cfg.n_trials) for args, _ in tasks]
        display = _Display(labels, n_trials, enabled=settings.progress)
        done: dict[int, dict] = {}
        failed: list[tuple[int, BaseException]] = []
        finished: dict[str, str] = {}
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
                for ref in ready:
                    i = refs[ref]
                    try:
                        done[i] = ray.get(ref)
                        finished[labels[i]] = f"done in {done[i]['measured_s']:.1f} s"
                    except ray.exceptions.RayError as exc:
                        failed.append((i, exc))
                        finished[labels[i]] = "failed"
                try:
                    rows = ray.get(board.snapshot.remote(), timeout=10)
                except Exception:  # noqa: BLE001 - the display is not the job
                    rows = {}
                display.update(rows, finished)
        finally:
            display.close()
        if failed:
            i, exc = failed[0]
            raise BatchFailed(
                f"batch {names[i]} failed on the cluster: {failure_cause(exc)}; "
                f"{settings.after_failure}"
            )
        return [done[i] for i in range(len(tasks))]
    finally:
        if started:
            ray.shutdown()


def failure_cause(exc: BaseException) -> str:
    """One line of a Ray task's failure: the batch's own error (type and first line), or why
    its worker was lost."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        text = str(cause).strip().splitlines()
        return f"{type(cause).__name__}: {text[0] if text else ''}".rstrip(": ")
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200]}"
