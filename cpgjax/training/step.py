"""One trial of a group of learning runs (paper section 2.2.3): ask, one engine call, tell,
the Cacla gate, history.

A *group* is a batch of runs of one learner (leading axis R of its states, keys and hypers).
A trial is

1. :func:`propose`: every run's key split into the next key and the trial's ask key
   (:func:`cpgjax.training.build.split_keys`), and every run's ``ask`` -> populations
   (R, H, P);
2. one engine call for the populations of every group that still runs;
3. :func:`learn`: every run's ``tell`` with its returns, run by run (:func:`per_run`), and
   the trial's metrics (:func:`trial_metrics`: the mean return and, under the Cacla gate,
   accepted, delta, value, stopped, n_accepted).

The same two functions make the trial of the on-device program
(:func:`cpgjax.training.on_device.make_chunk`, inside ``lax.scan``) and of the host loop
(:func:`advance`: :class:`RunGroup` compiles ask and tell once per learner and holds a
group's state between trials). :class:`cpgjax.training.trainer.Trainer` advances one group;
the arena advances one group per learner in one engine call per trial
(:func:`cpgjax.experiments.arena.run_arena`); the width study one group per condition.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import learners as L
from cpgjax.physics import randomize
from cpgjax.training.build import (
    cross_runs,
    init_keys,
    make_learner,
    run_keys,
    split_keys,
    stack_hypers,
)
from cpgjax.training.config import TrainConfig

#: Metrics of a trial under the Cacla gate, one (R,) array each, besides ``mean_return``.
GATE_METRICS = ("accepted", "delta", "value", "stopped", "n_accepted")

#: Folded into a trial's ask key to make its physics key (randomised physics only), so the
#: learner's exploration draws are the same with and without randomisation.
PHYSICS_TAG = 0x9D15


def per_run(fn):
    """``fn`` applied to each run in turn (``lax.map`` over the leading run axis), not
    vmapped: a vmapped ``tell`` batches its matrix products and solves over the runs, and
    their float32 rounding then depends on how many runs the batch holds (3.8e-6 in theta
    after one gallop tell, which 100 trials of contact-rich episodes grow into another run).
    Run by run, a run's update is the same bits in a batch of any size."""

    def mapped(*args):
        return jax.lax.map(lambda a: fn(*a), args)

    return mapped


def gated(states) -> bool:
    """Whether the states are the Cacla gate's (they carry ``stopped``)."""
    return hasattr(states, "stopped")


def propose(ask, keys, states, hypers):
    """Step 1 of a trial: ``(next keys, ask keys, proposal, states)``; ``ask`` is the
    learner's ask over the runs (``jax.vmap(learner.ask)``, jitted on the host). ``ask``
    returns the populations (R, H, P) first and the states last; the proposal is everything
    but the states (the populations, then whatever else the learner's ask returns, e.g. its
    exploration noise), and all of it goes back to ``tell`` (:func:`learn`)."""
    keys, ask_keys = split_keys(keys)
    *proposal, states = ask(ask_keys, states, hypers)
    return keys, ask_keys, tuple(proposal), states


def trial_metrics(returns, states, tell_metrics) -> dict:
    """The trial's metrics, (R,) each: ``mean_return`` and, under the gate, :data:`GATE_METRICS`."""
    out = {"mean_return": jnp.mean(returns, axis=1)}
    if gated(states):
        out.update(
            accepted=tell_metrics["accepted"],
            delta=tell_metrics["delta"],
            value=tell_metrics["value"],
            stopped=states.stopped,
            n_accepted=states.n_accepted,
        )
    return out


def learn(tell, proposal, returns, states, hypers):
    """Step 3 of a trial: ``(states, metrics)``; ``tell`` is the learner's tell run by run
    (``per_run(learner.tell)``, jitted on the host), given the proposal of :func:`propose`
    and the returns (R, H)."""
    states, m = tell(*proposal, returns, states, hypers)
    return states, trial_metrics(returns, states, m)


def trial_physics(
    ask_keys: jax.Array, spec: randomize.RandomizeSpec, n_rollouts: int, n_body: int
) -> randomize.Factors:
    """This trial's physics factors, (R, H, ...): run r's H rollouts sampled
    (:func:`cpgjax.physics.randomize.sample`) from its ask key folded with
    :data:`PHYSICS_TAG`. A function of the run's own key only, so a run's physics does not
    depend on the batch it runs in, and a resumed run (keys restored) draws the same."""
    return jax.vmap(
        lambda k: randomize.sample(jax.random.fold_in(k, PHYSICS_TAG), spec, n_rollouts, n_body)
    )(ask_keys)


