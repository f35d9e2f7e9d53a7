"""The three-layer controller: CPG network (RG + PF) -> periodic DMPs (DA) -> joint targets.

Paper section 2.1 and Fig. 2: each controlled joint has one DMP, clocked by the output
``A_i`` and phase ``W_i`` of the CPG cell assigned to it. The DMP output ``y`` in ~[-1, 1]
maps to a joint target ``offset + scale * y`` (radians; a negative scale mirrors a joint).

* **Weight sharing.** Joints that mirror each other share one row of learned weights
  (paper section 3.1: left/right symmetry halves the crawl's 8 joints to 4 learned rows);
  each is still clocked by its own cell, so the right side's forcing is the left side's
  shape played at the right cell's (anti-phase) phase. A joint with ``weight_row = -1``
  has no learned weights (f = 0).
* **Followers.** Joints that are not clocked themselves but follow a clocked joint's DMP
  output, ``target = offset + gain * y_leader`` (e.g. the NAO's elbows follow the shoulder
  pitch, paper section 3.1).
* **Phase lags.** A joint may run ``joint_phase`` rad ahead of its cell (beyond the paper,
  which clocks every joint of a cell in phase): its DMP sees the clock ``r sin(W + phase)``
  and its basis functions the phase ``W + phase``, as if clocked by a cell shifted by that
  much. A knee lagging its hip by a quarter cycle lifts the foot while the hip swings it
  forward; a learned shape still plays relative to the joint's own phase. 0 (the default)
  is the paper's controller, value for value.

The CPG and the DMPs are integrated together by one RK4 step per control step, so the DMP
sees the clock at the RK4 stages too. ``tau = 1/omega_i`` uses the cell's instantaneous
frequency, which is the paper's ``1/omega_i`` when omega1 = omega2.

The policy parameter vector theta of the learners is ``weights.reshape(-1)`` with
``weights`` of shape (n_learned_rows, n_basis).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.control import cpg, dmp
from cpgjax.control.gaits import Gait

Array = jax.Array


class ControllerParams(NamedTuple):
    """Everything the controller needs; all arrays, so the whole tuple can be traced."""

    cpg: cpg.CPGParams
    dmp: dmp.DMPParams
    joint_cell: Array  # (J,) int, CPG cell (0-based) clocking each DMP joint
    weight_row: Array  # (J,) int, learned-weight row of each joint; -1 = none
    offset: Array  # (J,) rad, target at y = 0
    scale: Array  # (J,) rad per unit y (sign mirrors)
    joint_phase: Array  # (J,) rad, each joint's phase lead over its cell (0: in phase)
    follower_leader: Array  # (F,) int, index of the DMP joint each follower follows
    follower_gain: Array  # (F,) rad per unit y of the leader
    follower_offset: Array  # (F,) rad


class ControllerState(NamedTuple):
    cpg: cpg.CPGState  # (n_cells,) fields
    dmp: dmp.DMPState  # (J,) fields


class ControllerOutput(NamedTuple):
    """Per-step outputs (stacked over time by :func:`rollout`)."""

    targets: Array  # (J + F,) joint targets, rad: DMP joints first, then followers
    y: Array  # (J,) DMP outputs
    y_dot: Array  # (J,) dy/dt


def make_params(
    gait: Gait,
    joint_cell: Sequence[int],
    weight_row: Sequence[int],
    offset: Sequence[float],
    scale: Sequence[float],
    *,
    joint_phase: Sequence[float] | None = None,
    follower_leader: Sequence[int] = (),
    follower_gain: Sequence[float] = (),
    follower_offset: Sequence[float] = (),
    ascending_freq: float = 1.0,
    descending_freq: float | None = None,
    n_basis: int = dmp.N_BASIS,
    amp_mode: str = "unit",
    dtype=jnp.float32,
) -> ControllerParams:
    """Assemble controller parameters, validating indices and shapes."""
    j = len(joint_cell)
    joint_phase = [0.0] * j if joint_phase is None else list(joint_phase)
    named = (("weight_row", weight_row), ("offset", offset), ("scale", scale))
    for name, seq in (*named, ("joint_phase", joint_phase)):
        if len(seq) != j:
            raise ValueError(f"{name} has {len(seq)} entries but there are {j} controlled joints")
    if j == 0:
        raise ValueError("a controller needs at least one controlled joint")
    bad = [c for c in joint_cell if not 0 <= c < gait.n_cells]
    if bad:
        raise ValueError(
            f"joint_cell names cells {bad} but gait {gait.name!r} has cells 0..{gait.n_cells - 1}"
        )
    rows = [r for r in weight_row if r >= 0]
    if rows and sorted(set(rows)) != list(range(max(rows) + 1)):
        raise ValueError(
            f"weight_row must use every row 0..max without gaps (-1 = not learned), got "
            f"{list(weight_row)}"
        )
    f = len(follower_leader)
    if not (len(follower_gain) == f and len(follower_offset) == f):
        raise ValueError("follower_leader, follower_gain and follower_offset must match in length")
    bad = [i for i in follower_leader if not 0 <= i < j]
    if bad:
        raise ValueError(f"followers lead from joints {bad}, but joints are 0..{j - 1}")
    arr = lambda v, t=dtype: jnp.asarray(np.asarray(v), t).reshape(-1)  # noqa: E731
    return ControllerParams(
        cpg=gait.cpg_params(
            ascending_freq=ascending_freq, descending_freq=descending_freq, dtype=dtype
        ),
        dmp=dmp.make_params(n_basis, amp_mode=amp_mode, dtype=dtype),
        joint_cell=arr(joint_cell, jnp.int32),
        weight_row=arr(weight_row, jnp.int32),
        offset=arr(offset),
        scale=arr(scale),
        joint_phase=arr(joint_phase),
        follower_leader=arr(follower_leader, jnp.int32),
        follower_gain=arr(follower_gain),
        follower_offset=arr(follower_offset),
    )


def n_learned_rows(params: ControllerParams) -> int:
    """Number of learned weight rows L (static: read from concrete params)."""
    rows = np.asarray(params.weight_row)
    return int(rows.max()) + 1 if rows.size and rows.max() >= 0 else 0


def n_params(params: ControllerParams) -> int:
    """Size P of the policy vector theta = weights.reshape(-1)."""
    return n_learned_rows(params) * int(params.dmp.centers.shape[0])


def init_state(params: ControllerParams, phases=None, *, amplitude=None) -> ControllerState:
    """Start state: CPG phases at ``phases`` (default 0) and amplitude ``amplitude``
    (default: already at its target R, so the clock is steady from t = 0); DMPs at rest."""
    n = params.cpg.ascending_freq.shape[0]
    dtype = params.dmp.alpha.dtype
    phase = jnp.zeros((n,), dtype) if phases is None else jnp.asarray(phases, dtype)
    amp = params.cpg.target_amplitude if amplitude is None else jnp.full((n,), amplitude, dtype)
    return ControllerState(
        cpg=cpg.CPGState(amplitude=jnp.asarray(amp, dtype), phase=phase),
        dmp=dmp.init_state(params.joint_cell.shape[0], dtype=dtype),
    )


def joint_weights(params: ControllerParams, weights: Array) -> Array:
    """Per-joint weight rows (J, N) from learned rows (L, N); unlearned joints get zeros."""
    n_basis = params.dmp.centers.shape[0]
    padded = jnp.concatenate([weights.reshape(-1, n_basis), jnp.zeros((1, n_basis), weights.dtype)])
    return padded[jnp.where(params.weight_row >= 0, params.weight_row, padded.shape[0] - 1)]


def joint_phases(params: ControllerParams, cell_phase: Array) -> Array:
    """Each joint's clock phase, its cell's ``W`` plus its ``joint_phase`` (..., J) from the
    cells' phases (..., n_cells)."""
    return cell_phase[..., params.joint_cell] + params.joint_phase


