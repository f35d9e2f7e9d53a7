"""The bad inputs of the reliability checklist: every case, and how to run it.

``tests/test_reliability.py`` runs these cases and asserts the one-line / exit-2 / no-traceback
contract; ``tools/reliability_table.py`` runs them too and writes the table in
``docs/reliability.md`` from what they print. Each case is either a ``cpgjax`` command (run as
``python -m cpgjax ...`` in a scratch directory of its own, so that paths in the messages are
short) or a library call. For a command the table shows the exit status and the exact line
printed on stderr; for a call the exception type and message. ``tests/test_reliability.py`` runs
the same cases and asserts the one-line / exit-2 / no-traceback contract, so the table stays
true.

The cases that need a finished run (``--resume`` with other settings, a corrupted checkpoint, an
output directory that holds a run) copy one made by :data:`BASE_TRAIN` (native backend, 0.5 s
episodes, 6 trials, a checkpoint every 2).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GHOSTDOG = REPO / "robots" / "ghostdog"
DOC = REPO / "docs" / "reliability.md"
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

#: The reference run: cheap, native, checkpointed. ``--out`` is appended.
BASE_TRAIN = [
    "train",
    "gallop",
    "--seconds",
    "0.5",
    "--trials",
    "6",
    "--checkpoint-every",
    "2",
    "--backend",
    "native",
    "--no-figures",
    "--json",
]
#: Arguments that make a bad-input command cheap should it get past its check.
CHEAP = ["--seconds", "0.2", "--trials", "2", "--backend", "native", "--no-figures"]


# --------------------------------------------------------------------------- setups


def _spec_copy(case_dir: Path, *replace: tuple[str, str], xml: str | None = None) -> None:
    """Copy the GhostDog spec + MJCF into ``case_dir/dog`` with text replacements."""
    dog = case_dir / "dog"
    dog.mkdir(parents=True)
    text = (GHOSTDOG / "robot.toml").read_text()
    for old, new in replace:
        if old not in text:
            raise AssertionError(f"{old!r} not in the GhostDog spec")
        text = text.replace(old, new)
    (dog / "robot.toml").write_text(text)
    if xml is None:
        shutil.copy(GHOSTDOG / "ghostdog.xml", dog / "ghostdog.xml")
    else:
        (dog / "ghostdog.xml").write_text(xml)


def _cut_feet(case_dir: Path) -> Path:
    """The GhostDog spec copy of :func:`_spec_copy` without its [[feet]]."""
    _spec_copy(case_dir)
    spec = case_dir / "dog" / "robot.toml"
    text = spec.read_text()
    spec.write_text(text[: text.index("# Feet for contact feedback")])
    return spec


def _copy_base(case_dir: Path, base: Path) -> Path:
    run = case_dir / "run"
    shutil.copytree(base, run)
    return run


def _latest_step(run: Path) -> Path:
    steps = [p for p in (run / "checkpoints" / "steps").iterdir() if p.name.isdigit()]
    return max(steps, key=lambda p: int(p.name))


def _corrupt_step(case_dir: Path, base: Path) -> None:
    """Flip the second half of every data file of the latest checkpoint step."""
    step = _latest_step(_copy_base(case_dir, base))
    for f in step.rglob("*"):
        if f.is_file() and f.parent.name == "d":
            b = bytearray(f.read_bytes())
            for i in range(len(b) // 2, len(b)):
                b[i] ^= 0xFF
            f.write_bytes(bytes(b))


def _garbage_meta(case_dir: Path, base: Path) -> None:
    run = _copy_base(case_dir, base)
    (run / "checkpoints" / "run.json").write_text("{not json")


def _junk_dir(case_dir: Path, base: Path) -> None:
    (case_dir / "run").mkdir()
    (case_dir / "run" / "notes.txt").write_text("someone else's files\n")


# --------------------------------------------------------------------------- cases


@dataclass
class CliCase:
    """A ``cpgjax`` command that must fail with exit 2 and one line on stderr."""

    name: str  # the bad input, in words
    argv: list[str]  # after ``cpgjax``; relative paths are inside the case's directory
    words: list[str]  # lower-case fragments the message must contain
    setup: Callable[[Path, Path], None] | None = None  # (case_dir, base_run) -> None
    needs_base: bool = False
    out: str | None = None  # a path the command must not create
    in_tests: bool = True  # False: a variant only this script runs (keeps the tests fast)


#: A robot without a floating base (a pendulum on the world).
_FIXED_ARM = """<mujoco><worldbody><geom type="plane" size="1 1 0.1"/>
<body name="arm" pos="0 0 0.5"><joint name="j" axis="0 1 0"/><geom size="0.05"/></body>
</worldbody><actuator><position joint="j" kp="10"/></actuator>
<keyframe><key name="k" qpos="0"/></keyframe></mujoco>
"""


def _mjcf_bad(d, b):
    _spec_copy(d, xml="<mujoco><worldbody><body name='torso'></worldbody></mujoco>")


CLI_CASES: list[CliCase] = [
    CliCase(
        "malformed MJCF",
        ["train", "dog/robot.toml", *CHEAP, "--out", "out"],
        ["mujoco cannot load", "ghostdog.xml"],
        _mjcf_bad,
        out="out",
    ),
    CliCase(
        "malformed robot.toml",
        ["train", "dog/robot.toml", *CHEAP, "--out", "out"],
        ["malformed toml"],
        lambda d, b: _spec_copy(d, ('name = "ghostdog"', 'name = "ghostdog')),
        out="out",
        in_tests=False,
    ),
    CliCase(
        "spec names a missing joint",
        ["train", "dog/robot.toml", *CHEAP, "--out", "out"],
        ["joint 'hip_left'", "not a hinge/slide joint", "joints:"],
        lambda d, b: _spec_copy(d, ('joint = "hip_fl"', 'joint = "hip_left"')),
        out="out",
    ),
    CliCase(
        "spec names a missing body",
        ["train", "dog/robot.toml", *CHEAP, "--out", "out"],
        ["torso_body 'chest'", "not a body", "bodies:"],
        lambda d, b: _spec_copy(d, ('torso_body = "torso"', 'torso_body = "chest"')),
        out="out",
    ),
    CliCase(
        "spec names a missing actuator",
        ["train", "dog/robot.toml", *CHEAP, "--out", "out"],
        ["actuator 'hip_left'", "actuators:"],
        lambda d, b: _spec_copy(d, ('actuator = "hip_fl"', 'actuator = "hip_left"')),
        out="out",
        in_tests=False,
    ),
    CliCase(
        "spec with a non-positive frequency",
        ["train", "dog/robot.toml", *CHEAP, "--out", "out"],
        ["frequencies must be positive"],
        lambda d, b: _spec_copy(d, ("ascending_freq = 1.7", "ascending_freq = 0")),
        out="out",
    ),
    CliCase("unknown robot", ["train", "robodog", *CHEAP], ["unknown robot 'robodog'"]),
    CliCase(
        "gait: non-positive frequency",
        ["gait", "crawl", "--ascending-freq", "0"],
        ["ascending_freq", "positive"],
    ),
    CliCase(
        "gait: negative descending frequency",
        ["gait", "gallop", "--descending-freq", "-1"],
        ["descending_freq", "positive"],
        in_tests=False,
    ),
    CliCase(
        "gait: unknown name",
        ["gait", "canter"],
        ["unknown gait 'canter'", "gallop"],
        in_tests=False,
    ),
    CliCase(
        "robot new: a model without a free joint",
        ["robot", "new", "arm.xml", "--out", "out"],
        ["has no free joint", "<freejoint/>"],
        lambda d, b: (d / "arm.xml").write_text(_FIXED_ARM),
        out="out",
    ),
    CliCase(
        "robot new: a gait with another number of legs",
        ["robot", "new", "dog/ghostdog.xml", "--gait", "tripod", "--out", "out"],
        ["has 4 legs but gait 'tripod' has 6 cells", "gaits for 4 legs"],
        lambda d, b: _spec_copy(d),
        out="out",
        in_tests=False,
    ),
    CliCase(
        "robot fit: a bundled robot without --dry-run",
        ["robot", "fit", "ghostdog"],
        ["is a bundled robot", "--dry-run"],
    ),
    CliCase(
        "robot fit: population below 4",
        ["robot", "fit", "dog/robot.toml", "--population", "2"],
        ["--population is out of range"],
        lambda d, b: _spec_copy(d),
        in_tests=False,
    ),
    CliCase(
        "robot fit: a friction that is not a number",
        ["robot", "fit", "dog/robot.toml", "--friction", "0.7,high"],
        ["--friction must be comma-separated numbers"],
        lambda d, b: _spec_copy(d),
        in_tests=False,
    ),
    CliCase(
        "train: sigma = 0",
        ["train", "gallop", *CHEAP, "--sigma", "0", "--out", "out"],
        ["sigma", "> 0"],
        out="out",
    ),
    CliCase(
        "train: sigma < 0",
        ["train", "gallop", *CHEAP, "--sigma", "-0.1", "--out", "out"],
        ["sigma", "> 0"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: lr = 0",
        ["train", "gallop", *CHEAP, "--lr", "0", "--out", "out"],
        ["lr", "> 0"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: beta > 1",
        ["train", "gallop", *CHEAP, "--beta", "1.5", "--out", "out"],
        ["beta", "(0, 1]"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: non-positive episode length",
        ["train", "gallop", "--seconds", "0", *CHEAP[2:], "--out", "out"],
        ["seconds", "> 0"],
        out="out",
    ),
    CliCase(
        "train: zero trials",
        ["train", "gallop", *CHEAP[:2], "--trials", "0", *CHEAP[4:], "--out", "out"],
        ["--trials", "positive"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: negative trials",
        ["train", "gallop", *CHEAP[:2], "--trials", "-5", *CHEAP[4:], "--out", "out"],
        ["--trials must be a positive integer", "-5"],
        out="out",
    ),
    CliCase(
        "train: a hyperparameter the learner does not have",
        ["train", "gallop", *CHEAP, "--learner", "power", "--lr", "0.3", "--out", "out"],
        ["'power' has no hyperparameter --lr", "--sigma", "--memory", "--transform"],
        out="out",
    ),
    CliCase(
        "train: H = 0",
        ["train", "gallop", *CHEAP, "--rollouts", "0", "--out", "out"],
        ["--rollouts must be an integer >= 2", "got 0"],
        out="out",
    ),
    CliCase(
        "train: H not an integer",
        ["train", "gallop", *CHEAP, "--rollouts", "2.5", "--out", "out"],
        ["--rollouts must be an integer >= 2", "got 2.5"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: H above the memory-derived maximum",
        ["train", "gallop", *CHEAP, "--rollouts", "1e12", "--out", "out"],
        ["--rollouts (h) = 1000000000000 is above the maximum", "gib available"],
        out="out",
    ),
    CliCase(
        "train: --resume with a missing --out",
        ["train", "gallop", *CHEAP, "--resume", "--out", "out"],
        ["--resume", "does not exist", "nothing to resume"],
        out="out",
    ),
    CliCase(
        "train: --resume without checkpoints",
        ["train", "gallop", *CHEAP, "--resume", "--no-checkpoints", "--out", "out"],
        ["--resume needs checkpoints", "drop --no-checkpoints"],
        out="out",
    ),
    CliCase(
        "train: --checkpoint-every without checkpoints",
        ["train", "gallop", *CHEAP, "--checkpoint-every", "5", "--no-checkpoints", "--out", "out"],
        ["--checkpoint-every needs checkpoints"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: --resume with an empty --out",
        ["train", "gallop", *CHEAP, "--resume", "--out", "empty"],
        ["--resume", "is empty", "nothing to resume"],
        lambda d, b: (d / "empty").mkdir(),
        in_tests=False,
    ),
    CliCase(
        "train: unknown learner",
        ["train", "gallop", *CHEAP, "--learner", "sgd", "--out", "out"],
        ["unknown --learner 'sgd'", "enac", "pibb"],
        out="out",
    ),
    CliCase(
        "train: unknown backend",
        ["train", "gallop", "--backend", "cuda", "--trials", "2", "--out", "out"],
        ["unknown --backend 'cuda'", "native"],
        out="out",
    ),
    CliCase(
        "train: unknown eNAC feature",
        ["train", "gallop", *CHEAP, "--feature", "fancy", "--out", "out"],
        ["unknown --feature 'fancy'", "natural"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: --frequency-sigma = 0",
        ["train", "gallop", *CHEAP, "--learn-frequency", "--frequency-sigma", "0", "--out", "out"],
        ["--frequency-sigma must be a finite number > 0", "log-frequency"],
        out="out",
    ),
    CliCase(
        "train: --frequency-sigma < 0",
        ["train", "gallop", *CHEAP, "--learn-frequency", "--frequency-sigma", "-0.05"]
        + ["--out", "out"],
        ["--frequency-sigma must be a finite number > 0"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: empty frequency range",
        ["train", "gallop", *CHEAP, "--learn-frequency", "--frequency-min", "2"]
        + ["--frequency-max", "0.5", "--out", "out"],
        ["frequency range", "is empty", "--frequency-min must be below --frequency-max"],
        out="out",
    ),
    CliCase(
        "train: frequency range without the gait's frequency",
        ["train", "gallop", *CHEAP, "--learn-frequency", "--frequency-min", "1.2", "--out", "out"],
        ["frequency range", "must contain 1"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: a frequency setting without --learn-frequency",
        ["train", "gallop", *CHEAP, "--frequency-sigma", "0.05", "--out", "out"],
        ["--frequency-sigma applies only with --learn-frequency"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: unknown feedback",
        ["train", "gallop", *CHEAP, "--feedback", "reflex", "--out", "out"],
        ["unknown --feedback 'reflex'", "phase-reset"],
        out="out",
    ),
    CliCase(
        "train: feedback gain > 1",
        ["train", "gallop", *CHEAP, "--feedback", "phase-reset", "--feedback-gain", "1.5"],
        ["--feedback-gain must be in (0, 1]", "got 1.5"],
    ),
    CliCase(
        "train: feedback gain = 0",
        ["train", "gallop", *CHEAP, "--feedback", "phase-reset", "--feedback-gain", "0"],
        ["--feedback-gain must be in (0, 1]", "got 0.0"],
        in_tests=False,
    ),
    CliCase(
        "train: feedback gain without feedback",
        ["train", "gallop", *CHEAP, "--feedback-gain", "0.5", "--out", "out"],
        ["--feedback-gain applies only with --feedback phase-reset"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: feedback for a robot without feet",
        [
            "train",
            "dog/robot.toml",
            *CHEAP[:-2],
            "mjx",
            "--feedback",
            "phase-reset",
            "--out",
            "out",
        ],
        ["robot 'ghostdog' has none", "[[feet]]"],
        lambda d, b: _cut_feet(d),
        out="out",
    ),
    CliCase(
        "train: feedback on the native backend",
        ["train", "gallop", *CHEAP, "--feedback", "phase-reset", "--out", "out"],
        ["--feedback needs the mjx backend", "open-loop", "--backend mjx or auto"],
        out="out",
    ),
    CliCase(
        "train: --resume with other settings",
        [*BASE_TRAIN, "--sigma", "0.2", "--resume", "--out", "run"],
        ["belong to another run", "(--sigma 0.1 there vs 0.2 now)"],
        _copy_base,
        needs_base=True,
    ),
    CliCase(
        "train: --resume with another seed",
        [*BASE_TRAIN, "--seed", "3", "--resume", "--out", "run"],
        ["belong to another run", "(seeds 0 there vs 3 now)"],
        _copy_base,
        needs_base=True,
        in_tests=False,
    ),
    CliCase(
        "train: --resume on a corrupted checkpoint step",
        [*BASE_TRAIN, "--resume", "--out", "run"],
        ["corrupt or incomplete", "delete that directory"],
        _corrupt_step,
        needs_base=True,
    ),
    CliCase(
        "train: --resume with unreadable checkpoint metadata",
        [*BASE_TRAIN, "--resume", "--out", "run"],
        ["run.json is unreadable"],
        _garbage_meta,
        needs_base=True,
    ),
    CliCase(
        "train: output directory holds another run",
        [*BASE_TRAIN, "--out", "run"],
        ["already holds a run", "--resume"],
        _copy_base,
        needs_base=True,
    ),
    CliCase(
        "train: output directory holds other files",
        [*BASE_TRAIN, "--out", "run"],
        ["not empty", "holds no cpgjax run"],
        _junk_dir,
    ),
    CliCase(
        "train: --resume into a directory of other files",
        [*BASE_TRAIN, "--resume", "--out", "run"],
        ["not empty", "holds no cpgjax run"],
        _junk_dir,
        in_tests=False,
    ),
    CliCase(
        "train: --out is a file",
        ["train", "gallop", *CHEAP, "--out", "out.txt"],
        ["out.txt", "not a directory"],
        lambda d, b: (d / "out.txt").write_text("x"),
    ),
    CliCase(
        "train: --randomize with an unknown key",
        ["train", "gallop", *CHEAP, "--randomize", "speed=2", "--out", "out"],
        ["--randomize: unknown key 'speed'", "known keys: mass, friction, gain, delay"],
        out="out",
    ),
    CliCase(
        "train: --randomize with a malformed range",
        ["train", "gallop", *CHEAP, "--randomize", "friction=0.5-1.2", "--out", "out"],
        ["--randomize", "is malformed", "key=lo:hi"],
        out="out",
    ),
    CliCase(
        "train: --randomize with LO above HI",
        ["train", "gallop", *CHEAP, "--randomize", "friction=1.2:0.5", "--out", "out"],
        ["--randomize", "low end 1.2 is above the high end 0.5"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: --randomize making a mass <= 0",
        ["train", "gallop", *CHEAP, "--randomize", "mass=1.5", "--out", "out"],
        ["--randomize", "scales masses down to -0.5", "mass scales must be > 0"],
        out="out",
    ),
    CliCase(
        "train: --randomize with a negative friction",
        ["train", "gallop", *CHEAP, "--randomize", "friction=-0.1:1", "--out", "out"],
        ["--randomize", "negative friction", "must be >= 0"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: --randomize with a servo gain of 0",
        ["train", "gallop", *CHEAP, "--randomize", "gain=0:1", "--out", "out"],
        ["--randomize", "servo gain scales must be > 0"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "train: --randomize with a negative delay",
        ["train", "gallop", *CHEAP, "--randomize", "delay=-0.01", "--out", "out"],
        ["--randomize", "servo delay must be >= 0 s"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "transfer: not a run directory",
        ["transfer", "nothing"],
        ["not a finished cpgjax run", "results.json is missing"],
        lambda d, b: (d / "nothing").mkdir(),
    ),
    CliCase(
        "transfer: --grid with three axes",
        ["transfer", "nothing", "--grid", "mass=0.8,1;friction=0.6,1;gain=0.7,1"],
        ["--grid has 3 axes", "at most two"],
    ),
    CliCase(
        "transfer: --grid with an unknown key",
        ["transfer", "nothing", "--grid", "speed=1,2"],
        ["--grid: unknown key 'speed'", "mass, friction, gain, delay"],
        in_tests=False,
    ),
    CliCase(
        "transfer: --grid with a zero mass scale",
        ["transfer", "nothing", "--grid", "mass=0,1"],
        ["--grid 'mass=0'", "mass scales must be > 0"],
        in_tests=False,
    ),
    CliCase(
        "eval: not a run directory",
        ["eval", "nothing"],
        ["not a finished cpgjax run", "results.json is missing"],
        lambda d, b: (d / "nothing").mkdir(),
    ),
    CliCase(
        "sweep: --grid without '='",
        ["sweep", "gallop", "--grid", "lr", *CHEAP[:-1], "--out", "out"],
        ["--grid 'lr'", "key=v1,v2"],
        out="out",
    ),
    CliCase(
        "sweep: --grid with a non-number",
        ["sweep", "gallop", "--grid", "lr=0.1,fast", *CHEAP[:-1], "--out", "out"],
        ["--grid 'lr=0.1,fast'", "numbers"],
        out="out",
    ),
    CliCase(
        "sweep: --grid over an unbatchable key",
        ["sweep", "gallop", "--grid", "n_basis=10,20", *CHEAP[:-1], "--out", "out"],
        ["'n_basis' cannot be batched", "lr, sigma, beta, rollouts"],
        out="out",
    ),
    CliCase(
        "sweep: --grid over a hyperparameter the learner does not have",
        [
            "sweep",
            "gallop",
            "--learner",
            "power",
            "--grid",
            "lr=0.1,0.2",
            *CHEAP[:-1],
            "--out",
            "out",
        ],
        ["--grid key 'lr'", "'power' has no hyperparameter lr", "sigma"],
        out="out",
    ),
    CliCase(
        "sweep: --grid with H = 1",
        ["sweep", "gallop", "--grid", "rollouts=10,1", *CHEAP[:-1], "--out", "out"],
        ["--grid rollouts=1", "rollouts must be an integer >= 2"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "sweep: --grid key given twice",
        ["sweep", "gallop", "--grid", "lr=0.1", "--grid", "lr=0.2", *CHEAP[:-1], "--out", "out"],
        ["'lr' given twice"],
        out="out",
        in_tests=False,
    ),
    CliCase(
        "sweep: --grid with a negative value",
        ["sweep", "gallop", "--grid", "sigma=0.1,-0.1", *CHEAP[:-1], "--out", "out"],
        ["--grid sigma=-0.1", "sigma must be a finite number > 0"],
        out="out",
    ),
    CliCase(
        "sweep: --grid with beta > 1",
        ["sweep", "gallop", "--grid", "beta=0.5,2", *CHEAP[:-1], "--out", "out"],
        ["beta=2", "(0, 1]"],
        out="out",
        in_tests=False,
    ),
]


@dataclass
class LibCase:
    """A library call that must raise ``exc`` with a message matching ``match``."""

    name: str
    call: str  # what the user wrote, for the table
    fn: Callable[[Path], object]  # (an empty scratch dir of its own) -> never returns
    exc: type[BaseException]
    match: str  # regex for pytest.raises(match=...)
    tags: list[str] = field(default_factory=list)


def _robot():
    from cpgjax.physics.robot import load_robot

    return load_robot("ghostdog")


def _engine(**kw):
    from cpgjax.physics.engine import Engine

    return Engine(_robot(), "native", seconds=0.1, **kw)


def _rollout_wrong_p(tmp):
    import numpy as np

    e = _engine()
    return e.rollout(np.zeros((10, e.n_params + 1), np.float32))


def _make_params(**kw):
    from cpgjax.control import controller
    from cpgjax.control.gaits import get_gait

    args = {
        "joint_cell": [0, 1, 2, 3],
        "weight_row": [0, 0, 1, 1],
        "offset": [0.1, 0.1, -0.2, -0.2],
        "scale": [0.5, 0.5, 0.8, 0.8],
    }
    args.update(kw)
    return controller.make_params(get_gait("gallop"), **args)


def _bad_gait(tmp):
    from cpgjax.control.gaits import custom_gait, element

    els = [element((1, 2), (3, 4), 0.0), element((1, 3), (2, 4), 1.0), element((1, 4), (2, 3), 0)]
    return custom_gait("lopsided", 4, els)


def _load_spec(tmp, *replace, xml=None):
    from cpgjax.physics.robot import load_robot

    _spec_copy(tmp, *replace, xml=xml)
    return load_robot(tmp / "dog" / "robot.toml")


def _foreign_checkpoint(tmp):
    from cpgjax.training.checkpoint import RunCheckpointer
    from cpgjax.training.trainer import TrainConfig

    d = tmp / "checkpoints"
    runs = [{"seed": 0, "lr": 0.1, "sigma": 0.1, "beta": 0.5}]
    RunCheckpointer(d, TrainConfig(n_trials=6), runs)
    return RunCheckpointer(d, TrainConfig(n_trials=6, learner="power"), runs)


def _config(**kw):
    from cpgjax.training.trainer import TrainConfig

    return TrainConfig(**kw).validate()


def _trainer_runs(*runs):
    """``Trainer.run(runs=...)`` on a cheap native GhostDog config (refused before any
    simulation)."""
    from cpgjax.training.trainer import TrainConfig, Trainer

    cfg = TrainConfig(task="gallop", backend="native", seconds=0.1, n_trials=1)
    return Trainer(cfg).run(runs=list(runs))


def _optimise_hyper(**fields):
    """``optimise`` of Cacla + PoWER on a quadratic with the given traced values."""
    import jax
    import jax.numpy as jnp

    L = _lib("cpgjax.learners")
    learner = L.cacla(L.power())
    hyper = learner.default_hyper
    inner = {k: v for k, v in fields.items() if k in hyper.inner._fields}
    gate = {k: v for k, v in fields.items() if k in hyper._fields}
    hyper = hyper._replace(inner=hyper.inner._replace(**inner), **gate)
    return L.optimise(learner, lambda t: -jnp.sum(t**2), jax.random.key(0), jnp.zeros(3), hyper, 2)


def _feetless(tmp):
    """An MJX engine with feedback for a GhostDog spec cut before its [[feet]]."""
    from cpgjax.physics.engine import Engine
    from cpgjax.physics.robot import load_robot

    return Engine(load_robot(_cut_feet(tmp)), "mjx", seconds=0.1, feedback="phase-reset")


def _lib(name):
    import importlib

    return importlib.import_module(name)


LIB_CASES: list[LibCase] = [
    LibCase(
        "malformed MJCF",
        "load_robot('dog/robot.toml')  # MJCF with an unclosed <body>",
        lambda t: _load_spec(t, xml="<mujoco><worldbody><body></worldbody></mujoco>"),
        ValueError,
        r"MuJoCo cannot load .*ghostdog\.xml",
    ),
    LibCase(
        "spec names a missing joint",
        "load_robot('dog/robot.toml')  # joint = \"hip_left\"",
        lambda t: _load_spec(t, ('joint = "hip_fl"', 'joint = "hip_left"')),
        ValueError,
        r"joint 'hip_left' is not a hinge/slide joint of ghostdog\.xml; joints: ",
    ),
    LibCase(
        "spec names a missing body",
        "load_robot('dog/robot.toml')  # torso_body = \"chest\"",
        lambda t: _load_spec(t, ('torso_body = "torso"', 'torso_body = "chest"')),
        ValueError,
        r"torso_body 'chest' is not a body of ghostdog\.xml; bodies: ",
    ),
    LibCase(
        "Engine.rollout with a wrong P",
        "Engine('ghostdog').rollout(np.zeros((10, 101)))",
        _rollout_wrong_p,
        ValueError,
        r"thetas must have shape \(\.\.\., 100\) for robot 'ghostdog' \(2 learned rows x 50 "
        r"basis functions\), got \(10, 101\)",
    ),
    LibCase(
        "Engine.rollout with a scalar",
        "Engine('ghostdog').rollout(0.0)",
        lambda t: _engine().rollout(0.0),
        ValueError,
        r"thetas must have shape \(\.\.\., 100\).*got \(\)",
    ),
    LibCase(
        "make_params: offsets of another length",
        "controller.make_params(gait, [0, 1, 2, 3], ..., offset=[0.1, 0.1, -0.2])",
        lambda t: _make_params(offset=[0.1, 0.1, -0.2]),
        ValueError,
        r"offset has 3 entries but there are 4 controlled joints",
    ),
    LibCase(
        "make_params: a cell the gait lacks",
        "controller.make_params(gallop, joint_cell=[0, 1, 2, 4], ...)",
        lambda t: _make_params(joint_cell=[0, 1, 2, 4]),
        ValueError,
        r"joint_cell names cells \[4\] but gait 'gallop' has cells 0\.\.3",
    ),
    LibCase(
        "make_params: weight rows with a gap",
        "controller.make_params(..., weight_row=[0, 0, 2, 2])",
        lambda t: _make_params(weight_row=[0, 0, 2, 2]),
        ValueError,
        r"weight_row must use every row 0\.\.max without gaps",
    ),
    LibCase(
        "make_params: follower lists of unequal length",
        "controller.make_params(..., follower_leader=[0], follower_gain=[])",
        lambda t: _make_params(follower_leader=[0], follower_gain=[], follower_offset=[0.0]),
        ValueError,
        r"follower_leader, follower_gain and follower_offset must match in length",
    ),
    LibCase(
        "make_params: follower of a missing joint",
        "controller.make_params(..., follower_leader=[7], ...)",
        lambda t: _make_params(follower_leader=[7], follower_gain=[1.0], follower_offset=[0.0]),
        ValueError,
        r"followers lead from joints \[7\], but joints are 0\.\.3",
    ),
    LibCase(
        "non-positive CPG frequency",
        "get_gait('crawl').cpg_params(ascending_freq=0.0)",
        lambda t: _lib("cpgjax.control.gaits").get_gait("crawl").cpg_params(ascending_freq=0.0),
        ValueError,
        r"ascending_freq must be a positive frequency in Hz, got \[0\.0, 0\.0, 0\.0, 0\.0\]",
    ),
    LibCase(
        "Engine with a negative frequency",
        "Engine('ghostdog', descending_freq=-1.0)",
        lambda t: _engine(descending_freq=-1.0),
        ValueError,
        r"descending_freq must be a positive frequency in Hz",
    ),
    LibCase(
        "non-positive convergence rate",
        "cpg.make_params(w, P, convergence_rate=0)",
        lambda t: _lib("cpgjax.control.cpg").make_params([[0.0]], [[0.0]], convergence_rate=0.0),
        ValueError,
        r"convergence_rate must be positive \(paper: 50\)",
    ),
    LibCase(
        "CPG too stiff for the step",
        "cpg.check_step(cpg.make_params(w, P, convergence_rate=5000), 0.0025)",
        lambda t: _lib("cpgjax.control.cpg").check_step(
            _lib("cpgjax.control.cpg").make_params([[0.0]], [[0.0]], convergence_rate=5000.0),
            0.0025,
        ),
        ValueError,
        r"convergence_rate 5000 1/s is too stiff for RK4 steps of 0\.0025 s",
    ),
    LibCase(
        "CPG frequency too high for the DMP step",
        "Engine('ghostdog', ascending_freq=1000)",
        lambda t: _engine(ascending_freq=1000.0),
        ValueError,
        r"DMP alpha 8 at 1000 Hz is too stiff for RK4 steps",
    ),
    LibCase(
        "sigma = 0 (eNAC)",
        "enac(sigma=0.0)",
        lambda t: _lib("cpgjax.learners").enac(sigma=0.0),
        ValueError,
        r"sigma must be a finite number > 0, got 0\.0",
    ),
    LibCase(
        "sigma < 0 (PoWER)",
        "power(sigma=-0.1)",
        lambda t: _lib("cpgjax.learners").power(sigma=-0.1),
        ValueError,
        r"sigma must be a finite number > 0, got -0\.1",
    ),
    LibCase(
        "sigma = NaN",
        "TrainConfig(sigma=nan).validate()",
        lambda t: _config(sigma=math.nan),
        ValueError,
        r"sigma must be a finite number > 0, got nan",
    ),
    LibCase(
        "sigma <= 0 in a batch's runs (Python API)",
        "Trainer(cfg).run(runs=[{'seed': 0, 'sigma': -0.1}, {'seed': 1, 'sigma': 0}])",
        lambda t: _trainer_runs({"seed": 0, "sigma": -0.1}, {"seed": 1, "sigma": 0}),
        ValueError,
        r"sigma must be a finite number > 0, got -0\.1",
    ),
    LibCase(
        "beta > 1 in a batch's runs (Python API)",
        "Trainer(cfg).run(runs=[{'seed': 0, 'beta': 1.5}])",
        lambda t: _trainer_runs({"seed": 0, "beta": 1.5}),
        ValueError,
        r"beta must be in \(0, 1\], got 1\.5",
    ),
    LibCase(
        "sigma = 0 through optimise's hyper",
        "optimise(cacla(power()), f, key, theta0, hyper(sigma=0))",
        lambda t: _optimise_hyper(sigma=0.0),
        ValueError,
        r"sigma must be a finite number > 0, got 0\.0",
    ),
    LibCase(
        "H < 2 (eNAC)",
        "enac(n_rollouts=1)",
        lambda t: _lib("cpgjax.learners").enac(n_rollouts=1),
        ValueError,
        r"n_rollouts must be an integer >= 2, got 1",
    ),
    LibCase(
        "H < 2 (PoWER)",
        "power(n_rollouts=0)",
        lambda t: _lib("cpgjax.learners").power(n_rollouts=0),
        ValueError,
        r"n_rollouts must be an integer >= 2, got 0",
    ),
    LibCase(
        "H < 2 (training config)",
        "TrainConfig(n_rollouts=1).validate()",
        lambda t: _config(n_rollouts=1),
        ValueError,
        r"n_rollouts must be an integer >= 2, got 1",
    ),
    LibCase(
        "empty learned-frequency range",
        "frequency.make(frequency_sigma=0.05, sigma=0.1, low=2.0, high=0.5)",
        lambda t: _lib("cpgjax.control.frequency").make(0.05, 0.1, low=2.0, high=0.5),
        ValueError,
        r"the frequency range \[2, 0\.5\] x the gait's is empty",
    ),
    LibCase(
        "frequency_sigma = 0 (training config)",
        "TrainConfig(learn_frequency=True, frequency_sigma=0).validate()",
        lambda t: _config(learn_frequency=True, frequency_sigma=0.0),
        ValueError,
        r"frequency_sigma must be a finite number > 0 \(in log-frequency\), got 0\.0",
    ),
    LibCase(
        "inconsistent gait coupling",
        "custom_gait('lopsided', 4, [((12),(34),0), ((13),(24),1), ((14),(23),0)])",
        _bad_gait,
        ValueError,
        r"inconsistent coupling: phase offsets around the cycle .* sum to .* not 0 mod 2 pi",
    ),
    LibCase(
        "gait pair coupled twice",
        "custom_gait('twice', 2, [((12),0), ((12),1)])",
        lambda t: _lib("cpgjax.control.gaits").custom_gait(
            "twice",
            2,
            [
                _lib("cpgjax.control.gaits").element((1, 2), 0.0),
                _lib("cpgjax.control.gaits").element((1, 2), 1.0),
            ],
        ),
        ValueError,
        r"cells 1 and 2 are coupled twice with different shifts",
    ),
    LibCase(
        "unknown learner",
        "make_learner('sgd')",
        lambda t: _lib("cpgjax.learners").make_learner("sgd"),
        ValueError,
        r"unknown learner 'sgd'; known: enac, power, cmaes, openes, snes, pibb, cacla_enac",
    ),
    LibCase(
        "unknown backend",
        "Engine('ghostdog', backend='cuda')",
        lambda t: _lib("cpgjax.physics.engine").Engine(_robot(), "cuda"),
        ValueError,
        r"unknown backend 'cuda'; use one of auto, mjx, native",
    ),
    LibCase(
        "feedback on the native backend",
        "Engine('ghostdog', 'native', feedback='phase-reset')",
        lambda t: _engine(feedback="phase-reset"),
        ValueError,
        r"the native backend computes the whole control sequence .* only valid for open-loop "
        r"controllers",
    ),
    LibCase(
        "feedback for a robot without feet",
        "Engine('dog/robot.toml', 'mjx', feedback='phase-reset')  # no [[feet]]",
        _feetless,
        ValueError,
        r"robot 'ghostdog' has none: add \[\[feet\]\]",
    ),
    LibCase(
        "checkpoint of another run",
        "RunCheckpointer(dir, TrainConfig(learner='power'), runs)  # dir holds an eNAC run",
        _foreign_checkpoint,
        ValueError,
        r"belong to another run \(learner enac there vs power now\)",
    ),
    LibCase(
        "randomize spec with an unknown key",
        "randomize.parse_spec('mas=0.2')",
        lambda t: _lib("cpgjax.physics.randomize").parse_spec("mas=0.2"),
        ValueError,
        r"unknown key 'mas'; known keys: mass, friction, gain, delay",
    ),
    LibCase(
        "randomize spec with a negative friction",
        "TrainConfig(randomize='friction=-1:1').validate()",
        lambda t: _config(randomize="friction=-1:1"),
        ValueError,
        r"randomize: 'friction=-1:1' gives a negative friction; friction scales must be >= 0",
    ),
    LibCase(
        "transfer grid with a non-number",
        "randomize.parse_grid('mass=0.8,heavy')",
        lambda t: _lib("cpgjax.physics.randomize").parse_grid("mass=0.8,heavy"),
        ValueError,
        r"--grid 'mass=0\.8,heavy' is malformed: 'heavy' is not a number",
    ),
    LibCase(
        "bad grid string",
        "parse_grid(['lr:0.1'])",
        lambda t: _lib("cpgjax.experiments.sweeps").parse_grid(["lr:0.1"]),
        ValueError,
        r"--grid 'lr:0\.1' must look like KEY=V1,V2,\.\.\.",
    ),
]


# --------------------------------------------------------------------------- running


def cli_env() -> dict:
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", str(REPO))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.setdefault("COLUMNS", "200")
    return env


def cpgjax(argv, cwd, *, timeout=600, env=None) -> subprocess.CompletedProcess:
    """Run ``python -m cpgjax argv`` in ``cwd``."""
    return subprocess.run(
        [sys.executable, "-m", "cpgjax", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or cli_env(),
    )


def make_base_run(workdir: Path, env=None) -> Path:
    """The finished reference run the ``needs_base`` cases copy."""
    base = workdir / "base"
    res = cpgjax([*BASE_TRAIN, "--out", "base"], workdir, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"reference run failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return base


def tree(path: Path) -> dict:
    """{relative path: (size, mtime_ns)} of every file and directory under ``path``."""
    if not path.exists():
        return {}
    out = {}
    for p in sorted(path.rglob("*")):
        st = p.stat()
        out[str(p.relative_to(path))] = (st.st_size if p.is_file() else -1, st.st_mtime_ns)
    return out


@dataclass
class CliOutcome:
    case: CliCase
    returncode: int
    stderr: str
    stdout: str
    changed: bool  # did the command change anything in its directory

    @property
    def lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip()]


def run_cli_case(case: CliCase, case_dir: Path, base: Path | None, env=None) -> CliOutcome:
    case_dir.mkdir(parents=True, exist_ok=True)
    if case.setup is not None:
        case.setup(case_dir, base)
    before = tree(case_dir)
    res = cpgjax(case.argv, case_dir, env=env)
    return CliOutcome(case, res.returncode, res.stderr, res.stdout, tree(case_dir) != before)


def run_cli_cases(
    workdir: Path, base: Path | None = None, *, env=None, jobs: int = 4
) -> list[CliOutcome]:
    """Run every CLI case (``jobs`` at a time), each in ``workdir/<index>``."""
    if base is None and any(c.needs_base for c in CLI_CASES):
        base = make_base_run(workdir, env)
    with ThreadPoolExecutor(jobs) as pool:
        futures = [
            pool.submit(run_cli_case, c, workdir / f"case{i:02d}", base, env)
            for i, c in enumerate(CLI_CASES)
        ]
        return [f.result() for f in futures]


def run_lib_case(case: LibCase, tmp: Path) -> tuple[str, str]:
    """(exception type, message) raised by the case; 'no error' if none."""
    try:
        case.fn(tmp)
    except Exception as exc:  # noqa: BLE001 - the table reports whatever came out
        return type(exc).__name__, str(exc)
    return "no error", ""
