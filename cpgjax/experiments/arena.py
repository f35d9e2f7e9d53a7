"""The learner arena: every policy-search method on one task, one batched job (issue 11).

:func:`run_arena` pits eNAC and PoWER (the paper's section 2.2 learners) against evosax's
CMA-ES, OpenAI-ES and SNES and against PI^BB on one robot task, under the same conditions:
the same start ``theta0 = 0``, the same initial exploration std ``sigma``, the same H rollouts
per trial, the same trial budget and the same seeds. By default every learner is wrapped in
the Cacla gate (paper section 2.2.3), as the paper runs eNAC and PoWER; ``gate=False`` runs
them bare. Which one was used is written into every output.

One trial of the arena is

1. per learner, its ``ask`` vmapped over its seeds -> populations (S, H, P);
2. ALL populations concatenated into ONE :meth:`Engine.rollout` call (L S H episodes);
3. per learner, its ``tell`` vmapped over its seeds with its slice of the returns.

Seeding follows :class:`cpgjax.training.trainer.Trainer` exactly (run key ``PRNGKey(seed)``,
split once per trial; ``init`` gets the key folded with ``0x1417``; ``V0`` is the return of
the unperturbed ``theta0``), so a learner's curve in the arena equals the same learner run
alone, by the trainer or by an arena of one (up to float32 rounding of batched kernels).
Like the trainer, a gated learner keeps rolling out all its seeds while any of them is still
running (a stopped seed's state is frozen by the gate); once every seed of a learner has
stopped, the learner leaves the engine call and its curve ends (``trials_run``).

After the last trial the final parameters of every run are rolled out once, unperturbed, in
one more engine call: the *final return* and *final distance*.

Statistics over seeds (n = number of seeds): a 95 % two-sided Student-t interval,
``mean +- t_{0.975, n-1} s / sqrt(n)`` with ``s`` the sample standard deviation (ddof = 1);
no interval for n = 1 (``lo``/``hi`` null).

*Trials to 90 %*: the learner's mean curve (trial-mean return averaged over seeds) is compared
with ``R0 + 0.9 (best - R0)``, where ``R0`` is the unperturbed start's return and ``best`` the
highest final value of any learner's mean curve (its last trial) -- 90 % of the best final mean
measured as improvement over the start, so the threshold does not depend on the reward's
offset. The first trial at or above it; null if never reached, or if no learner ended above
``R0``.

*Failed run*: a seed whose final parameters' rollout diverged, or whose final return is not
above ``R0`` (never improved on the start).

``arena.json``, ``arena.png`` and ``arena.md`` are built in memory first and written
atomically (:mod:`cpgjax.io`) only after the whole job succeeded; nothing is written before
(and every input is validated before any simulation).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import learners as L
from cpgjax.experiments import plots, tblog
from cpgjax.experiments.stats import Interval, t_band, t_interval  # noqa: F401  (re-exported)
from cpgjax.experiments.stats import interval_dict as _interval_dict
from cpgjax.io import atomic_write_bytes, atomic_write_text, check_out_dir, dumps_json
from cpgjax.learners.base import check_n_rollouts, check_positive
from cpgjax.machine import machine_info

#: The arena's contestants, in the order of the legend and colours.
ARENA_LEARNERS = tuple(L.LEARNERS)
#: Output files of an arena directory.
FILES = ("arena.json", "arena.png", "arena.md", "tb")
#: What an arena may replace in its output directory (:func:`cpgjax.io.check_out_dir`).
OUT_DIR_RULE = "an arena only replaces a previous arena's arena.json/png/md"
SCHEMA = "cpgjax.arena/1"

#: Settings shared with :class:`cpgjax.training.trainer.TrainConfig` (its defaults) and the
#: paper's experiments (:class:`cpgjax.experiments.paper.Settings`: eNAC's ``paper`` feature).
ENAC_LR = 0.1
ENAC_FEATURE = "paper"
CACLA_BETA = 0.5

INTERVAL_DOC = (
    "95 % two-sided Student-t interval over seeds: mean +- t_{0.975, n-1} * s / sqrt(n), "
    "s = sample std (ddof 1); null for n < 2"
)
FAILURE_DOC = (
    "a run (seed) failed when the rollout of its final parameters diverged or its final "
    "return is not above R0, the return of the unperturbed start theta0 (never improved)"
)
TRIALS90_DOC = (
    "first trial at which the learner's mean curve (trial-mean return averaged over seeds) "
    "reaches R0 + 0.9 (best - R0), best = the highest last-trial value of any learner's mean "
    "curve; null if never reached or if no learner ended above R0"
)


# ---------------------------------------------------------------------------- statistics


# Intervals: cpgjax.experiments.stats (Interval, t_interval, t_band, interval_dict).


# ---------------------------------------------------------------------------- validation


def parse_learners(learners: str | Sequence[str]) -> tuple[str, ...]:
    """Learner names (a sequence, or one comma-separated string), checked: known, unique."""
    names = learners.split(",") if isinstance(learners, str) else list(learners)
    names = [str(n).strip().lower() for n in names if str(n).strip()]
    if not names:
        raise ValueError(f"no learners given; known: {', '.join(ARENA_LEARNERS)}")
    for n in names:
        if n not in ARENA_LEARNERS:
            raise ValueError(f"unknown learner {n!r}; known: {', '.join(ARENA_LEARNERS)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"learner {dup[0]!r} given twice; each learner runs once")
    return tuple(names)


def parse_seeds(seeds: int | Sequence[int]) -> tuple[int, ...]:
    """``seeds``: a count N (seeds 0..N-1) or an explicit sequence of distinct seeds >= 0."""
    if isinstance(seeds, bool):
        raise ValueError(f"seeds must be a number of seeds >= 1, got {seeds!r}")
    if isinstance(seeds, int | np.integer):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        return tuple(range(int(seeds)))
    out = []
    for s in seeds:
        if isinstance(s, bool) or int(s) != s or not 0 <= int(s) < 2**32:
            raise ValueError(f"a seed must be an integer in [0, 2^32), got {s!r}")
        out.append(int(s))
    if not out:
        raise ValueError("seeds must name at least one seed")
    if len(set(out)) != len(out):
        raise ValueError(f"seeds must be distinct, got {out}")
    return tuple(out)


def check_count(name: str, value, minimum: int = 1) -> int:
    """An integer setting of a job (trials, a budget, a sample count), at least ``minimum``."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def job_engine(task: str, backend: str, seconds, engine=None):
    """The engine a study job runs on: ``engine`` if given, else one for ``task`` (as
    ``cpgjax train``) on ``backend`` with ``seconds`` episodes (checked: finite, > 0)."""
    if seconds is not None and not (math.isfinite(float(seconds)) and seconds > 0):
        raise ValueError(f"seconds must be a finite number > 0, got {seconds!r}")
    if engine is not None:
        return engine
    from cpgjax.physics.engine import Engine
    from cpgjax.training.trainer import robot_for_task

    return Engine(robot_for_task(task), backend, seconds=seconds)


