"""The closed loop (CPG-RL, docs/design.md §10): a policy that modulates the CPG at every
decision, trained with brax's PPO, as :mod:`cpgjax.learners` holds the episodic learners.

* :mod:`cpgjax.rl.env`: the robot under the modulated CPG as a brax environment;
* :mod:`cpgjax.rl.ppo`: brax's PPO step over it as a pure function of a carry;
* :mod:`cpgjax.rl.run`: ``cpgjax rl``'s run folder (results, checkpoints, figures, report);
* :mod:`cpgjax.rl.suite`: the hard suite for a run's policies (``cpgjax eval --suite hard``);
* :mod:`cpgjax.rl.compare`: PPO-CPG against the episodic learners (docs/results/rl/).

Importing this package imports nothing heavy; the modules import JAX and brax.
"""
