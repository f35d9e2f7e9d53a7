"""Physics: robot specs and MJCF, rewards (paper section 3), the pure MJX episode and the
native MuJoCo rollout under a thin :class:`~cpgjax.physics.engine.Engine`, the backend
calibration behind ``backend="auto"``, sharding, rendering, the
contact filter and the fall rule. Bringing a new robot in is :mod:`cpgjax.bringup`."""