# ---------------------------------------------------------------------------- learners


def build_learner(
    name: str,
    engine,
    *,
    sigma: float = 0.1,
    n_rollouts: int = 10,
    gate: bool = True,
    enac_feature: str = ENAC_FEATURE,
) -> L.Learner:
    """One arena contestant: its factory at ``sigma`` and H = ``n_rollouts`` (other settings
    at their defaults; eNAC at the paper's alpha = 0.1 with ``enac_feature``, whose ``paper``
    mode gets the engine's basis Gram matrix), optionally inside the Cacla gate with the
    trainer's settings (beta = 0.5 and the gate's default stop rule, as in ``TrainConfig``)."""
    if name == "enac":
        gram = engine.basis_gram() if enac_feature == "paper" else None
        inner = L.enac(
            lr=ENAC_LR, sigma=sigma, n_rollouts=n_rollouts, feature=enac_feature, gram=gram
        )
    else:
        inner = L.LEARNERS[name](sigma=sigma, n_rollouts=n_rollouts)
    if not gate:
        return inner
    return L.cacla(inner, beta=CACLA_BETA)


def _hyper_dict(h) -> dict:
    out = {}
    for k, v in h._asdict().items():
        if hasattr(v, "_asdict"):
            out[k] = _hyper_dict(v)
        elif v is not None:  # None: a learner's unused optional hyperparameter
            out[k] = float(np.asarray(v))
    return out


