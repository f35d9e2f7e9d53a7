"""Policy-search learners over the DMP weights (paper section 2.2).

- :func:`enac` -- episodic natural actor-critic (section 2.2.1), minimum-norm regression.
- :func:`power` -- PoWER, return-weighted exploration averaging (section 2.2.2).
- :func:`cacla` -- the Cacla gate (section 2.2.3) around either: ``cacla(enac(lr=0.1))``.
- :func:`optimise` -- a whole run on a JAX objective as one jit-compiled ``lax.scan``.

Each learner is a :class:`Learner` ``(name, init, ask, tell, default_hyper)`` of pure
functions; see :mod:`cpgjax.learners.base` for the contract.
"""

from __future__ import annotations

from cpgjax.learners.base import Learner, current_theta, optimise
from cpgjax.learners.cacla import CaclaHyper, CaclaState, cacla
from cpgjax.learners.enac import EnacHyper, EnacState, enac
from cpgjax.learners.power import PowerHyper, PowerState, power

LEARNERS = {"enac": enac, "power": power}
CACLA_KEYS = ("beta", "stop_window", "stop_tol", "critic")


def known_learners() -> tuple[str, ...]:
    """Names accepted by :func:`make_learner`."""
    return (*LEARNERS, *(f"cacla_{n}" for n in LEARNERS))


def make_learner(name: str, **kw) -> Learner:
    """Build a learner by name: ``enac``, ``power``, or ``cacla_enac`` / ``cacla_power``.

    For the ``cacla_`` names the keywords ``beta``, ``stop_window``, ``stop_tol`` and ``critic``
    go to :func:`cacla`, the others to the inner learner's factory. ``make_learner(l.name)``
    rebuilds a learner of the same kind.
    """
    gate = name.startswith("cacla_")
    base_name = name[len("cacla_") :] if gate else name
    if base_name not in LEARNERS:
        raise ValueError(f"unknown learner {name!r}; known: {', '.join(known_learners())}")
    if not gate:
        return LEARNERS[base_name](**kw)
    gate_kw = {k: kw.pop(k) for k in CACLA_KEYS if k in kw}
    return cacla(LEARNERS[base_name](**kw), **gate_kw)


__all__ = [
    "CaclaHyper",
    "CaclaState",
    "EnacHyper",
    "EnacState",
    "Learner",
    "PowerHyper",
    "PowerState",
    "cacla",
    "current_theta",
    "enac",
    "known_learners",
    "make_learner",
    "optimise",
    "power",
]
