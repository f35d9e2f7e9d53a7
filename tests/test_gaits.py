"""Gait library: group elements -> phase offsets, consistency checks, CLI output."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cpgjax.control import gaits
from cpgjax.control.gaits import element

PI = math.pi


def test_paper_example_offsets():
    """((13),(24),theta) sets P_31 = P_42 = theta, P_13 = P_24 = -theta (paper 2.1.1)."""
    w, p = gaits.coupling_matrices(4, [element((1, 3), (2, 4), 2.0)])
    # P[j, i] is indexed [from, to]: P_31 -> p[2, 0]
    assert p[2, 0] == 2.0 and p[3, 1] == 2.0
    assert p[0, 2] == -2.0 and p[1, 3] == -2.0
    assert w[2, 0] == w[0, 2] == 1.0 and w[0, 1] == 0.0


@pytest.mark.parametrize(
    "name, phases",
    [
        ("crawl", [0, PI, PI, 0]),
        ("gallop", [0, 0, 2.0, 2.0]),
        ("trot", [0, PI, PI, 0]),
        ("pace", [0, PI, 0, PI]),
        ("bound", [0, 0, PI, PI]),
        ("pronk", [0, 0, 0, 0]),
        ("walk", [0, PI, -PI / 2, PI / 2]),
        # six legs, cells LF RF LM RM LR RR: rear legs lead the legs in front of them
        ("tripod", [0, PI, PI, 0, 0, PI]),
        ("ripple", [0, PI, 2 * PI / 3, -PI / 3, -2 * PI / 3, PI / 3]),
        ("wave", [0, PI, PI / 3, -2 * PI / 3, 2 * PI / 3, -PI / 3]),
    ],
)
def test_target_phases(name, phases):
    got = gaits.get_gait(name).target_phases()
    err = np.abs(np.angle(np.exp(1j * (got - np.asarray(phases)))))
    assert err.max() < 1e-9


def test_crawl8_roll_cells_follow_their_pitch_cells():
    t = gaits.get_gait("crawl8").target_phases()
    np.testing.assert_allclose(np.cos(t[4:] - t[:4]), 1.0, atol=1e-12)


def test_inconsistent_coupling_names_the_cycle():
    with pytest.raises(ValueError, match=r"cycle (\d -> ){3}\d sum to 1.5 rad"):
        gaits.custom_gait(
            "broken",
            3,
            [element((1, 2), 1.0), element((2, 3), 1.0), element((1, 3), 0.5)],
        )


def test_consistent_custom_gait_is_accepted():
    g = gaits.custom_gait(
        "ok", 3, [element((1, 2), 1.0), element((2, 3), 1.0), element((1, 3), 2.0)]
    )
    np.testing.assert_allclose(g.target_phases(), [0, 1, 2])


@pytest.mark.parametrize(
    "elements, match",
    [
        ([element((1, 5), 0.0)], "cells are numbered 1..4"),
        ([element((2, 2), 0.0)], "couples cell 2 to itself"),
        ([element((1, 2), 0.0), element((1, 2), 1.0)], "coupled twice"),
    ],
)
def test_bad_elements(elements, match):
    with pytest.raises(ValueError, match=match):
        gaits.coupling_matrices(4, elements)


def test_unknown_gait_lists_library():
    with pytest.raises(ValueError, match="available gaits: .*crawl.*gallop"):
        gaits.get_gait("canter")


@pytest.mark.parametrize("name", ["tripod", "ripple", "wave"])
def test_hexapod_gaits_phase_lock_from_random_phases(name):
    """The six-cell networks lock from random phases onto their targets, and the stepping
    order is the gait's: in the wave every leg touches down a sixth of a cycle after the one
    behind it (back to front, left side then right), in the ripple a third."""
    res = gaits.check_gait(name, seconds=10.0, seed=3)
    assert res["n_cells"] == 6 and res["max_error_rad"] < 0.01
    phase = np.asarray(res["measured"])
    order = np.argsort(np.mod(-phase, 2 * PI)).tolist()  # who reaches a given phase first
    if name == "wave":  # a cycle: LR, LM, LF, RR, RM, RF
        k = order.index(4)
        assert order[k:] + order[:k] == [4, 2, 0, 5, 3, 1]
    lead = {"tripod": PI, "ripple": 2 * PI / 3, "wave": PI / 3}[name]
    for behind, front in ((4, 2), (2, 0), (5, 3), (3, 1)):
        d = np.angle(np.exp(1j * (phase[behind] - phase[front])))
        assert abs(abs(d) - lead) < 0.01 and (d > 0 or name == "tripod")


def test_leg_gaits_have_one_cell_per_leg():
    for legs, names in gaits.LEG_GAITS.items():
        assert all(gaits.get_gait(n).n_cells == legs for n in names)


@pytest.mark.parametrize("name", ["crawl", "gallop", "tripod"])
def test_cli_gait_json(name):
    out = subprocess.run(
        [sys.executable, "-m", "cpgjax", "gait", name, "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    data = json.loads(out.stdout)
    assert {"gait", "target", "measured", "max_error_rad"} <= data.keys()
    assert data["gait"] == name and data["max_error_rad"] < 0.01


def test_cli_unknown_gait_is_one_line_exit_2():
    out = subprocess.run(
        [sys.executable, "-m", "cpgjax", "gait", "canter"], capture_output=True, text=True
    )
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "unknown gait 'canter'" in out.stderr
    assert "Traceback" not in out.stderr
