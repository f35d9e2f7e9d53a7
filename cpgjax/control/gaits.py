"""Gait library: H/K symmetry-group elements -> coupling and phase-offset matrices.

Paper section 2.1.1 (after Golubitsky & Stewart 2003): a gait of the 4-cell network is given by
spatio-temporal group elements ``((ab), (cd), theta)``. Each element couples the cell pairs
(a, b) and (c, d) and sets

    P_ba = theta, P_dc = theta, P_ab = -theta, P_cd = -theta

(the paper's example: ``((13), (24), theta)`` sets P_31 = P_42 = theta, P_13 = P_24 = -theta).
With the CPG coupling ``K_i = sum_j w_ji r_j sin(W_j - W_i - P_ji)`` the locked state has
``W_j - W_i = P_ji``, so cell b leads cell a by theta.

Cells are numbered from 1 in group elements, as in the paper: 1 left shoulder / left front hip,
2 right shoulder / right front hip, 3 left hip / left rear hip, 4 right hip / right rear hip.
Six-legged gaits continue the same order, front to rear with left before right: 1 left front,
2 right front, 3 left middle, 4 right middle, 5 left rear, 6 right rear.

The phase offsets must be consistent: around every cycle of coupled cells they must sum to
0 mod 2 pi, otherwise no phase-locked solution exists. :func:`check_consistency` refuses an
inconsistent coupling and names the offending cycle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cpgjax.control import cpg

#: Phase shift of the paper's double-suspension gallop, in rad ("a is equal to 2").
GALLOP_SHIFT = 2.0


@dataclass(frozen=True)
class GroupElement:
    """A spatio-temporal symmetry ``((a b), (c d), shift)``; cells numbered from 1."""

    pairs: tuple[tuple[int, int], ...]
    shift: float

    def __repr__(self) -> str:
        ps = ", ".join(f"({a}{b})" for a, b in self.pairs)
        return f"(({ps}), {self.shift:.4g})"


def element(*pairs_and_shift) -> GroupElement:
    """``element((1, 3), (2, 4), math.pi)`` -> ``GroupElement``."""
    *pairs, shift = pairs_and_shift
    return GroupElement(tuple(tuple(p) for p in pairs), float(shift))


@dataclass(frozen=True)
class Gait:
    """A named gait: cell count, the group elements that couple them, and a description."""

    name: str
    n_cells: int
    elements: tuple[GroupElement, ...]
    description: str = ""
    cell_names: tuple[str, ...] = field(default=())

    @property
    def phase_offset(self) -> np.ndarray:
        return coupling_matrices(self.n_cells, self.elements)[1]

    @property
    def coupling(self) -> np.ndarray:
        return coupling_matrices(self.n_cells, self.elements)[0]

    def target_phases(self) -> np.ndarray:
        """Locked phase of every cell relative to cell 1, wrapped to (-pi, pi]."""
        return target_phases(self.coupling, self.phase_offset)

    def cpg_params(self, **kwargs) -> cpg.CPGParams:
        """CPG parameters for this gait; keyword arguments go to :func:`cpg.make_params`."""
        return cpg.make_params(self.coupling, self.phase_offset, **kwargs)


def coupling_matrices(
    n_cells: int, elements: Sequence[GroupElement], weight: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Coupling weights ``w[j, i]`` and phase offsets ``P[j, i]`` from group elements.

    Raises ``ValueError`` for a cell label outside 1..n_cells, a pair coupled twice with
    different shifts, or an inconsistent set of offsets.
    """
    w = np.zeros((n_cells, n_cells))
    p = np.zeros((n_cells, n_cells))
    for el in elements:
        for pair in el.pairs:
            if len(pair) != 2:
                raise ValueError(f"group element {el!r}: each pair needs two cells, got {pair}")
            a, b = pair
            for c in (a, b):
                if not (isinstance(c, int | np.integer) and 1 <= c <= n_cells):
                    raise ValueError(
                        f"group element {el!r} names cell {c!r}; cells are numbered 1..{n_cells}"
                    )
            if a == b:
                raise ValueError(f"group element {el!r} couples cell {a} to itself")
            i, j = a - 1, b - 1
            if w[j, i] and not _same_angle(p[j, i], el.shift):
                raise ValueError(
                    f"cells {a} and {b} are coupled twice with different shifts "
                    f"({p[j, i]:.4g} and {el.shift:.4g} rad)"
                )
            # P_ba = theta: W_b - W_a = theta at lock.
            w[j, i] = w[i, j] = weight
            p[j, i] = el.shift
            p[i, j] = -el.shift
    check_consistency(w, p)
    return w, p


