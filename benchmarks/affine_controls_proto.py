"""Prototype, not part of the package: native-backend controls from a cached affine map.

The paper's controller is open loop and **linear in theta**: the CPG does not depend on
theta, the DMP forcing is ``sum(psi * w)`` and the DMP is a linear ODE, so (RK4 included)
every target is ``targets_t(theta) = f0_t + J_t theta`` from the fixed start state. This
script measures what computing the native backend's controls that way would buy: ``f0`` and
``J`` come from one controller run of the P+1 thetas ``0, e_1, ..., e_P`` (cached per
engine; ``P x n_steps x n_targets`` floats: 8 MB for the NAO's 10 s episode), after which a
call's controls are one matrix product instead of a ``lax.scan`` of CPG + DMP steps.

It monkeypatches ``Engine._controls_fn`` / ``ctrl_state0_batched`` (record=False only) and
prints one ``cpgjax.bench.bench_row`` JSON row::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/affine_controls_proto.py nao 10 10

Set ``OPENBLAS_NUM_THREADS=1``: OpenBLAS worker threads spin after a multi-threaded matrix
product and steal the cores from MuJoCo's rollout threads (measured: NAO batch 10, engine
0.40 s vs raw 0.29 s with threaded BLAS, 0.37 vs 0.35 s single-threaded).
"""

from __future__ import annotations

import json
import sys
import types

import jax.numpy as jnp
import numpy as np

from cpgjax import bench
from cpgjax.physics import engine as E

_scan_fn = E.Engine._controls_fn
_scan_state0 = E.Engine.ctrl_state0_batched


def affine_tables(self):
    """(f0 (n_steps, K), J (P, n_steps * K)) from the scan run on 0, e_1, ..., e_P."""
    if "affine" not in self._cache:
        p = self.n_params
        basis = jnp.asarray(np.vstack([np.zeros(p), np.eye(p)]), jnp.float32)
        state, outs, done = _scan_state0(self, p + 1), [], 0
        while done < self.n_steps:
            seg = min(self.segment_steps, self.n_steps - done)
            state, out = _scan_fn(self, seg)(state, basis)
            outs.append(np.asarray(out.targets, np.float64))
            done += seg
        t = np.concatenate(outs, axis=1)  # (P + 1, n_steps, K)
        self._cache["affine"] = (t[0], (t[1:] - t[0]).reshape(p, -1))
    return self._cache["affine"]


def affine_controls_fn(self, n_steps):
    f0, jac = affine_tables(self)
    k = f0.shape[1]

    def fn(offset, thetas):  # the "controller state" is the segment's first step
        th = np.asarray(thetas, np.float64)
        cols = slice(offset * k, (offset + n_steps) * k)
        targets = f0[offset : offset + n_steps].reshape(-1) + th @ jac[:, cols]
        out = types.SimpleNamespace(targets=targets.reshape(th.shape[0], n_steps, k))
        return offset + n_steps, out

    return fn


def install() -> None:
    E.Engine._controls_fn = affine_controls_fn
    E.Engine.ctrl_state0_batched = lambda self, batch: 0


if __name__ == "__main__":
    robot, batch, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    repeats = int(sys.argv[4]) if len(sys.argv) > 4 else 5
    install()
    row = bench.bench_row(robot, "native", batch, seconds, repeats=repeats)
    row["backend"] = "native-affine-prototype"
    print(json.dumps(row))
