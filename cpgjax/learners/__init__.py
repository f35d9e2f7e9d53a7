"""Policy-search learners over the DMP weights (paper section 2.2).

- :func:`enac` -- episodic natural actor-critic (section 2.2.1), minimum-norm regression.
- :func:`power` -- PoWER, return-weighted exploration averaging (section 2.2.2).
- :func:`cmaes`, :func:`openes`, :func:`snes` -- evosax's CMA-ES, OpenAI-ES and SNES (:mod:`.es`).
- :func:`pibb` -- PI^BB, black-box PI^2 with covariance adaptation (Stulp & Sigaud 2012).
- :func:`cacla` -- the Cacla gate (section 2.2.3) around either: ``cacla(enac(lr=0.1))``.
- :func:`make_learner` / :func:`learner_keys` -- the factory by name and the keywords it takes.
- :func:`optimise` -- a whole run on a JAX objective as one jit-compiled ``lax.scan``.

Each learner is a :class:`Learner` ``(name, init, ask, tell, default_hyper, reject,
stopped)`` of pure functions and optional hooks; see :mod:`cpgjax.learners.base` for the
contract, which every wrapper (:data:`WRAPPERS`) passes on.
"""

from __future__ import annotations

import inspect

from cpgjax.learners.base import (
    HYPER_RANGES,
    Learner,
    check_hyper,
    check_hyperparameter,
    current_theta,
    optimise,
)
from cpgjax.learners.cacla import CaclaHyper, CaclaState, cacla
from cpgjax.learners.enac import EnacHyper, EnacState, enac
from cpgjax.learners.es import EsHyper, EsState, cmaes, openes, snes
from cpgjax.learners.pibb import PibbHyper, PibbState, pibb
from cpgjax.learners.power import PowerHyper, PowerState, power

LEARNERS = {
    "enac": enac,
    "power": power,
    "cmaes": cmaes,
    "openes": openes,
    "snes": snes,
    "pibb": pibb,
}
GATE_PREFIX = "cacla_"
#: Learners built around another learner; each passes on every hook of the contract
#: (:mod:`cpgjax.learners.base`): init, ask, tell, reject, stopped.
WRAPPERS = {"cacla": cacla}


def _factory_keys(factory, skip: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The keyword parameters of a factory, in signature order (read from the signature, so
    this list cannot drift from the code)."""
    return tuple(n for n in inspect.signature(factory).parameters if n not in skip)


#: Keywords of the Cacla gate (everything of :func:`cacla` but the wrapped learner).
CACLA_KEYS = _factory_keys(cacla, skip=("inner",))


def known_learners() -> tuple[str, ...]:
    """Names accepted by :func:`make_learner`."""
    return (*LEARNERS, *(f"{GATE_PREFIX}{n}" for n in LEARNERS))


def _split_name(name: str) -> tuple[str, bool]:
    gate = name.startswith(GATE_PREFIX)
    base_name = name[len(GATE_PREFIX) :] if gate else name
    if base_name not in LEARNERS:
        raise ValueError(f"unknown learner {name!r}; known: {', '.join(known_learners())}")
    return base_name, gate


def learner_keys(name: str) -> tuple[str, ...]:
    """Every keyword :func:`make_learner` accepts for ``name``: the inner learner's factory
    arguments, then (for ``cacla_`` names) the gate's ``beta``, ``stop_window``, ``stop_tol``,
    ``critic``. Unknown names raise ValueError listing the known ones."""
    base_name, gate = _split_name(name)
    keys = _factory_keys(LEARNERS[base_name])
    return (*keys, *CACLA_KEYS) if gate else keys


def make_learner(name: str, **kw) -> Learner:
    """Build a learner by name: ``enac``, ``power``, ..., or ``cacla_enac`` / ``cacla_power``.

    The single factory by name. It accepts every keyword of the learner's factory and, for the
    ``cacla_`` names, of :func:`cacla` (:func:`learner_keys` lists them); any other keyword
    raises ValueError naming it and the accepted ones. ``make_learner(l.name)`` rebuilds a
    learner of the same kind (eNAC's default ``paper`` feature needs ``gram``).
    """
    base_name, gate = _split_name(name)
    accepted = learner_keys(name)
    for k in kw:
        if k not in accepted:
            raise ValueError(
                f"{name} has no hyperparameter {k!r}; its hyperparameters: {', '.join(accepted)}"
            )
    gate_kw = {k: kw.pop(k) for k in CACLA_KEYS if k in kw}
    inner = LEARNERS[base_name](**kw)
    return cacla(inner, **gate_kw) if gate else inner


__all__ = [
    "HYPER_RANGES",
    "WRAPPERS",
    "CaclaHyper",
    "CaclaState",
    "EnacHyper",
    "EnacState",
    "EsHyper",
    "EsState",
    "Learner",
    "PibbHyper",
    "PibbState",
    "PowerHyper",
    "PowerState",
    "cacla",
    "check_hyper",
    "check_hyperparameter",
    "cmaes",
    "current_theta",
    "enac",
    "known_learners",
    "learner_keys",
    "make_learner",
    "openes",
    "optimise",
    "pibb",
    "power",
    "snes",
]