def _same_angle(x: float, y: float, tol: float = 1e-6) -> bool:
    return abs(math.remainder(x - y, 2 * math.pi)) < tol


def check_consistency(coupling, phase_offset, tol: float = 1e-6) -> None:
    """Raise ``ValueError`` naming a cycle whose phase offsets do not sum to 0 mod 2 pi.

    Walks a spanning tree of the coupling graph from each component's lowest cell, assigns
    every cell the phase implied by the tree, then checks every coupled pair against it. A
    mismatch on edge (u, v) closes the cycle tree-path(u) -> v -> tree-path back.
    """
    w = np.asarray(coupling)
    p = np.asarray(phase_offset)
    n = w.shape[0]
    connected = (w != 0) | (w.T != 0)
    phase = np.full(n, np.nan)
    parent = np.full(n, -1)
    for root in range(n):
        if not np.isnan(phase[root]):
            continue
        phase[root] = 0.0
        stack = [root]
        while stack:
            i = stack.pop()
            for j in range(n):
                if connected[i, j] and np.isnan(phase[j]):
                    phase[j] = phase[i] + p[j, i]  # W_j = W_i + P_ji
                    parent[j] = i
                    stack.append(j)
    for i in range(n):
        for j in range(n):
            if not connected[i, j]:
                continue
            # Antisymmetry of a single coupling: P_ji must equal -P_ij.
            if w[j, i] and w[i, j] and not _same_angle(p[j, i], -p[i, j], tol):
                raise ValueError(
                    f"inconsistent coupling: P[{j + 1},{i + 1}] = {p[j, i]:.4g} but "
                    f"P[{i + 1},{j + 1}] = {p[i, j]:.4g}; they must be opposite (mod 2 pi)"
                )
            off = p[j, i] if w[j, i] else -p[i, j]
            if not _same_angle(phase[j] - phase[i], off, tol):
                cycle = _cycle(parent, i, j)
                total = sum(
                    _edge_offset(w, p, a, b) for a, b in zip(cycle, cycle[1:], strict=False)
                )
                names = " -> ".join(str(c + 1) for c in cycle)
                raise ValueError(
                    f"inconsistent coupling: phase offsets around the cycle {names} sum to "
                    f"{math.remainder(total, 2 * math.pi):.4g} rad, not 0 mod 2 pi; "
                    "no phase-locked gait exists; change one of the shifts on that cycle"
                )


def _edge_offset(w, p, a, b):
    """Phase advance of b over a implied by the coupling between them."""
    return p[b, a] if w[b, a] else -p[a, b]


def _path_to_root(parent, i):
    path = [i]
    while parent[path[-1]] >= 0:
        path.append(parent[path[-1]])
    return path


def _cycle(parent, i, j):
    """Cycle i -> j -> (tree path from j to the common ancestor) -> (back down to i)."""
    pi, pj = _path_to_root(parent, i), _path_to_root(parent, j)
    common = next(c for c in pi if c in pj)
    down_from_j = pj[: pj.index(common) + 1]
    up_to_i = list(reversed(pi[: pi.index(common)]))
    return [i, *down_from_j, *up_to_i]


def target_phases(coupling, phase_offset) -> np.ndarray:
    """Phases implied by the offsets, relative to cell 1 and wrapped to (-pi, pi]."""
    w = np.asarray(coupling)
    p = np.asarray(phase_offset)
    n = w.shape[0]
    phase = np.full(n, np.nan)
    phase[0] = 0.0
    changed = True
    while changed:
        changed = False
        for i in range(n):
            if np.isnan(phase[i]):
                continue
            for j in range(n):
                if np.isnan(phase[j]) and (w[j, i] or w[i, j]):
                    phase[j] = phase[i] + _edge_offset(w, p, i, j)
                    changed = True
    return np.pi - np.mod(np.pi - np.nan_to_num(phase), 2 * np.pi)


