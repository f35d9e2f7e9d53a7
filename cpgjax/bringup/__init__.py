"""Bringing a robot in: from an MJCF never seen before to a spec that learns.

:mod:`~cpgjax.bringup.infer` (``cpgjax robot new``: a spec inferred from the model),
:mod:`~cpgjax.bringup.specfile` (writing robot.toml), :mod:`~cpgjax.bringup.fit`
(``cpgjax robot fit``: CMA-ES over the unlearned gait) with :mod:`~cpgjax.bringup.fitreport`
(its report), and :mod:`~cpgjax.bringup.check` (``cpgjax robot check``: does a spec load,
hold and walk). What every run needs at load time stays in :mod:`cpgjax.physics`: reading a
spec (``spec.py``), the contact filter (``contacts.py``) and the fall rule (``falls.py``)."""
