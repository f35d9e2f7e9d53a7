"""cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX.

Layers: :mod:`cpgjax.cpg` and :mod:`cpgjax.gaits` (baseline rhythm), :mod:`cpgjax.dmp` and
:mod:`cpgjax.controller` (dynamics adaptation), :mod:`cpgjax.robot` and
:mod:`cpgjax.engine` (physics), :mod:`cpgjax.learners` and :mod:`cpgjax.train` (learning).
"""

import os as _os

# Offscreen rendering on a headless machine: MuJoCo reads MUJOCO_GL when it is imported.
# OSMesa (libosmesa6, installed by `make setup`) works without any GPU or display.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "osmesa"

__version__ = "0.1.0"
