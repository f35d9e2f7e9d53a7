"""Whole learning runs: :class:`~cpgjax.training.config.TrainConfig`, the batched
:class:`~cpgjax.training.trainer.Trainer`, orbax checkpoints, and the on-device program
(:func:`~cpgjax.training.on_device.make_train`) for the MJX backend."""