# --- the library ---------------------------------------------------------------------------

PI = math.pi
_QUAD_CELLS = ("left front", "right front", "left rear", "right rear")


def _quad(name, e12, e13, e14, description):
    return Gait(
        name,
        4,
        (element((1, 2), (3, 4), e12), element((1, 3), (2, 4), e13), element((1, 4), (2, 3), e14)),
        description,
        _QUAD_CELLS,
    )


_HEX_CELLS = (
    "left front",
    "right front",
    "left middle",
    "right middle",
    "left rear",
    "right rear",
)


def _hexapod(name, ipsilateral, description):
    """A six-cell gait of the hexapod network (Golubitsky, Stewart, Buono & Collins 1998, "A
    modular network for legged locomotion", Physica D 115): each left/right pair anti-phase,
    ``((12), (34), (56), pi)``, and a wave along each side, every leg leading the leg in front
    of it by ``ipsilateral`` rad, ``((13), (24), s)`` and ``((35), (46), s)``. The rear legs
    lead, so the stepping wave runs from back to front, as in insects. ``s`` = pi is the
    tripod (1, 4, 5 against 2, 3, 6), 2 pi/3 the ripple (a third of a cycle between
    neighbours), pi/3 the wave (one leg after another, a sixth of a cycle apart).

    As in the quadruped network, whose every pair of cells is coupled, the diagonal
    neighbours are coupled too, ``((14), (23), s - pi)`` and ``((36), (45), s - pi)`` (the
    phase difference the other elements imply): the ladder alone locks a wave from random
    phases to 0.07 rad in 5 s, with the diagonals to below 0.01 rad."""
    return Gait(
        name,
        6,
        (
            element((1, 2), (3, 4), (5, 6), PI),
            element((1, 3), (2, 4), ipsilateral),
            element((3, 5), (4, 6), ipsilateral),
            element((1, 4), (2, 3), ipsilateral - PI),
            element((3, 6), (4, 5), ipsilateral - PI),
        ),
        description,
        _HEX_CELLS,
    )


def crawl8_elements() -> tuple[GroupElement, ...]:
    """The paper's 8-cell crawl network (Fig. 2, right): pitch cells 1-4, roll cells 5-8.

    The pitch cells form the crawl's 4-cell network. Each roll cell (4 + k) is locked in
    phase with its pitch cell k ("all the other joints are synchronized with the
    correspondent joints controlled by the four-cell architectures, including roll"), and
    the roll cells are coupled among themselves with the same crawl group. The figure draws
    only in-phase and anti-phase links, so no other offset is used.
    """
    pitch = (element((1, 2), (3, 4), PI), element((1, 3), (2, 4), PI), element((1, 4), (2, 3), 0.0))
    roll = (element((5, 6), (7, 8), PI), element((5, 7), (6, 8), PI), element((5, 8), (6, 7), 0.0))
    link = (element((1, 5), (2, 6), 0.0), element((3, 7), (4, 8), 0.0))
    return pitch + roll + link