def derivatives(params: ControllerParams, state: ControllerState, jw: Array) -> ControllerState:
    """Joint time derivative of CPG and DMPs (``jw``: per-joint weights (J, N))."""
    d_cpg = cpg.derivatives(params.cpg, state.cpg)
    freq = cpg.frequency(params.cpg, state.cpg)[params.joint_cell]
    phase = joint_phases(params, state.cpg.phase)
    clock = state.cpg.amplitude[params.joint_cell] * jnp.sin(phase)  # A_i at the joint's phase
    d_dmp = dmp.derivatives(state.dmp, clock, phase, freq, jw, params.dmp)
    return ControllerState(cpg=d_cpg, dmp=d_dmp)


def targets(params: ControllerParams, state: ControllerState) -> ControllerOutput:
    """Joint targets of the current state: DMP joints, then followers."""
    y = state.dmp.y
    joint = params.offset + params.scale * y
    follow = params.follower_offset + params.follower_gain * y[params.follower_leader]
    freq = cpg.frequency(params.cpg, state.cpg)[params.joint_cell]
    return ControllerOutput(
        targets=jnp.concatenate([joint, follow]), y=y, y_dot=dmp.velocity(state.dmp, freq)
    )


#: Largest RK4 step (s) the controller takes; :func:`substeps_for` splits a control step
#: into this many. The ascending/descending switch is a sigmoid of gain 100, only a few ms
#: wide: at 10 ms steps RK4's phase error reaches 3e-3 rad over 2 s when omega1 != omega2,
#: at 2.5 ms it is 7e-6 rad (tests/test_cpg.py). With omega1 = omega2 10 ms gives 1e-8.
MAX_INTEGRATION_STEP = 0.0025


def substeps_for(dt: float, max_step: float = MAX_INTEGRATION_STEP) -> int:
    """Number of RK4 substeps so that each is at most ``max_step`` seconds."""
    return max(1, int(np.ceil(dt / max_step - 1e-9)))


