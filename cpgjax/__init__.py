"""cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX.

Layers, one subpackage each:

- :mod:`cpgjax.control`: the CPG network and gaits (baseline rhythm, paper 2.1.1), periodic
  DMPs (dynamics adaptation, paper 2.1.2) and the controller that chains them;
- :mod:`cpgjax.physics`: robot specs, rewards, the batched episode on MJX or native MuJoCo;
- :mod:`cpgjax.learners`: eNAC, PoWER, the Cacla gate and black-box baselines (paper 2.2);
- :mod:`cpgjax.training`: whole learning runs, batched over seeds and hyperparameters;
- :mod:`cpgjax.experiments`: the paper's section 3, sweeps, figures and reports;
- :mod:`cpgjax.cli`: the ``cpgjax`` command.
"""

import os as _os

# Offscreen rendering on a headless machine: MuJoCo reads MUJOCO_GL when it is imported.
# OSMesa (libosmesa6, installed by `make setup`) works without any GPU or display.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "osmesa"

__version__ = "0.1.0"
