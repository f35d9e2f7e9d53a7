"""The physics' named options, without importing MuJoCo or JAX, so that a run's settings
are checked (:meth:`cpgjax.training.config.TrainConfig.validate`) in a fraction of a second:
the backends (:mod:`cpgjax.physics.engine`), MJX's implementations and the contact feedback
controllers (:mod:`cpgjax.physics.feedback`). Those modules re-export them."""

from __future__ import annotations

#: ``Engine(backend=...)``: measured choice, MJX, native MuJoCo (docs/design.md §5).
BACKENDS = ("auto", "mjx", "native")

#: MJX's implementations (``Engine(mjx_impl=...)``; ``None`` is ``"jax"``).
MJX_IMPLS = ("jax", "warp")

#: Known feedback controllers (``--feedback NAME``; docs/design.md §9).
FEEDBACKS = ("phase-reset",)
#: Default gain K of the phase reset (a hard reset).
DEFAULT_GAIN = 1.0


#: How long a push lasts (s): the hard suite's pushes and the closed loop's training pushes
#: spread their impulse over this time.
PUSH_DURATION = 0.1