GAITS: dict[str, Gait] = {
    g.name: g
    for g in (
        _quad(
            "crawl",
            PI,
            PI,
            0.0,
            "hands-and-knees crawl: ipsilateral limbs anti-phase, diagonal limbs in phase "
            "(paper H_c); the 4-cell pitch network",
        ),
        Gait(
            "crawl8",
            8,
            crawl8_elements(),
            "the paper's 8-cell crawl network: 4 pitch cells (crawl) + 4 roll cells in phase "
            "with their pitch cells",
            _QUAD_CELLS + tuple(f"{c} roll" for c in _QUAD_CELLS),
        ),
        _quad(
            "gallop",
            0.0,
            GALLOP_SHIFT,
            GALLOP_SHIFT,
            "double-suspension gallop: front pair in phase, rear pair in phase, rear "
            "leading by a = 2 rad (paper H_g)",
        ),
        _quad("trot", PI, PI, 0.0, "trot: diagonal pairs in phase, the two diagonals anti-phase"),
        _quad("pace", PI, 0.0, PI, "pace: ipsilateral pairs in phase, left and right anti-phase"),
        _quad("bound", 0.0, PI, PI, "bound: front pair and rear pair each in phase, anti-phase"),
        _quad("pronk", 0.0, 0.0, 0.0, "pronk: all four legs in phase"),
        _quad(
            "walk",
            PI,
            -PI / 2,
            PI / 2,
            "lateral-sequence walk: LH, LF, RH, RF a quarter period apart",
        ),
        _hexapod(
            "tripod",
            PI,
            "hexapod tripod: left front, right middle, left rear in phase, the other tripod "
            "anti-phase",
        ),
        _hexapod(
            "ripple",
            2 * PI / 3,
            "hexapod ripple: a back-to-front wave on each side, neighbours a third of a cycle "
            "apart, the two sides half a cycle apart",
        ),
        _hexapod(
            "wave",
            PI / 3,
            "hexapod wave (metachronal): one leg at a time, rear to front, left side then right "
            "side, a sixth of a cycle apart",
        ),
    )
}

#: Gaits by number of legs (one CPG cell per leg): what ``cpgjax robot new`` can assign.
LEG_GAITS = {
    4: ("crawl", "gallop", "trot", "pace", "bound", "pronk", "walk"),
    6: ("tripod", "ripple", "wave"),
}


def get_gait(name: str) -> Gait:
    """Look a gait up by name; an unknown name lists the library."""
    try:
        return GAITS[name]
    except KeyError:
        raise ValueError(
            f"unknown gait {name!r}; available gaits: {', '.join(sorted(GAITS))}"
        ) from None


def custom_gait(name: str, n_cells: int, elements: Sequence[GroupElement], description=""):
    """A user gait from group elements; validated (consistency) on construction."""
    gait = Gait(name, n_cells, tuple(elements), description)
    coupling_matrices(n_cells, gait.elements)
    return gait


def check_gait(
    name: str,
    *,
    seconds: float = 5.0,
    seed: int = 0,
    ascending_freq: float = 1.0,
    descending_freq: float | None = None,
    dt: float = 0.005,
) -> dict:
    """Simulate a gait's network from random initial phases (and zero amplitude) and report
    the steady-state phase of every cell relative to cell 1 against the gait's targets.

    Returns a JSON-ready dict with ``gait``, ``target``, ``measured``, ``error``,
    ``max_error_rad`` and the measured ``period_s`` of cell 1.
    """
    import jax

    g = get_gait(name)
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ValueError(f"--seconds must be positive, got {seconds}")
    if not (0 < dt <= 0.05):
        raise ValueError(f"--dt must be in (0, 0.05] s, got {dt}")
    params = g.cpg_params(ascending_freq=ascending_freq, descending_freq=descending_freq)
    cpg.check_step(params, dt)
    state = cpg.init_state(jax.random.PRNGKey(seed), g.n_cells, amplitude=0.0)
    n = max(2, int(round(seconds / dt)))
    traj = jax.jit(cpg.simulate, static_argnums=(2, 3))(params, state, dt, n)
    phase = np.asarray(traj.phase, np.float64)
    measured = np.asarray(cpg.wrap(phase[-1] - phase[-1, 0]))
    target = g.target_phases()
    error = np.abs(np.asarray(cpg.wrap(measured - target)))
    # Period from the last second's mean phase velocity of cell 1.
    k = max(1, min(n - 1, int(round(1.0 / dt))))
    rate = (phase[-1, 0] - phase[-1 - k, 0]) / (k * dt)
    return {
        "gait": g.name,
        "description": g.description,
        "n_cells": g.n_cells,
        "cell_names": list(g.cell_names) or [str(i + 1) for i in range(g.n_cells)],
        "seconds": float(n * dt),
        "target": [float(x) for x in target],
        "measured": [float(x) for x in measured],
        "error": [float(x) for x in error],
        "max_error_rad": float(error.max()),
        "period_s": float(2 * math.pi / rate),
    }
