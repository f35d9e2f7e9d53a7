"""Where a measurement ran: the one record of the machine that every timed result carries.

``cpgjax bench``, the arena and the width study write :func:`machine_info` into their JSON
files, so a figure always says which CPU (or GPU), how many cores and which library versions
produced it. It imports nothing of cpgjax.
"""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version

import jax
import mujoco
import numpy as np


def cpu_name() -> str:
    """The CPU model from ``/proc/cpuinfo`` (Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """The machine in words (``machine``: the GPU model, else the CPU's, and the cores), the
    GPU, CPU model and cores (all, and usable by this process), load at the start, platform,
    library versions and the JAX devices of this process."""
    try:
        mjx_version = version("mujoco-mjx")
    except PackageNotFoundError:
        mjx_version = None
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = None
    accel = [d for d in jax.devices() if d.platform != "cpu"]
    gpu = getattr(accel[0], "device_kind", accel[0].platform) if accel else None
    return {
        "machine": f"{gpu or cpu_name()}, {os.cpu_count()} CPU cores",
        "gpu": gpu,
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "loadavg_at_start": load,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "mujoco_mjx": mjx_version,
        "numpy": np.__version__,
        "jax_backend": jax.default_backend(),
        "devices": [f"{d.platform}:{getattr(d, 'device_kind', '')}:{d.id}" for d in jax.devices()],
    }