#: :func:`trial_physics` compiled (spec, H and the body count static), shared by every
#: group of the process.
trial_physics_jit = jax.jit(trial_physics, static_argnums=(1, 2, 3))


def run_steps(learner: L.Learner):
    """``(ask, tell)`` of a learner over a group's runs: ``ask`` vmapped, ``tell`` run by run
    (:func:`per_run`, so a run's bits do not depend on its batch)."""
    return jax.vmap(learner.ask), per_run(learner.tell)


class HostSteps:
    """A learner's :func:`run_steps` and vmapped ``init``, each compiled once (a group's
    :class:`RunGroup` uses them; groups of one learner may share them)."""

    def __init__(self, learner: L.Learner):
        ask, tell = run_steps(learner)
        self.ask = jax.jit(ask)
        self.tell = jax.jit(tell)
        self.init = jax.jit(jax.vmap(learner.init, in_axes=(0, None, 0, 0)))


class RunGroup:
    """A group of runs of one learner on the host: its states, keys, hypers and history.

    ``history[k]`` lists one (R,) array per trial for every metric of :func:`trial_metrics`
    (and :func:`advance`'s outcomes), as :func:`run_trials` records them.
    ``physics``: the randomised physics of every rollout (:func:`trial_physics`), None for
    the nominal model. ``steps``: the learner's compiled :class:`HostSteps` (built if not
    given)."""

    def __init__(
        self,
        learner: L.Learner,
        hypers,
        keys: jax.Array,
        physics: randomize.RandomizeSpec | None = None,
        steps: HostSteps | None = None,
    ):
        self.learner = learner
        self.steps = HostSteps(learner) if steps is None else steps
        self.hypers = hypers
        self.keys = keys
        self.physics = physics
        self.states = None
        self.history: dict[str, list[np.ndarray]] = {}
        self._ask_keys = None
        self._proposal = None

    @property
    def n_runs(self) -> int:
        return int(self.keys.shape[0])

    def initial_states(self, theta0, initial_returns):
        """The runs' first states: ``init`` with the init keys, ``theta0`` and each run's
        return of ``theta0`` (R,) (the critic's start)."""
        r0 = jnp.asarray(initial_returns, jnp.float32)
        return self.steps.init(init_keys(self.keys), theta0, self.hypers, r0)

    def start(self, theta0, initial_returns) -> None:
        self.states = self.initial_states(theta0, initial_returns)

    def compile(self, theta0, initial_returns) -> None:
        """Compile init, ask and tell for this group's shapes (pure: nothing of the group
        changes), so that timing a trial does not time a compilation."""
        states = self.initial_states(theta0, initial_returns)
        _, _, proposal, states = propose(self.steps.ask, self.keys, states, self.hypers)
        returns = jnp.zeros(proposal[0].shape[:2], jnp.float32)
        jax.block_until_ready(self.steps.tell(*proposal, returns, states, self.hypers))

    def all_stopped(self) -> bool:
        """Every run stopped by its gate (never for an ungated group)."""
        return gated(self.states) and bool(np.all(np.asarray(self.states.stopped)))

    def propose(self) -> jax.Array:
        """This trial's populations (R, H, P) (the rest of the proposal is kept for
        :meth:`learn`)."""
        self.keys, self._ask_keys, self._proposal, self.states = propose(
            self.steps.ask, self.keys, self.states, self.hypers
        )
        return self._proposal[0]

    def factors(self, n_rollouts: int, n_body: int):
        """This trial's physics factors (R, H, ...), after :meth:`propose`; None if nominal."""
        if self.physics is None:
            return None
        return trial_physics_jit(self._ask_keys, self.physics, n_rollouts, n_body)

    def learn(self, returns) -> dict:
        """Tell every run its returns (R, H) for this trial's proposal; the trial's metrics."""
        proposal, self._proposal = self._proposal, None
        states, m = self.steps.tell(*proposal, returns, self.states, self.hypers)
        self.states = states
        return trial_metrics(returns, states, m)

    def record(self, metrics: dict) -> None:
        """Append per-trial metrics, (n, R) each, to the history."""
        for k, v in metrics.items():
            self.history.setdefault(k, []).extend(np.asarray(v))

    def theta(self) -> np.ndarray:
        """The runs' current parameters (R, P)."""
        return np.asarray(L.current_theta(self.states))

    def stopped_at(self) -> list[int | None] | None:
        """Per run, the trial at which the gate stopped it (None: never); None if ungated."""
        if not gated(self.states):
            return None
        st = np.stack(self.history["stopped"], axis=0)  # (T, R)
        return [int(np.argmax(col)) + 1 if col.any() else None for col in st.T]