def _stack(tree, n: int):
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), tree)


def _init_keys(keys):
    """As the trainer: init keys folded off the run keys, which stay the trials' keys."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 0x1417))(keys)


def _split(keys):
    both = jax.vmap(jax.random.split)(keys)
    return both[:, 0], both[:, 1]


class _Contestant:
    """One learner's batch of seeds: compiled vmapped steps, state, keys and history."""

    def __init__(self, name: str, learner: L.Learner, seeds: Sequence[int]):
        self.name = name
        self.learner = learner
        self.n = len(seeds)
        self.hyper = _stack(learner.default_hyper, self.n)
        self.keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds, jnp.uint32))
        self.ask = jax.jit(jax.vmap(learner.ask))
        self.tell = jax.jit(jax.vmap(learner.tell))
        self.init = jax.jit(jax.vmap(learner.init, in_axes=(0, None, 0, None)))
        self.state = None
        self.mean_return: list[np.ndarray] = []  # per trial (S,)
        self.mean_distance: list[np.ndarray] = []  # per trial (S,)
        self.diverged: list[np.ndarray] = []  # per trial (S,) diverged rollouts
        self.accepted: list[np.ndarray] = []
        self.stopped_hist: list[np.ndarray] = []

    def start(self, theta0, r0: float) -> None:
        self.state = self.init(_init_keys(self.keys), theta0, self.hyper, jnp.float32(r0))

    @property
    def gated(self) -> bool:
        return hasattr(self.state, "stopped")

    def all_stopped(self) -> bool:
        return self.gated and bool(np.all(np.asarray(self.state.stopped)))

    def propose(self):
        self.keys, ask_keys = _split(self.keys)
        pop, self.state = self.ask(ask_keys, self.state, self.hyper)
        return pop

    def learn(self, pop, ret, diverged, distance=None) -> None:
        ret = jnp.asarray(ret, jnp.float32)
        self.state, metrics = self.tell(pop, ret, self.state, self.hyper)
        self.mean_return.append(np.asarray(ret).mean(axis=1))
        if distance is not None:
            self.mean_distance.append(np.asarray(distance, np.float64).mean(axis=1))
        self.diverged.append(np.asarray(diverged).sum(axis=1))
        if self.gated:
            self.accepted.append(np.asarray(metrics["accepted"]))
            self.stopped_hist.append(np.asarray(self.state.stopped))

    def theta(self) -> np.ndarray:
        return np.asarray(L.current_theta(self.state))

    def stopped_at(self) -> list[int | None] | None:
        """Per seed, the trial at which the gate stopped it (None: never); None if ungated."""
        if not self.gated:
            return None
        st = np.stack(self.stopped_hist, axis=0)  # (T, S)
        return [int(np.argmax(st[:, s])) + 1 if st[:, s].any() else None for s in range(self.n)]


# ---------------------------------------------------------------------------- the job


def _progress_printer(stream=None):
    stream = stream or sys.stderr

    def report(trial: int, n_trials: int, means: dict[str, float], dt: float) -> None:
        parts = "  ".join(f"{k} {v:.4g}" for k, v in means.items())
        print(f"trial {trial}/{n_trials} ({dt:.1f} s): {parts}", file=stream, flush=True)

    return report


