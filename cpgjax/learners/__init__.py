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

from cpgjax.learner_settings import (  # noqa: F401 (CACLA_KEYS, GATE_PREFIX re-exported)
    CACLA_KEYS,
    GATE_PREFIX,
    check_learner,
    known_learners,
    learner_keys,
    split_keywords,
    split_name,
)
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
#: Learners built around another learner; each passes on every hook of the contract
#: (:mod:`cpgjax.learners.base`): init, ask, tell, reject, stopped.
WRAPPERS = {"cacla": cacla}

# The names, keywords and checks of the learners (known_learners, learner_keys, CACLA_KEYS,
# check_learner) are cpgjax.learner_settings', which needs no JAX; tests/test_learners.py
# holds its keyword lists to the factories' signatures.


def make_learner(name: str, **kw) -> Learner:
    """Build a learner by name: ``enac``, ``power``, ..., or ``cacla_enac`` / ``cacla_power``.

    The single factory by name. It accepts every keyword of the learner's factory and, for the
    ``cacla_`` names, of :func:`cacla` (:func:`learner_keys` lists them); any other keyword
    raises ValueError naming it and the accepted ones (:func:`check_learner` checks the same
    without building anything). ``make_learner(l.name)`` rebuilds a learner of the same kind.
    """
    base_name, gate, inner_kw, gate_kw = split_keywords(name, kw)
    inner = LEARNERS[base_name](**inner_kw)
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
    "check_learner",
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
