"""Reliability: bad input fails in one line and writes nothing; physics divergence is contained; an
interrupted ``cpgjax train`` resumes bit-identical; the same seed gives the same results; wide
parameter ranges stay finite or are refused.

The bad inputs are the cases of ``tests/reliability_cases.py``; ``tools/reliability_table.py``
writes ``docs/reliability.md`` from them. The ``cpgjax`` subprocesses run in a background pool
that starts with this module, so they overlap the in-process tests on a 2-core machine; they
share a JAX persistent compilation cache in the test's scratch directory.
"""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cpgjax import learners
from cpgjax.control import controller, cpg, dmp
from cpgjax.control.gaits import get_gait
from cpgjax.experiments import tblog
from cpgjax.io import atomic_path, atomic_write_text
from cpgjax.physics import rewards
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reliability_cases as RT  # noqa: E402

BASE = RT.BASE_TRAIN  # --seconds 0.5 --trials 6 --checkpoint-every 2 --backend native
CLI_CASES = [c for c in RT.CLI_CASES if c.in_tests]  # the script also runs a few variants


# ------------------------------------------------------------------ background subprocesses


class Interrupted(NamedTuple):
    """What a ``cpgjax train`` stopped by a signal left behind, and its ``--resume``."""

    returncode: int
    stderr: str
    steps: list[int]  # checkpoint steps on disk after the stop
    results_written: bool
    resume: subprocess.CompletedProcess
    live_steps: list[int]  # the trials in its TensorBoard stream just before the signal
    alive: bool  # ... while it was still training


def steps_on_disk(run: Path) -> list[int]:
    return sorted(
        int(p.name) for p in (run / "checkpoints" / "steps").iterdir() if p.name.isdigit()
    )


class Background:
    """Every ``cpgjax`` subprocess this module needs, started with the module in 2 threads
    (the in-process tests run meanwhile); tests wait on the futures."""

    def __init__(self, work: Path):
        self.work = work
        self.env = RT.cli_env()
        self.env["JAX_COMPILATION_CACHE_DIR"] = str(work / "jax-cache")
        self.env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # cache the small ones too
        self.pool = ThreadPoolExecutor(2)
        submit = self.pool.submit
        # The reference run compiles first (and fills the cache); meanwhile the cases that
        # need no run go through the other thread.
        self.ref = submit(self._train, "ref", [])
        cases = sorted(enumerate(CLI_CASES), key=lambda ic: ic[1].needs_base)
        self.cli = {c.name: submit(self._case, i, c) for i, c in cases if not c.needs_base}
        self.interrupted = {s.name: submit(self._interrupt, s) for s in INTERRUPTS}
        self.cli |= {c.name: submit(self._case, i, c) for i, c in cases if c.needs_base}
        self.same_seed = submit(self._train, "again", [])
        self.other_seed = submit(self._train, "seed1", ["--seed", "1"])

    def _train(self, out: str, extra: list[str]) -> Path:
        res = RT.cpgjax([*BASE, *extra, "--out", out], self.work, env=self.env)
        assert res.returncode == 0, res.stderr[-3000:]
        return self.work / out

    def _case(self, i: int, case: RT.CliCase) -> RT.CliOutcome:
        base = self.ref.result() if case.needs_base else None
        # the directory name of the script's run (messages show it), not the index here
        at = RT.CLI_CASES.index(case)
        return RT.run_cli_case(case, self.work / f"case{at:02d}", base, env=self.env)

    def _interrupt(self, sig: signal.Signals) -> Interrupted:
        """Train, wait until the first checkpoint step exists, send ``sig``, then resume."""
        self.ref.result()  # the compilation cache is warm: every run takes the same path
        out = f"stopped-{sig.name}"
        run = self.work / out
        proc = subprocess.Popen(
            [sys.executable, "-m", "cpgjax", *BASE, "--out", out],
            cwd=self.work,
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        t0 = time.monotonic()
        # orbax renames a step into place when it is complete: poll for the first one.
        while not (run / "checkpoints" / "steps" / "2").is_dir():
            if proc.poll() is not None or time.monotonic() - t0 > 300:
                proc.kill()
                raise AssertionError(f"no checkpoint appeared: {proc.communicate()[1][-3000:]}")
            time.sleep(0.002)
        # the TensorBoard stream as it is now, copied in microseconds (parsed below, so the
        # signal still reaches the run while it trains)
        live = {p.name: p.read_bytes() for p in (run / "tb" / "enac_seed0").glob("*tfevents*")}
        alive = proc.poll() is None
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=300)
        steps, written = steps_on_disk(run), (run / "results.json").exists()
        res = RT.cpgjax([*BASE, "--resume", "--out", out], self.work, env=self.env)
        seen = self.work / f"tb-seen-{sig.name}"
        seen.mkdir()
        for name, data in live.items():
            (seen / name).write_bytes(data)
        live_steps = [s for s, _ in tblog.events(seen)]
        return Interrupted(proc.returncode, err, steps, written, res, live_steps, alive)


INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


@pytest.fixture(scope="module", autouse=True)
def _background(request, tmp_path_factory):
    """Start the subprocesses with the module, but only if a selected test uses them."""
    mine = [i for i in request.session.items if i.module is request.module]
    if not any("bg" in i.fixturenames for i in mine):
        yield None
        return
    b = Background(tmp_path_factory.mktemp("reliability"))
    yield b
    b.pool.shutdown(wait=True, cancel_futures=True)


@pytest.fixture(scope="module")
def bg(_background):
    return _background


def _load(run: Path) -> tuple[dict, dict]:
    res = json.loads((run / "results.json").read_text())
    with np.load(run / "params.npz") as z:
        par = {k: z[k] for k in ("theta0", "thetas", "seeds")}
    return res, par


def assert_same_run(a: Path, b: Path) -> None:
    """Bit-identical learning outcome (timings excepted)."""
    ra, pa = _load(a)
    rb, pb = _load(b)
    for key in (
        "returns",
        "accepted_updates",
        "trials_run",
        "stopped_at_trial",
        "initial_return",
        "return_after",
        "distance_after",
        "physics_steps",
    ):
        assert ra[key] == rb[key], key
    for key in pa:
        np.testing.assert_array_equal(pa[key], pb[key])


# ------------------------------------------------------------------ 1. bad input: the library


@pytest.mark.parametrize("case", RT.LIB_CASES, ids=[c.name for c in RT.LIB_CASES])
def test_library_bad_input_raises_a_clear_error(case, tmp_path):
    with pytest.raises(case.exc, match=case.match) as info:
        case.fn(tmp_path)
    assert "\n" not in str(info.value)


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    path = tmp_path / "results.json"
    atomic_write_text(path, "old")
    with pytest.raises(RuntimeError, match="crash"):
        with atomic_path(path) as tmp:
            tmp.write_text("half of the new")
            raise RuntimeError("crash mid-write")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no temporary left


# ------------------------------------------------------------------ 2. divergence

GHOSTDOG = load_robot("ghostdog")
H = 10  # every native rollout below is a batch of 10: one compiled controller per engine


def wild_model() -> mujoco.MjModel:
    """The GhostDog's MJCF with the hips' ctrlrange and forcerange removed: huge targets then
    reach the 45 N m/rad servos unclipped and blow the physics up."""
    m = mujoco.MjModel.from_xml_path(str(GHOSTDOG.mjcf_path))
    m.actuator_ctrllimited[:] = 0
    m.actuator_forcelimited[:] = 0
    return m


def injected(n_params: int) -> np.ndarray:
    """Rows: 0 sane; 1 huge finite (1e6); 2 targets overflow float32 (1e30); 3 NaN."""
    th = np.zeros((H, n_params), np.float32)
    th[1], th[2], th[3] = 1e6, 1e30, np.nan
    th[4:] = 0.1 * np.random.RandomState(0).randn(H - 4, n_params)
    return th