def run_arena(
    task: str,
    learners: str | Sequence[str] = ARENA_LEARNERS,
    seeds: int | Sequence[int] = 10,
    trials: int = 100,
    seconds: float | None = None,
    backend: str = "auto",
    gate: bool = True,
    sigma: float = 0.1,
    n_rollouts: int = 10,
    out: str | Path | None = None,
    progress: bool | Callable[[int, int, dict, float], Any] = True,
    *,
    engine=None,
    enac_feature: str = ENAC_FEATURE,
    on_rollout: Callable[[int], Any] | None = None,
) -> dict:
    """Run every learner on ``task`` as one batched job; return the arena dict (arena.json).

    ``task``: crawl, gallop, a robot name or a robot.toml path (as ``cpgjax train``).
    ``learners``: names from :data:`ARENA_LEARNERS` (or one comma-separated string).
    ``seeds``: a count N (seeds 0..N-1) or a sequence of seeds, the same for every learner.
    ``trials``: the trial budget of every learner (a gated learner may stop earlier).
    ``gate``: wrap every learner in the Cacla gate (the paper's setting) or run them bare.
    ``sigma``, ``n_rollouts``: the initial exploration std and H, the same for all.
    ``out``: when given, write ``arena.json``, ``arena.png``, ``arena.md`` there (atomically,
    after the job). ``progress``: True prints one line per trial on stderr; a callable gets
    ``(trial, n_trials, {learner: mean return}, seconds)``.
    ``engine``: an existing :class:`Engine` to use (then ``seconds``/``backend`` are ignored
    and ``task`` only labels the outputs). ``on_rollout(batch_size)`` is called before each
    engine call (tests count calls with it).
    """
    names = parse_learners(learners)
    seed_list = parse_seeds(seeds)
    n_trials = check_count("trials", trials)
    sigma = check_positive("sigma", sigma)
    n_rollouts = check_n_rollouts(n_rollouts)
    if not isinstance(gate, bool):
        raise ValueError(f"gate must be True or False, got {gate!r}")
    out = Path(out) if out is not None else None
    if out is not None:
        check_out_dir(out, FILES, OUT_DIR_RULE)
    engine = job_engine(task, backend, seconds, engine)
    report = _progress_printer() if progress is True else (progress or None)

    t_start = time.perf_counter()
    contestants = [
        _Contestant(
            n,
            build_learner(
                n, engine, sigma=sigma, n_rollouts=n_rollouts, gate=gate, enac_feature=enac_feature
            ),
            seed_list,
        )
        for n in names
    ]
    n_seeds, p = len(seed_list), engine.n_params
    steps_per_episode = engine.n_steps * engine.robot.n_substeps
    calls = 0
    engine_s = 0.0

    def rollout(thetas):
        nonlocal calls, engine_s
        if on_rollout is not None:
            on_rollout(int(np.prod(thetas.shape[:-1])))
        calls += 1
        t0 = time.perf_counter()
        res = engine.rollout(thetas)
        engine_s += time.perf_counter() - t0
        return res

    # The unperturbed start, rolled out in the first trial's batch shape (one compilation
    # of the controller for the whole job while no learner has stopped), as the trainer does.
    theta0 = jnp.zeros((p,), jnp.float32)
    base = rollout(jnp.broadcast_to(theta0, (len(contestants) * n_seeds, n_rollouts, p)))
    r0 = float(np.asarray(base.ret).reshape(-1)[0])
    d0 = float(np.asarray(base.distance).reshape(-1)[0])
    for c in contestants:
        c.start(theta0, r0)
    episodes = len(contestants) * n_seeds * n_rollouts

    for trial in range(1, n_trials + 1):
        live = [c for c in contestants if not c.all_stopped()]
        if not live:
            break
        t0 = time.perf_counter()
        pops = [c.propose() for c in live]
        res = rollout(jnp.concatenate(pops, axis=0))
        ret = np.asarray(res.ret, np.float32)
        div = np.asarray(res.diverged)
        dist = np.asarray(res.distance)
        for i, (c, pop) in enumerate(zip(live, pops, strict=True)):
            sl = slice(i * n_seeds, (i + 1) * n_seeds)
            c.learn(pop, ret[sl], div[sl], dist[sl])
        episodes += len(live) * n_seeds * n_rollouts
        if report is not None:
            means = {c.name: float(c.mean_return[-1].mean()) for c in live}
            report(trial, n_trials, means, time.perf_counter() - t0)

    thetas = np.stack([c.theta() for c in contestants])  # (L, S, P)
    final = rollout(jnp.asarray(thetas))
    episodes += len(contestants) * n_seeds
    wall = time.perf_counter() - t_start

    result = _summarise(
        task=task,
        engine=engine,
        contestants=contestants,
        final=final,
        r0=r0,
        d0=d0,
        settings={
            "seeds": list(seed_list),
            "trials": n_trials,
            "n_rollouts": n_rollouts,
            "sigma": sigma,
            "episode_seconds": float(engine.seconds),
            "n_params": int(p),
            "gate": "cacla" if gate else "none",
            "cacla": {"beta": CACLA_BETA, "stop_window": 60, "stop_tol": 0.3} if gate else None,
            "enac": {"lr": ENAC_LR, "feature": enac_feature},
            "theta0": "zeros",
        },
    )
    result["wall_s"] = wall
    result["engine_s"] = engine_s
    result["engine_calls"] = calls
    result["episodes"] = int(episodes)
    result["physics_steps"] = int(episodes * steps_per_episode)
    result["machine"] = machine_info()
    if out is not None:
        write_arena(result, out)
    return result


