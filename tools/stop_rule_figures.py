"""Figures of the Cacla stop rule: final progress with the stop on and off, per learner.

P = 20, theta0 = 0, 20 seeds (keys split(key(2), 20)), 300 trials, on the two objectives of
the learner tests: exp((3 - |theta - c|^2) / 2) - 1 with c_i = sqrt(2.5 / 20), and
-|theta - 1|^2. Progress is the fraction of the way from R(0) to the optimum; a stopped
run's progress is that of its frozen parameters. Per learner and objective it prints the
median final progress with the stop on and off, how many runs stopped and when, and the
smallest ratio (stop on / stop off) of one seed's progress.

    .venv/bin/python tools/stop_rule_figures.py [LEARNER ...]   # enac0.1 enac10 power ...
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.learners import cacla, enac, make_learner, optimise, power

P, N = 20, 300
C = float(np.sqrt(2.5 / 20))


def exp_objective(theta):
    return jnp.exp((3 - jnp.sum((theta - C) ** 2)) / 2) - 1


def quad_objective(theta):
    return -jnp.sum((theta - 1.0) ** 2)


OBJECTIVES = {"exp": (exp_objective, C), "quad": (quad_objective, 1.0)}
LEARNERS = {
    "enac0.1": lambda: enac(lr=0.1, feature="natural"),
    "enac10": lambda: enac(lr=10.0, feature="natural"),
    "power": power,
    "cmaes": lambda: make_learner("cmaes"),
    "openes": lambda: make_learner("openes"),
    "snes": lambda: make_learner("snes"),
}


def main(names: list[str]) -> None:
    keys = jax.random.split(jax.random.key(2), 20)
    for name in names or list(LEARNERS):
        for oname, (f, optimum) in OBJECTIVES.items():
            r0, r_star = float(f(jnp.zeros(P))), float(f(jnp.full(P, optimum)))
            out = {}
            for window in (60, 0):
                learner = cacla(LEARNERS[name](), stop_window=window)
                t0 = time.perf_counter()
                _, m = jax.vmap(
                    lambda k, lrn=learner, f=f: optimise(lrn, f, k, jnp.zeros(P), None, N)
                )(keys)
                progress = (np.asarray(m["theta_return"])[:, -1] - r0) / (r_star - r0)
                stopped = np.asarray(m["stopped"])
                at = np.where(stopped[:, -1], np.argmax(stopped, axis=1) + 1, -1)
                out[window] = (progress, at, time.perf_counter() - t0)
            on, at, _ = out[60]
            off = out[0][0]
            ratio = on / np.where(off != 0, off, 1.0)
            when = f"{at[at > 0].min()}-{at.max()}" if np.any(at > 0) else "-"
            print(
                f"{name:8s} {oname:4s} median progress: stop on {np.median(on):.3f}, "
                f"off {np.median(off):.3f} (min {off.min():.3f}) | stopped {np.sum(at > 0)}/20 "
                f"at {when} | min ratio {ratio.min():.3f}, below 0.9: {np.sum(ratio < 0.9)}",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:])
