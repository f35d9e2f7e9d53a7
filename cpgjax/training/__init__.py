"""Whole learning runs: :class:`~cpgjax.training.config.TrainConfig` (settings, validated
once), :mod:`~cpgjax.training.build` (the robot, engine, learner, hypers and run keys of a
config), :mod:`~cpgjax.training.step` (one trial of a group of runs: the only trial loop), the
batched :class:`~cpgjax.training.trainer.Trainer`, orbax checkpoints, and the on-device
program (:func:`~cpgjax.training.on_device.make_train`) for the MJX backend."""