def _summarise(*, task, engine, contestants, final, r0, d0, settings) -> dict:
    n_seeds = len(settings["seeds"])
    fret = np.asarray(final.ret, np.float64)
    fdist = np.asarray(final.distance, np.float64)
    fdiv = np.asarray(final.diverged, bool)
    curves = {c.name: np.stack(c.mean_return, axis=1) for c in contestants}  # (S, T_l)
    ends = {n: float(cv.mean(axis=0)[-1]) for n, cv in curves.items()}
    best_name = max(ends, key=ends.get)
    best = ends[best_name]
    threshold = r0 + 0.9 * (best - r0) if best > r0 else None
    rows = []
    for i, c in enumerate(contestants):
        cv = curves[c.name]
        mean, lo, hi = t_band(cv)
        reached = None
        if threshold is not None:
            hit = np.nonzero(mean >= threshold)[0]
            reached = int(hit[0]) + 1 if hit.size else None
        failed = fdiv[i] | ~(fret[i] > r0)
        stopped_at = c.stopped_at()
        rows.append(
            {
                "name": c.name,
                "learner": c.learner.name,
                "hyper": _hyper_dict(c.learner.default_hyper),
                "trials_run": int(cv.shape[1]),
                "mean_returns": [[float(v) for v in cv[s]] for s in range(n_seeds)],
                "mean_distances": [
                    [float(v) for v in np.stack(c.mean_distance, axis=1)[s]] for s in range(n_seeds)
                ]
                if c.mean_distance
                else None,
                "curve": {"mean": mean.tolist(), "lo": lo.tolist(), "hi": hi.tolist()},
                "last_trial_return": _interval_dict(cv[:, -1]),
                "final_return": _interval_dict(fret[i]),
                "final_distance": _interval_dict(fdist[i]),
                "final_diverged": [bool(v) for v in fdiv[i]],
                "diverged_rollouts": [int(v) for v in np.sum(c.diverged, axis=0)],
                "accepted_updates": [int(v) for v in np.sum(c.accepted, axis=0)]
                if c.gated
                else None,
                "stopped_at_trial": stopped_at,
                "trials_to_90": reached,
                "failed_runs": int(failed.sum()),
                "failed_seeds": [settings["seeds"][s] for s in np.nonzero(failed)[0]],
            }
        )
    return {
        "schema": SCHEMA,
        "task": task,
        "robot": engine.robot.name,
        "backend": engine.backend,
        "gate": settings["gate"],
        "settings": settings,
        "initial": {"return": r0, "distance": d0},
        "best_final_mean": {"learner": best_name, "value": best},
        "threshold_90": threshold,
        "definitions": {
            "interval": INTERVAL_DOC,
            "failed_runs": FAILURE_DOC,
            "trials_to_90": TRIALS90_DOC,
            "mean_returns": "per seed, per trial: mean return of that trial's H rollouts",
            "mean_distances": "per seed, per trial: mean distance (m) of that trial's H rollouts",
            "final_return": "return of one unperturbed rollout of each seed's final parameters",
        },
        "learners": rows,
    }


# ---------------------------------------------------------------------------- outputs


def _color(name: str) -> str:
    i = ARENA_LEARNERS.index(name) if name in ARENA_LEARNERS else len(ARENA_LEARNERS)
    return f"C{i}"