@pytest.fixture(scope="module")
def native_default():
    return Engine(GHOSTDOG, "native", seconds=0.2)


@pytest.fixture(scope="module")
def native_wild():
    return Engine(GHOSTDOG, "native", seconds=0.2, model=wild_model())


@pytest.fixture(scope="module")
def mjx_wild():
    return Engine(GHOSTDOG, "mjx", seconds=0.1, model=wild_model())


def check_contained(res, expect_diverged, floor=rewards.gallop().floor):
    np.testing.assert_array_equal(res.diverged[:4], expect_diverged)
    assert np.all(np.isfinite(res.ret)) and np.all(np.isfinite(res.distance))
    assert np.all(res.ret[res.diverged] == floor)
    assert np.all(res.distance[res.diverged] == 0.0)
    assert np.all(res.ret[~res.diverged] > floor)


def test_mjx_physics_blow_up_and_non_finite_targets_are_flagged(mjx_wild):
    # Early in the module: MJX's ~25 s compile overlaps the background subprocesses.
    res = mjx_wild.rollout(injected(mjx_wild.n_params)[:4])
    check_contained(res, [False, True, True, True])


def test_native_huge_weights_saturate_non_finite_targets_diverge(native_default):
    # The real robot's actuators clip huge targets (bang-bang, not divergence); targets that
    # overflow to inf or NaN are flagged and held at the keyframe ctrl (MuJoCo never sees them).
    res = native_default.rollout(injected(native_default.n_params))
    check_contained(res, [False, False, True, True])


def test_native_physics_blow_up_is_flagged(native_wild):
    res = native_wild.rollout(injected(native_wild.n_params))
    check_contained(res, [False, True, True, True])
    # Without the speed bound it is MuJoCo's own stop (warning, then the clock stalls) that
    # gives the blow-up away.
    native_wild.max_speed = math.inf
    try:
        res = native_wild.rollout(injected(native_wild.n_params))
    finally:
        native_wild.max_speed = 100.0
    check_contained(res, [False, True, True, True])


#: Cacla-gated learners over the GhostDog's P = 100, jit-compiled once for this module.
GATES = {
    "eNAC": learners.cacla(learners.enac(n_rollouts=H, feature="natural")),
    "PoWER": learners.cacla(learners.power(n_rollouts=H, transform="shift")),
}
JITTED = {k: tuple(jax.jit(f) for f in (g.init, g.ask, g.tell)) for k, g in GATES.items()}


def test_a_diverged_rollout_among_the_h_leaves_theta_finite(native_wild):
    theta0 = jnp.zeros(native_wild.n_params, jnp.float32)
    for name, gate in GATES.items():
        init, ask, tell = JITTED[name]
        hyper = gate.default_hyper
        # V below every return: delta > 0
        state = init(jax.random.key(0), theta0, hyper, jnp.float32(-10.0))
        pop, state = ask(jax.random.PRNGKey(0), state, hyper)
        pop = np.array(pop)
        pop[3] = 1e6  # blows the physics up
        pop[7] = 1e30 if name == "eNAC" else np.nan  # non-finite controller output
        res = native_wild.rollout(pop)
        assert res.diverged[3] and res.diverged[7] and not res.diverged[:3].any(), name
        assert np.all(np.isfinite(res.ret)), name
        new, metrics = tell(jnp.asarray(pop), jnp.asarray(res.ret), state, hyper)
        theta = np.asarray(learners.current_theta(new))
        assert bool(metrics["accepted"]) and np.all(np.isfinite(theta)), name
        assert np.isfinite(float(new.value)), name
        if name == "PoWER":  # the diverged rows get zero weight and do not void the update
            assert np.abs(theta).max() > 0


