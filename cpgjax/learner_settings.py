"""The learners' settings and their checks (paper section 2.2), without JAX.

What a learner may be given, in one place: the allowed values of every traced hyperparameter
(:data:`HYPER_RANGES`, checked by :func:`check_hyperparameter` and, for a whole ``hyper``,
:func:`check_hyper`), and for each factory of :mod:`cpgjax.learners` one check of all its
settings (:data:`CHECKS`: ranges, choices, counts), with the factory's own keywords and
defaults. The factories call their check on their arguments; :func:`check_learner` runs the
check of a learner named as :func:`cpgjax.learners.make_learner` names it, and
:meth:`cpgjax.training.config.TrainConfig.validate` calls it for a run's settings. So a
library call, a configuration and the command line refuse the same values with the same
message, and the command line does so without importing JAX (NumPy only here): a bad
``--sigma`` answers in a fraction of a second (tests/test_cli_startup.py).

This module is ground, like :mod:`cpgjax.learners` (whose package imports JAX, so the light
part lives beside it); :mod:`cpgjax.learners.base` re-exports the range table and checks.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

#: The learners of :data:`cpgjax.learners.LEARNERS`, by name.
LEARNER_NAMES = ("enac", "power", "cmaes", "openes", "snes", "pibb")
#: ``cacla_<learner>``: the learner under the Cacla gate (:func:`cpgjax.learners.cacla`).
GATE_PREFIX = "cacla_"

#: eNAC's features: the paper's sigma^2 G eps (needs the basis Gram matrix) | eps / sigma^2.
FEATURES = ("natural", "paper")
#: eNAC's intercept: unpenalised (free) | the literal pseudo-inverse of [psi, 1] (joint).
BASELINES = ("free", "joint")
#: PoWER's returns -> non-negative weights.
TRANSFORMS = ("shift", "clip")
#: PI^BB's covariance adaptation.
COVARIANCES = ("full", "diag", "fixed")
#: What the Cacla critic learns from: every trial (Cacla) | accepted ones (an ablation).
CRITICS = ("always", "accepted")


# ------------------------------------------------------------------ traced hyperparameters


class Range(NamedTuple):
    """The allowed values of a traced hyperparameter: ``low < x`` (or ``low <= x`` with
    ``closed_low``), and likewise below ``high``; always finite."""

    low: float
    high: float = math.inf
    closed_low: bool = False
    closed_high: bool = False
    choices: tuple[float, ...] | None = None  # a discrete set instead of an interval
    meaning: str = ""  # said after the key in a refusal, e.g. "temperature"

    def __str__(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(f"{c:g}" for c in self.choices)
        if not math.isfinite(self.high):
            return f"a finite number {'>=' if self.closed_low else '>'} {self.low:g}"
        lo, hi = "[" if self.closed_low else "(", "]" if self.closed_high else ")"
        return f"in {lo}{self.low:g}, {self.high:g}{hi}"

    def contains(self, x: np.ndarray) -> np.ndarray:
        if self.choices is not None:
            return np.isin(x, self.choices)
        ok = np.isfinite(x)
        ok &= (x >= self.low) if self.closed_low else (x > self.low)
        if math.isfinite(self.high):
            ok &= (x <= self.high) if self.closed_high else (x < self.high)
        return ok


#: Every traced hyperparameter of the learners and the values it may take: the one table the
#: factories, :func:`check_hyper` (library calls, the trainer's per-run values) and hence the
#: command line check against.
HYPER_RANGES = {
    "lr": Range(0.0),  # eNAC alpha, the ES mean's learning rate
    "sigma": Range(0.0),  # exploration std: 0 would never explore (and eNAC divides by it)
    "beta": Range(0.0, 1.0, closed_high=True),  # Cacla critic rate
    "h": Range(0.0, closed_low=True, meaning="temperature"),  # PI^BB's
    "covar_lr": Range(0.0, 1.0, closed_low=True, closed_high=True),  # PI^BB covariance rate
    "paper_feature": Range(0.0, choices=(0.0, 1.0)),  # eNAC per-run feature: 1 = paper's
}


def check_hyperparameter(name: str, value) -> Any:
    """Refuse a traced hyperparameter outside :data:`HYPER_RANGES` with one ValueError naming
    the key, the value and the allowed range (also a value that overflows or underflows to 0
    in float32, the dtype the traced hyperparameters get). ``value`` may be a scalar or an
    array of per-run values (every entry is checked; the first bad one is named). Returns
    ``value`` unchanged (a Python float for a Python number)."""
    allowed = HYPER_RANGES[name]
    key = f"{name} ({allowed.meaning})" if allowed.meaning else name
    try:
        x = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{key} must be {allowed}, got {value!r}") from None
    if isinstance(value, bool) or x.dtype == bool:
        raise ValueError(f"{key} must be {allowed}, got {value!r}")
    ok = allowed.contains(x)
    if allowed.choices is None:
        with np.errstate(over="ignore"):
            x32 = np.abs(x.astype(np.float32))
        ok &= np.isfinite(x32) & ((x32 >= np.finfo(np.float32).tiny) | (x == 0.0))
    if not np.all(ok):
        bad = x.reshape(-1)[np.argmin(ok.reshape(-1))]
        shown = value if np.ndim(value) == 0 else float(bad)
        if allowed.contains(np.asarray(bad)):
            raise ValueError(f"{key} = {shown!r} is out of float32 range (about 1.2e-38 to 3.4e38)")
        raise ValueError(f"{key} must be {allowed}, got {shown!r}")
    return float(value) if isinstance(value, int | float) else value


def _traced(value) -> bool:
    """Whether ``value`` is a JAX tracer (inside ``jit``/``vmap``). Without JAX imported no
    value can be one, so this never imports it."""
    jax = sys.modules.get("jax")
    return jax is not None and isinstance(value, jax.core.Tracer)


def check_hyper(hyper):
    """Check every traced hyperparameter of ``hyper`` with :func:`check_hyperparameter`:
    a ``hyper`` NamedTuple (nested ones such as the Cacla gate's ``inner`` included) or a
    mapping of values by name (keys without a :data:`HYPER_RANGES` entry are left to their
    owner). Fields that are ``None`` or traced (inside ``jit``/``vmap``, where no value exists
    yet) are left alone. Returns ``hyper``."""
    items = hyper.items() if isinstance(hyper, Mapping) else zip(hyper._fields, hyper, strict=True)
    for field, value in items:
        if value is None or _traced(value):
            continue
        if hasattr(value, "_fields"):
            check_hyper(value)
        elif field in HYPER_RANGES:
            check_hyperparameter(field, value)
    return hyper


# ------------------------------------------------------------------ static settings


def check_positive(name: str, value: float) -> float:
    """A factory setting that must be a finite number > 0 (within float32's range): the
    traced ones through their :data:`HYPER_RANGES` entry."""
    if name in HYPER_RANGES:
        return float(check_hyperparameter(name, value))
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def check_n_rollouts(n_rollouts: int) -> int:
    """H must be an integer >= 2 (one rollout cannot separate gradient from baseline)."""
    if isinstance(n_rollouts, bool) or int(n_rollouts) != n_rollouts or n_rollouts < 2:
        raise ValueError(f"n_rollouts must be an integer >= 2, got {n_rollouts!r}")
    return int(n_rollouts)


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    """Refuse an unknown string option, listing the known ones."""
    if value not in choices:
        raise ValueError(f"unknown {name} {value!r}; known: {', '.join(choices)}")
    return value


def _check_optimizer(optimizer):
    if optimizer is not None and not callable(optimizer):
        raise ValueError(f"optimizer must be an optax factory such as optax.sgd, got {optimizer!r}")
    return optimizer


def enac_feature(feature: str | None, gram) -> str:
    """eNAC's feature when none is named: the paper's sigma^2 G eps where a basis Gram matrix
    ``gram`` is given (the trainer always gives the robot's), else the natural eps / sigma^2
    (an objective without a basis, e.g. a test function)."""
    if feature is None:
        return "natural" if gram is None else "paper"
    return check_choice("feature", feature, FEATURES)


# Each factory's check takes the factory's keywords with the factory's defaults (an
# ``optimizer`` of None stands for the factory's optax.sgd), so it can stand in for the
# factory; tests/test_learners.py holds the two signatures to each other. Each returns the
# checked values by name.


def check_enac(
    lr=0.1,
    sigma=0.1,
    n_rollouts=10,
    feature=None,
    ridge=0.0,
    gram=None,
    optimizer=None,
    baseline="free",
) -> dict:
    """:func:`cpgjax.learners.enac`'s settings; ``feature`` resolved (:func:`enac_feature`)."""
    out = {
        "lr": check_positive("lr", lr),
        "sigma": check_positive("sigma", sigma),
        "n_rollouts": check_n_rollouts(n_rollouts),
        "feature": enac_feature(feature, gram),
        "baseline": check_choice("baseline", baseline, BASELINES),
    }
    ridge = float(ridge)
    if not math.isfinite(ridge) or ridge < 0.0:
        raise ValueError(f"ridge must be a finite number >= 0, got {ridge!r}")
    out["ridge"] = ridge
    if out["feature"] == "paper":
        if gram is None:
            raise ValueError(
                "feature='paper' needs gram, the (P, P) Gram matrix of the basis; an "
                "objective without a basis takes feature='natural' (the default without gram)"
            )
        shape = np.shape(gram)
        if len(shape) != 2 or shape[0] != shape[1]:
            raise ValueError(f"gram must be a square (P, P) matrix, got shape {tuple(shape)}")
    _check_optimizer(optimizer)
    return out


def check_power(sigma=0.1, n_rollouts=10, memory=0, transform="shift") -> dict:
    """:func:`cpgjax.learners.power`'s settings."""
    out = {
        "sigma": check_positive("sigma", sigma),
        "n_rollouts": check_n_rollouts(n_rollouts),
        "transform": check_choice("transform", transform, TRANSFORMS),
    }
    if isinstance(memory, bool) or int(memory) != memory or memory < 0:
        raise ValueError(f"memory must be an integer >= 0, got {memory!r}")
    out["memory"] = int(memory)
    return out


def check_cmaes(sigma=0.1, n_rollouts=10, lr=1.0) -> dict:
    """:func:`cpgjax.learners.cmaes`'s settings."""
    return {
        "sigma": check_positive("sigma", sigma),
        "lr": check_positive("lr", lr),
        "n_rollouts": check_n_rollouts(n_rollouts),
    }


def check_openes(sigma=0.1, lr=0.05, n_rollouts=10, optimizer=None, antithetic=True) -> dict:
    """:func:`cpgjax.learners.openes`'s settings (antithetic sampling needs an even H)."""
    out = check_cmaes(sigma, n_rollouts, lr)
    if not isinstance(antithetic, bool):
        raise ValueError(f"antithetic must be True or False, got {antithetic!r}")
    if antithetic and out["n_rollouts"] % 2:
        raise ValueError(f"antithetic sampling needs an even n_rollouts, got {n_rollouts}")
    _check_optimizer(optimizer)
    return {**out, "antithetic": antithetic}


def check_snes(sigma=0.1, lr=1.0, n_rollouts=10, optimizer=None) -> dict:
    """:func:`cpgjax.learners.snes`'s settings."""
    out = check_cmaes(sigma, n_rollouts, lr)
    _check_optimizer(optimizer)
    return out


def check_pibb(
    sigma=0.1, n_rollouts=10, h=10.0, covariance="full", covar_lr=1.0, min_sigma_ratio=0.1
) -> dict:
    """:func:`cpgjax.learners.pibb`'s settings."""
    out = {
        "sigma": check_positive("sigma", sigma),
        "n_rollouts": check_n_rollouts(n_rollouts),
        "covariance": check_choice("covariance", covariance, COVARIANCES),
        "h": float(check_hyperparameter("h", h)),
        "covar_lr": float(check_hyperparameter("covar_lr", covar_lr)),
    }
    ratio = float(min_sigma_ratio)
    if not (math.isfinite(ratio) and ratio >= 0.0):
        raise ValueError(f"min_sigma_ratio must be a finite number >= 0, got {min_sigma_ratio!r}")
    if out["covariance"] == "full" and ratio == 0.0:
        raise ValueError("covariance='full' needs min_sigma_ratio > 0 (its Cholesky factor)")
    return {**out, "min_sigma_ratio": ratio}


def check_cacla(beta=0.5, stop_window=60, stop_tol=0.3, critic="always") -> dict:
    """:func:`cpgjax.learners.cacla`'s settings (all but the learner it wraps)."""
    out = {"beta": float(check_hyperparameter("beta", beta))}
    if (
        isinstance(stop_window, bool)
        or int(stop_window) != stop_window
        or not (stop_window == 0 or stop_window >= 3)
    ):
        raise ValueError(f"stop_window must be 0 (no stop) or an integer >= 3, got {stop_window!r}")
    out["stop_window"] = int(stop_window)
    tol = float(stop_tol)
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ValueError(f"stop_tol must be a finite number >= 0, got {stop_tol!r}")
    out["stop_tol"] = tol
    out["critic"] = check_choice("critic", critic, CRITICS)
    return out


#: The check of each learner factory, by learner name.
CHECKS = {
    "enac": check_enac,
    "power": check_power,
    "cmaes": check_cmaes,
    "openes": check_openes,
    "snes": check_snes,
    "pibb": check_pibb,
}

#: Every factory's keywords, in signature order.
FACTORY_KEYS = {
    "enac": ("lr", "sigma", "n_rollouts", "feature", "ridge", "gram", "optimizer", "baseline"),
    "power": ("sigma", "n_rollouts", "memory", "transform"),
    "cmaes": ("sigma", "n_rollouts", "lr"),
    "openes": ("sigma", "lr", "n_rollouts", "optimizer", "antithetic"),
    "snes": ("sigma", "lr", "n_rollouts", "optimizer"),
    "pibb": ("sigma", "n_rollouts", "h", "covariance", "covar_lr", "min_sigma_ratio"),
}
#: Keywords of the Cacla gate (everything of :func:`cpgjax.learners.cacla` but the learner).
CACLA_KEYS = ("beta", "stop_window", "stop_tol", "critic")


def known_learners() -> tuple[str, ...]:
    """Names accepted by :func:`cpgjax.learners.make_learner` and :func:`check_learner`."""
    return (*LEARNER_NAMES, *(f"{GATE_PREFIX}{n}" for n in LEARNER_NAMES))


def split_name(name: str) -> tuple[str, bool]:
    """``(learner, gated)`` of a learner name (``cacla_enac`` -> ``("enac", True)``)."""
    gate = name.startswith(GATE_PREFIX)
    base_name = name[len(GATE_PREFIX) :] if gate else name
    if base_name not in LEARNER_NAMES:
        raise ValueError(f"unknown learner {name!r}; known: {', '.join(known_learners())}")
    return base_name, gate


def learner_keys(name: str) -> tuple[str, ...]:
    """Every keyword :func:`cpgjax.learners.make_learner` accepts for ``name``: the inner
    learner's factory arguments, then (for ``cacla_`` names) the gate's ``beta``,
    ``stop_window``, ``stop_tol``, ``critic``. Unknown names raise ValueError listing the
    known ones."""
    base_name, gate = split_name(name)
    keys = FACTORY_KEYS[base_name]
    return (*keys, *CACLA_KEYS) if gate else keys


def check_learner(name: str, **kw) -> dict:
    """Check the settings of the learner ``make_learner(name, **kw)`` would build, without
    building it: an unknown keyword, then each factory's own check (:data:`CHECKS`, and
    :func:`check_cacla` for a ``cacla_`` name). Returns the checked values by name."""
    base_name, gate, inner_kw, gate_kw = split_keywords(name, kw)
    out = CHECKS[base_name](**inner_kw)
    return {**out, **check_cacla(**gate_kw)} if gate else out


def split_keywords(name: str, kw: dict) -> tuple[str, bool, dict, dict]:
    """``(base name, gated, the learner's keywords, the Cacla gate's)`` of a learner name
    and its keywords; an unknown keyword raises ValueError naming it and the accepted ones
    (for :func:`check_learner` and :func:`cpgjax.learners.make_learner`)."""
    base_name, gate = split_name(name)
    accepted = learner_keys(name)
    for k in kw:
        if k not in accepted:
            raise ValueError(
                f"{name} has no hyperparameter {k!r}; its hyperparameters: {', '.join(accepted)}"
            )
    inner = {k: v for k, v in kw.items() if k not in CACLA_KEYS}
    return base_name, gate, inner, {k: v for k, v in kw.items() if k in CACLA_KEYS}


__all__ = [
    "BASELINES",
    "CACLA_KEYS",
    "CHECKS",
    "COVARIANCES",
    "CRITICS",
    "FACTORY_KEYS",
    "FEATURES",
    "GATE_PREFIX",
    "HYPER_RANGES",
    "LEARNER_NAMES",
    "TRANSFORMS",
    "Range",
    "check_cacla",
    "check_choice",
    "check_hyper",
    "check_hyperparameter",
    "check_learner",
    "check_n_rollouts",
    "check_positive",
    "enac_feature",
    "known_learners",
    "learner_keys",
    "split_name",
]
