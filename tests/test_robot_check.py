"""The hold check's verdict (``cpgjax robot check``): pass marks relative to the robot's size."""

from __future__ import annotations

import pytest

from cpgjax.bringup import check


def _result(torso_height, drift, **kw):
    return {
        "nan_free": True,
        "torso_height_m": torso_height,
        "torso_height_drift_m": drift,
        "torso_height_drift_limit_m": check.height_drift_limit(torso_height),
        "spine_angle_rad": 0.1,
        "spine_angle_end_rad": 0.1,
        **kw,
    }


def test_height_drift_limit_is_relative_to_the_standing_torso_height():
    """Issue 23.6: a fixed 0.01 m limit failed a robot whose passive joints settle 2 cm,
    whatever its size. The limit is now 10 % of the standing torso height, and each problem
    names the figure beside its limit."""
    ok, reasons = check.verdict(_result(0.3, 0.02))  # settles 2 cm of 30: fine
    assert ok and reasons == []
    ok, reasons = check.verdict(_result(0.1, 0.02))  # 2 cm of 10: a fifth of its height
    assert not ok
    assert reasons == [
        "torso height drifts 0.02 m in C, above the limit 0.01 m (10% of the standing torso "
        "height 0.1 m)"
    ]
    ok, reasons = check.verdict(_result(0.3, 0.001, torso_height_drift_mjx_m=0.05))
    assert not ok and reasons[0].startswith("torso height drifts 0.05 m in MJX, above the limit")


def test_check_reports_the_limit_beside_the_drift():
    result = check.check_robot("ghostdog", seconds=0.5, mjx=False)
    keys = list(result)
    at = keys.index("torso_height_drift_m")
    assert keys[at + 1] == "torso_height_drift_limit_m"
    assert result["torso_height_drift_limit_m"] == pytest.approx(0.1 * result["torso_height_m"])
    assert check.verdict(result) == (True, [])