# ------------------------------------------------------------- 1. bad input: the CLI (background)


@pytest.mark.parametrize("case", CLI_CASES, ids=[c.name for c in CLI_CASES])
def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(bg, case):
    o = bg.cli[case.name].result()
    assert "Traceback" not in o.stderr, o.stderr
    assert o.returncode == 2, o.stderr
    assert len(o.lines) == 1, o.stderr
    line = o.lines[0]
    assert line.startswith("error: "), line
    for word in case.words:
        assert word in line.lower(), (word, line)
    assert not o.changed, f"{case.name}: the failed command wrote into its directory"


def _table_tool():
    import importlib.util

    path = RT.REPO / "tools" / "reliability_table.py"
    spec = importlib.util.spec_from_file_location("reliability_table", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reliability_doc_is_the_generated_one(bg, tmp_path):
    """docs/reliability.md is what tools/reliability_table.py writes from the cases: every
    row of a case this module runs equals the row of its outcome here, every library row
    likewise; a variant only the script runs must still be listed with its name and
    command, in the cases' order. What depends on the machine or the run (the memory
    available, orbax's file names) is masked. (After changing a case or a message, rerun
    the script.)"""
    tool = _table_tool()
    committed = RT.DOC.read_text()
    rows = [line for line in committed.splitlines() if line.startswith("| ")]
    clean = tool.cleaner(bg.work)
    cli_rows = []
    for case in RT.CLI_CASES:
        if case.in_tests:
            cli_rows.append(tool.cli_row(bg.cli[case.name].result(), clean))
            continue
        head = f"| {case.name} | `{tool._cell(' '.join(case.argv))}` | "
        found = [r for r in rows if r.startswith(head)]
        assert found, f"docs/reliability.md lacks the case {case.name!r}; rerun the script"
        cli_rows.append(found[0])
    generated = tool.markdown(cli_rows, tool.lib_outcomes(tmp_path), tmp_path)
    generated, committed = tool.comparable(generated), tool.comparable(committed)
    if generated != committed:
        want, got = generated.splitlines(), committed.splitlines()
        diff = [f"- {a}\n+ {b}" for a, b in zip(want, got, strict=False) if a != b]
        raise AssertionError(
            "docs/reliability.md is not the generated table; rerun tools/reliability_table.py. "
            "First differences (- generated, + committed):\n"
            + "\n".join(diff[:5])
            + (f"\n({len(want)} vs {len(got)} lines)" if len(want) != len(got) else "")
        )


# ------------------------------------------------------------------ 3. interruption


def check_resumed(bg, sig: signal.Signals) -> Interrupted:
    stop = bg.interrupted[sig.name].result()
    assert stop.resume.returncode == 0, stop.resume.stderr[-3000:]
    assert "Traceback" not in stop.resume.stderr
    assert_same_run(bg.ref.result(), bg.work / f"stopped-{sig.name}")
    # Issue 31.2: TensorBoard saw the finished trials while the run trained (the checkpoint
    # of trial 2 is saved after trial 2 is written), and after the resume each trial is in
    # the stream once, with the uninterrupted run's values
    assert stop.alive and len(stop.live_steps) >= 2
    assert stop.live_steps == list(range(1, len(stop.live_steps) + 1))
    resumed = tblog.events(bg.work / f"stopped-{sig.name}" / "tb" / "enac_seed0")
    ref = tblog.events(bg.ref.result() / "tb" / "enac_seed0")
    assert [s for s, _ in resumed] == list(range(1, 7))

    def untimed(events):
        return [(s, {t: v for t, v in tags.items() if t != "steps_per_s"}) for s, tags in events]

    assert untimed(resumed) == untimed(ref)
    return stop


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_writes_a_checkpoint_and_resume_is_bit_identical(bg, sig):
    stop = check_resumed(bg, sig)
    assert "Traceback" not in stop.stderr, stop.stderr
    assert stop.returncode == 128 + int(sig), stop.stderr
    lines = stop.stderr.strip().splitlines()
    assert len(lines) == 1, stop.stderr
    out = f"stopped-{sig.name}"
    m = re.fullmatch(
        rf"interrupted at trial (\d+); checkpoint written to {out}/checkpoints; "
        rf"to continue, rerun the same command with --resume --out {out}",
        lines[0],
    )
    assert m, lines[0]
    trial = int(m.group(1))  # the trial running when the signal came was finished first
    assert 2 <= trial <= 6 and stop.steps[-1] == trial
    assert not stop.results_written


@pytest.mark.slow
def test_sigkill_loses_at_most_the_trials_since_the_last_checkpoint(bg):
    stop = check_resumed(bg, signal.SIGKILL)
    assert stop.returncode == -signal.SIGKILL
    assert stop.steps and stop.steps[-1] >= 2  # kept: everything up to the last checkpoint


# ------------------------------------------------------------------ 4. determinism


@pytest.mark.slow
def test_same_seed_same_results_other_seed_differs(bg):
    ref = bg.ref.result()
    assert_same_run(ref, bg.same_seed.result())
    r0, p0 = _load(ref)
    r1, p1 = _load(bg.other_seed.result())
    assert r1["seeds"] == [1] and r0["returns"] != r1["returns"]
    assert not np.array_equal(p0["thetas"], p1["thetas"])


# ------------------------------------------------------------------ 5. properties

DT, N_CPG = 0.0025, 400  # 1 s of the CPG at the controller's integration step
CTRL_DT, SUB, N_CTRL = 0.016, controller.substeps_for(0.016), 63  # the GhostDog's, 1 s
GALLOP = get_gait("gallop")
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_cpg_sim = jax.jit(lambda p, s: cpg.simulate(p, s, DT, N_CPG))
_ctrl_sim = jax.jit(lambda p, s, w: controller.rollout(p, s, w, CTRL_DT, N_CTRL, SUB)[1])

freq = st.floats(0.05, 20.0)
log_uniform = lambda lo, hi: st.floats(math.log(lo), math.log(hi)).map(math.exp)  # noqa: E731


@SETTINGS
@given(
    asc=freq,
    desc=freq,
    rate=log_uniform(0.1, 1e4),
    weight=st.one_of(st.just(0.0), log_uniform(1e-3, 1e6)),
    phases=st.lists(st.floats(0, 2 * math.pi), min_size=4, max_size=4),
)
def test_cpg_stays_finite_or_is_refused(asc, desc, rate, weight, phases):
    params = cpg.make_params(
        GALLOP.coupling * weight,
        GALLOP.phase_offset,
        ascending_freq=asc,
        descending_freq=desc,
        convergence_rate=rate,
    )
    try:
        cpg.check_step(params, DT)
    except ValueError as exc:
        assert rate * DT > cpg.RK4_STABLE and "too stiff" in str(exc)
        return
    traj = _cpg_sim(params, cpg.CPGState(jnp.zeros(4), jnp.asarray(phases, jnp.float32)))
    assert np.all(np.isfinite(traj.phase)) and np.all(np.isfinite(traj.amplitude))
    assert np.all(np.asarray(traj.amplitude) <= 1.0 + 1e-5)  # no RK4 overshoot of R = 1


@SETTINGS
@given(
    freq=freq,
    alpha=log_uniform(0.5, 1e3),
    amp=st.one_of(st.just(dmp.PAPER_AMP), log_uniform(1e-3, 1e4)),
    scale=st.one_of(st.just(0.0), log_uniform(1e-3, 1e6)),
    seed=st.integers(0, 2**16),
)
def test_dmp_stays_finite_or_is_refused(freq, alpha, amp, scale, seed):
    params = GHOSTDOG.controller_params(ascending_freq=freq)
    params = params._replace(dmp=dmp.make_params(alpha=alpha, amp=amp))
    weights = scale * np.random.RandomState(seed).uniform(-1, 1, (2, dmp.N_BASIS))
    try:
        controller.check_step(params, CTRL_DT, SUB)
    except ValueError as exc:
        assert "too stiff" in str(exc) and alpha / 2 * freq * CTRL_DT / SUB > cpg.RK4_STABLE
        return
    state = controller.init_state(params, GHOSTDOG.initial_phases())
    out = _ctrl_sim(params, state, jnp.asarray(weights, jnp.float32))
    for a in (out.targets, out.y, out.y_dot):
        assert np.all(np.isfinite(np.asarray(a)))


@settings(max_examples=60, deadline=None)
@given(
    lr=st.floats(allow_nan=True, allow_infinity=True),
    sigma=st.floats(allow_nan=True, allow_infinity=True),
    beta=st.floats(allow_nan=True, allow_infinity=True),
    h=st.integers(-2, 12),
)
def test_learner_settings_are_valid_or_refused(lr, sigma, beta, h):
    def positive32(x):  # a normal, finite float32 > 0: what a traced hyperparameter becomes
        with np.errstate(over="ignore"):
            return x > 0 and np.isfinite(np.float32(x)) and np.float32(x) >= 1.1754944e-38

    valid = positive32(lr) and positive32(sigma) and h >= 2
    try:
        learners.cacla(
            learners.enac(lr=lr, sigma=sigma, n_rollouts=h, feature="natural"), beta=beta
        )
        learners.cacla(learners.power(sigma=sigma, n_rollouts=h), beta=beta)
    except ValueError:
        assert not (valid and positive32(beta) and beta <= 1)
        return
    assert valid and positive32(beta) and beta <= 1


@SETTINGS
@given(
    name=st.sampled_from(sorted(GATES)),
    lr=log_uniform(1e-6, 1e3),
    sigma=log_uniform(1e-6, 1e2),
    beta=st.floats(1e-3, 1.0),
    theta_scale=st.one_of(st.just(0.0), log_uniform(1e-3, 1e6)),
    returns=st.lists(
        st.one_of(st.floats(-1e30, 1e30), st.sampled_from([-1.0, -2.0, 0.0])),
        min_size=H,
        max_size=H,
    ),
    r0=st.floats(-1e6, 1e6),
)
def test_learner_state_stays_finite(name, lr, sigma, beta, theta_scale, returns, r0):
    gate = GATES[name]
    init, ask, tell = JITTED[name]  # traced hyperparameters: compiled once, shared with above
    inner = gate.default_hyper.inner
    fields = {"sigma": sigma, "lr": lr} if name == "eNAC" else {"sigma": sigma}
    hyper = gate.default_hyper._replace(
        inner=inner._replace(**{k: jnp.float32(v) for k, v in fields.items()}),
        beta=jnp.float32(beta),
    )
    theta0 = theta_scale * jax.random.normal(jax.random.PRNGKey(1), (GHOSTDOG.n_params(),))
    returns = jnp.asarray(returns, jnp.float32)
    state = init(jax.random.key(0), theta0, hyper, jnp.float32(r0))
    for k, rets in enumerate((returns, returns[::-1])):
        pop, state = ask(jax.random.PRNGKey(k), state, hyper)
        state, _ = tell(pop, rets, state, hyper)
    theta = np.asarray(learners.current_theta(state))
    assert np.all(np.isfinite(theta)) and np.isfinite(float(state.value))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scale=log_uniform(1e-2, 1e6), seed=st.integers(0, 2**16))
def test_engine_returns_stay_finite_for_wide_weights(native_default, scale, seed):
    th = scale * np.random.RandomState(seed).standard_normal((H, native_default.n_params))
    res = native_default.rollout(th.astype(np.float32))
    assert np.all(np.isfinite(res.ret)) and np.all(np.isfinite(res.distance))
    assert np.all(res.ret >= rewards.gallop().floor)