def advance(
    groups: Sequence[RunGroup],
    rollout: Callable,
    n_body: int | None = None,
    *,
    outcomes: bool = False,
) -> list[dict]:
    """One trial of every group in ``groups`` with ONE engine call: their populations
    concatenated along the run axis into ``rollout(population (sum R, H, P), physics=...)``
    (``physics`` passed only where the group randomises it; ``n_body``: the model's body
    count, needed then), the returns split back. Returns each group's metrics, (1, R) each:
    :func:`trial_metrics`, and with ``outcomes`` each run's ``mean_distance`` (m, over its H
    rollouts) and ``diverged`` (its diverged rollouts)."""
    populations = [g.propose() for g in groups]
    population = populations[0] if len(groups) == 1 else jnp.concatenate(populations, axis=0)
    kw = {}
    if any(g.physics is not None for g in groups):
        if len(groups) > 1:  # one engine call has one model variant per rollout: one spec
            raise ValueError("randomised physics applies to a single group of runs")
        kw["physics"] = groups[0].factors(int(population.shape[1]), int(n_body))
    result = rollout(population, **kw)
    returns = jnp.asarray(result.ret, jnp.float32)
    out, start = [], 0
    for g, pop in zip(groups, populations, strict=True):
        n = int(pop.shape[0])
        m = g.learn(returns if len(groups) == 1 else returns[start : start + n])
        m = {k: np.asarray(v)[None] for k, v in m.items()}
        if outcomes:
            distance = np.asarray(result.distance, np.float64)[start : start + n]
            m["mean_distance"] = distance.mean(axis=1)[None]
            m["diverged"] = np.asarray(result.diverged)[start : start + n].sum(axis=1)[None]
        out.append(m)
        start += n
    return out


def run_trials(
    groups: Sequence[RunGroup],
    advance_chunk: Callable[[list[RunGroup], int], list[dict]],
    n_trials: int,
    *,
    start: int = 0,
    chunk: Callable[[int], int] | None = None,
    on_trial: Callable[[int, list[RunGroup], list[dict], float], Any] | None = None,
    after_chunk: Callable[[int], bool] | None = None,
) -> int:
    """The trial loop: trials ``start + 1 .. n_trials`` of ``groups``, recorded in their
    histories. Each step advances the groups that still run (a group whose runs have all
    stopped leaves the engine call) by ``chunk(trial)`` trials (default 1):
    ``advance_chunk(live groups, n)`` returns each group's metrics, (n, R) each (e.g.
    :func:`advance`; the trainer's on-device chunk on MJX). The loop ends when every run has
    stopped (the rest of a chunk is dropped: it only repeats masked states) or the budget is
    spent. ``on_trial(trial, live groups, their metrics of that trial, seconds per trial)``
    follows every trial; ``after_chunk(trial)`` every step, True ending the loop. Returns the
    last trial run."""
    trial = start
    while trial < n_trials:
        live = [g for g in groups if not g.all_stopped()]
        if not live:
            break
        n = 1 if chunk is None else chunk(trial)
        t0 = time.perf_counter()
        metrics = advance_chunk(live, n)
        dt = (time.perf_counter() - t0) / n
        for i in range(n):
            trial += 1
            now = [{k: v[i] for k, v in m.items()} for m in metrics]
            if on_trial is not None:
                on_trial(trial, live, now, dt)
            if all("stopped" in m and np.all(m["stopped"]) for m in now):
                break
        for g, m in zip(live, metrics, strict=True):
            g.record({k: v[: i + 1] for k, v in m.items()})
        if after_chunk is not None and after_chunk(trial):
            break
    return trial


def make_group(config: TrainConfig, engine, seeds: Sequence[int], *, gate: bool = True):
    """The runs of ``config`` for ``seeds`` as one :class:`RunGroup`, built as the trainer
    builds them (:mod:`cpgjax.training.build`; ``gate=False``: the bare learner)."""
    learner = make_learner(config, engine, gate=gate)
    runs = cross_runs(config, seeds, None)
    physics = None if config.randomize is None else randomize.parse_spec(config.randomize)
    return RunGroup(learner, stack_hypers(learner, runs), run_keys(seeds), physics)