def render_png(result: dict) -> bytes:
    """The arena figure: mean trial return +- 95 % t-band over seeds, one colour a learner."""
    plt = plots.pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    n = len(result["settings"]["seeds"])
    for row in result["learners"]:
        mean = np.asarray(row["curve"]["mean"], float)
        trials = np.arange(1, mean.size + 1)
        col = _color(row["name"])
        ax.plot(trials, mean, color=col, lw=2, label=row["name"])
        if n > 1:
            ax.fill_between(
                trials, row["curve"]["lo"], row["curve"]["hi"], color=col, alpha=0.18, lw=0
            )
    ax.axhline(result["initial"]["return"], color="0.4", ls=":", lw=1, label="start R0")
    if result["threshold_90"] is not None:
        ax.axhline(result["threshold_90"], color="0.4", ls="--", lw=1, label="90 % threshold")
    gate = "Cacla-gated" if result["gate"] == "cacla" else "no gate"
    s = result["settings"]
    ax.set_title(
        f"{result['task']} ({result['robot']}): {n} seeds, H = {s['n_rollouts']}, "
        f"sigma = {s['sigma']:g}, {s['episode_seconds']:g} s episodes, {gate}",
        fontsize=9,
    )
    ax.set_xlabel("trial")
    ax.set_ylabel("mean return of the trial's H rollouts")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, title=f"mean, 95 % t-band over {n} seeds", title_fontsize=8)
    fig.tight_layout()
    return plots.png_bytes(fig)


def _fmt(v, digits=4):
    return "–" if v is None else f"{v:.{digits}g}"


def _ci(d, digits=4) -> str:
    if d["lo"] is None:
        return _fmt(d["mean"], digits)
    return f"{_fmt(d['mean'], digits)} [{_fmt(d['lo'], digits)}, {_fmt(d['hi'], digits)}]"


def render_md(result: dict) -> str:
    """The arena table (Markdown)."""
    s = result["settings"]
    n = len(s["seeds"])
    gate = "Cacla gate (paper)" if result["gate"] == "cacla" else "no gate"
    m = result["machine"]
    lines = [
        f"# Arena: {result['task']} ({result['robot']})",
        "",
        f"{n} seeds ({', '.join(map(str, s['seeds']))}) x {len(result['learners'])} learners x "
        f"up to {s['trials']} trials x H = {s['n_rollouts']} rollouts of {s['episode_seconds']:g} "
        f"s; sigma = {s['sigma']:g} for all; {gate}; backend {result['backend']}; "
        f"{result['episodes']:,} episodes in {result['wall_s']:.0f} s on "
        f"{m['cores']} CPUs ({m['cpu']}).",
        "",
        f"Start (theta0 = 0): return R0 = {result['initial']['return']:.4g}, "
        f"distance {result['initial']['distance']:.3g} m.",
        "",
        "| learner | trials run | final return | final distance (m) | last-trial return "
        "| trials to 90 % | failed runs | accepted updates |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["learners"]:
        acc = "–" if r["accepted_updates"] is None else f"{np.mean(r['accepted_updates']):.1f}"
        lines.append(
            f"| {r['name']} | {r['trials_run']} | {_ci(r['final_return'])} | "
            f"{_ci(r['final_distance'], 3)} | {_ci(r['last_trial_return'])} | "
            f"{_fmt(r['trials_to_90'])} | {r['failed_runs']}/{n} | {acc} |"
        )
    lines += [
        "",
        f"Values: mean [{INTERVAL_DOC}].",
        f"Final return/distance: {result['definitions']['final_return']}.",
        f"Trials to 90 %: {TRIALS90_DOC} (threshold {_fmt(result['threshold_90'])}, best: "
        f"{result['best_final_mean']['learner']}).",
        f"Failed runs: {FAILURE_DOC}.",
        "Accepted updates: mean over seeds of the trials the Cacla gate accepted.",
        "",
    ]
    return "\n".join(lines)


def write_arena(result: dict, out: str | Path) -> list[Path]:
    """Write arena.json, arena.png and arena.md to ``out``, each atomically; all three are
    rendered in memory first, so a failing figure writes nothing."""
    out = Path(out)
    check_out_dir(out, FILES, OUT_DIR_RULE)
    png = render_png(result)
    md = render_md(result)
    js = dumps_json(result) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "arena.png", png)
    atomic_write_text(out / "arena.md", md)
    atomic_write_text(out / "arena.json", js)
    tblog.write_runs(out, tblog.arena_histories(result))
    return [out / f for f in FILES]


__all__ = [
    "ARENA_LEARNERS",
    "Interval",
    "build_learner",
    "machine_info",
    "parse_learners",
    "parse_seeds",
    "render_md",
    "render_png",
    "run_arena",
    "t_band",
    "t_interval",
    "write_arena",
]
