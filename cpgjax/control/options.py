"""The controller's named options and defaults, without importing JAX, so that a run's
settings are checked (:meth:`cpgjax.training.config.TrainConfig.validate`) in a fraction of a
second: the DMP amplitude modes (:mod:`cpgjax.control.dmp`) and the learned frequencies'
defaults (:mod:`cpgjax.control.frequency`, docs/design.md §7). Those modules re-export them."""

from __future__ import annotations

#: DMP amplitude: ``unit`` (amp = 55.48, unlearned amplitude 1) or the paper's ``27``
#: (docs/design.md §1).
AMP_MODES = ("unit", "paper")

#: Default exploration std of log(omega) of learned frequencies.
DEFAULT_FREQUENCY_SIGMA = 0.05
#: Default bounds of learned frequencies, multiples of the gait's.
DEFAULT_FREQUENCY_MIN = 0.5
DEFAULT_FREQUENCY_MAX = 2.0