def check_step(params: ControllerParams, dt: float, substeps: int = 1) -> None:
    """Refuse a control step that RK4 cannot integrate stably (concrete params only).

    Besides the CPG's amplitude mode (:func:`cpg.check_step`), the DMP's linear part
    ``tau dz/dt = alpha (beta (g - y) - z)``, ``tau dy/dt = z``, ``tau dg/dt = -alpha_g g``
    decays at rates up to ``omega_max |s|`` with ``s`` the roots of ``s^2 + alpha s +
    alpha beta`` (a double root at ``-alpha/2`` for the paper's beta = alpha/4) and
    ``omega_max`` the cells' largest frequency. Past ``|lambda h| = 2.785`` RK4 blows up
    (y -> inf); weights, amp and the clock only force the DMP and never destabilise it.
    """
    h = dt / substeps
    cpg.check_step(params.cpg, h)
    try:
        alpha, beta, alpha_g = (
            float(np.asarray(x)) for x in (params.dmp.alpha, params.dmp.beta, params.dmp.alpha_g)
        )
        freq = max(
            float(np.max(np.asarray(params.cpg.ascending_freq))),
            float(np.max(np.asarray(params.cpg.descending_freq))),
        )
        gains = [np.asarray(x) for x in (params.dmp.amp, params.dmp.forcing_gain)]
    except (TypeError, jax.errors.TracerArrayConversionError):  # traced: nothing to check
        return
    if not all(np.isfinite(g).all() for g in gains):
        raise ValueError(f"DMP amp must be finite, got {[g.tolist() for g in gains]}")
    if not (alpha > 0 and np.isfinite(alpha) and beta >= 0 and np.isfinite(beta)):
        raise ValueError(f"DMP alpha must be positive and beta >= 0, got {alpha!r}, {beta!r}")
    rate = max(float(np.max(np.abs(np.roots([1.0, alpha, alpha * beta])))), alpha_g) * freq
    if rate * h > cpg.RK4_STABLE:
        raise ValueError(
            f"DMP alpha {alpha:g} at {freq:g} Hz is too stiff for RK4 steps of {h:g} s "
            f"(rate*h = {rate * h:.3g} > {cpg.RK4_STABLE}); lower alpha or the frequency, or "
            "use more controller substeps"
        )


def step(
    params: ControllerParams,
    state: ControllerState,
    weights: Array,
    dt: float,
    substeps: int = 1,
) -> tuple[ControllerState, ControllerOutput]:
    """Advance CPG + DMPs by ``dt`` seconds in ``substeps`` RK4 steps; return the targets."""
    jw = joint_weights(params, weights)
    h = dt / substeps

    def substep(_, s):
        return cpg.rk4(lambda x: derivatives(params, x, jw), s, h)

    # A loop, not an unrolled Python for: XLA compiles one RK4 step instead of ``substeps``
    # copies (GhostDog's 7 substeps made the controller 7x slower to compile, same values).
    state = jax.lax.fori_loop(0, substeps, substep, state) if substeps > 1 else substep(0, state)
    return state, targets(params, state)


def rollout(
    params: ControllerParams,
    state: ControllerState,
    weights: Array,
    dt: float,
    n_steps: int,
    substeps: int = 1,
) -> tuple[ControllerState, ControllerOutput]:
    """Run ``n_steps`` control steps; outputs stacked over time (leading axis n_steps)."""

    def body(s, _):
        return step(params, s, weights, dt, substeps)

    return jax.lax.scan(body, state, None, length=n_steps)


def basis_gram(params: ControllerParams, state: ControllerState, dt: float, n_steps: int) -> Array:
    """Gram matrix G = sum_t psi_t psi_t^T of normalised basis activations, block-diagonal
    over learned rows (a row's block sums over every joint that shares it). Shape (P, P).

    Used by eNAC's ``feature="paper"`` (paper Algorithm 2.2.3, Psi_h = sigma^2 G eps_h). The
    CPG has no feedback from the body, so G is a fixed property of the episode.
    """
    n_rows = n_learned_rows(params)
    n_basis = int(params.dmp.centers.shape[0])
    traj = cpg.simulate(params.cpg, state.cpg, dt, n_steps)
    psi = dmp.basis(joint_phases(params, traj.phase), params.dmp)  # (T, J, N)
    onehot = jax.nn.one_hot(params.weight_row, n_rows)  # (J, L); -1 rows -> all zero
    blocks = jnp.einsum("tjn,tjm,jl->lnm", psi, psi, onehot)  # (L, N, N)
    g = jnp.zeros((n_rows * n_basis, n_rows * n_basis), psi.dtype)
    for l in range(n_rows):
        sl = slice(l * n_basis, (l + 1) * n_basis)
        g = g.at[sl, sl].set(blocks[l])
    return g
