"""The width study (cpgjax/experiments/width.py): H reaches every layer, the gradient cosine
measures what eNAC's regression can see, and bad input is refused with one line."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from cpgjax.cli import app
from cpgjax.experiments import width as W


class LinearEngine:
    """A stand-in engine: return = g . theta exactly, distance = return; records batch shapes."""

    backend = "native"
    seconds = 1.0

    def __init__(self, p: int = 20, seed: int = 0):
        self.n_params = p
        self.g = np.random.default_rng(seed).normal(size=p)
        self.robot = SimpleNamespace(name="linear")
        self.shapes: list[tuple[int, ...]] = []

    def basis_gram(self):
        return jnp.eye(self.n_params, dtype=jnp.float32)

    def rollout(self, thetas):
        th = np.asarray(thetas, np.float64)
        self.shapes.append(th.shape)
        ret = th @ self.g
        return SimpleNamespace(ret=ret, distance=ret, diverged=np.zeros(ret.shape, bool))


def test_parse_rollouts_resolves_p_plus_one_and_refuses_bad_values():
    assert W.parse_rollouts("10,50,P+1,1000", 100) == (10, 50, 101, 1000)
    assert W.parse_rollouts([3, "p + 1"], 20) == (3, 21)
    for bad, msg in (("1", ">= 2"), ("10,abc", r"integers >= 2 or P\+1"), ("10,10", "twice")):
        with pytest.raises(ValueError, match=msg):
            W.parse_rollouts(bad, 100)


def test_gradient_cosine_follows_the_span_of_the_explorations():
    """On a linear return the natural-feature w is sigma^2 times the projection of g on the H-1
    centred explorations: cosine ~ sqrt((H-1)/P) below P + 1 and 1 from P + 1 on."""
    eng = LinearEngine(p=40)
    import jax

    cos = W.gradient_cosines(
        jax.random.PRNGKey(0), eng, (5, 21, 41, 120), samples=6, reference_rollouts=300
    )
    nat = cos["features"]["natural"]
    assert nat["reference_self"] > 0.999
    for h in (5, 21):
        assert nat["by_h"][str(h)]["mean"] == pytest.approx(math.sqrt((h - 1) / 40), abs=0.12)
    for h in (41, 120):
        assert nat["by_h"][str(h)]["mean"] > 0.999
    # identity Gram: the paper feature is sigma^4 times the natural one, the same direction
    assert cos["features"]["paper"]["by_h"]["120"]["mean"] > 0.999


def test_each_condition_runs_its_h_and_both_comparisons():
    eng = LinearEngine(p=12)
    cd = W.run_condition(
        eng, "power", 6, (0, 1, 2), 5, {"same_trials": 2, "same_rollouts": 5}, gate=False
    )
    trial_shapes = [s for s in eng.shapes if s == (3, 6, 12)]
    assert len(trial_shapes) == 5  # one engine batch of S x H per trial
    assert eng.shapes[-1] == (2, 3, 12)  # both snapshots rolled out in one call
    assert np.asarray(cd["mean_distances"]).shape == (3, 5)
    assert cd["final"]["same_trials"]["trial"] == 2
    assert cd["final"]["same_rollouts"]["rollouts"] == 30
    assert len(cd["seconds"]) == 5 and np.all(np.diff(cd["seconds"]) >= 0)
    # learning on g . theta raises the return
    assert cd["final"]["same_rollouts"]["return"]["mean"] > cd["start"]["return"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("width") / "w"
    args = [
        "width", "gallop", "--rollouts", "3,5", "--learners", "enac,power", "--seeds", "2",
        "--trials", "2", "--budget", "12", "--seconds", "0.3", "--cosine-samples", "2",
        "--reference-rollouts", "8", "--backend", "native", "--out", str(out), "--json",
    ]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return out, json.loads((out / "width.json").read_text())


def test_cli_writes_the_study_and_h_reaches_the_results(study):
    out, r = study
    assert sorted(p.name for p in out.iterdir()) == sorted(W.FILES)
    assert r["settings"]["rollouts"] == [3, 5] and r["settings"]["n_params"] == 100
    by = {(c["learner"], c["n_rollouts"]): c for c in r["conditions"]}
    assert set(by) == {("enac", 3), ("enac", 5), ("power", 3), ("power", 5)}
    assert by[("power", 3)]["trials_run"] == 4  # ceil(12 / 3) > 2 trials
    assert by[("power", 5)]["final"]["same_rollouts"]["trial"] == 3
    assert np.asarray(by[("enac", 5)]["mean_distances"]).shape == (2, 3)
    assert set(r["gradient_cosine"]["features"]["paper"]["by_h"]) == {"3", "5"}
    assert (out / "width_trials.png").read_bytes()[:4] == b"\x89PNG"
    assert "| enac | 3 |" in (out / "width.md").read_text()
    from cpgjax.experiments import tblog

    for (learner, h), c in by.items():  # written trial by trial while each condition trained
        for i, seed in enumerate((0, 1)):
            written = tblog.events(out / "tb" / f"{learner}_H{h}_seed{seed}")
            assert [s for s, _ in written] == list(range(1, c["trials_run"] + 1))
            got = [t["distance"] for _, t in written]
            np.testing.assert_allclose(got, c["mean_distances"][i], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    "extra, msg",
    [
        (["--rollouts", "1"], "rollouts must be >= 2"),
        (["--rollouts", "10,x"], "integers >= 2 or P+1 "),
        (["--rollouts", "100000000"], "above the maximum"),
        (["--budget", "0"], "--budget must be >= 1"),
        (["--learners", "enac,sgd"], "unknown learner 'sgd'"),
    ],
)
def test_cli_refusals_are_one_line_exit_2_and_write_nothing(tmp_path, extra, msg):
    out = tmp_path / "w"
    args = ["width", "gallop", "--seconds", "0.3", "--backend", "native", "--out", str(out)]
    res = CliRunner().invoke(app, args + extra)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and msg in lines[0], res.output
    assert not out.exists()
