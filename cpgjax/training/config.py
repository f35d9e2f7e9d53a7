"""Settings of a learning run (:class:`TrainConfig`) and the one place they are validated.

Every learner registered in :data:`cpgjax.learners.LEARNERS` (enac, power, cmaes, openes, snes,
pibb) runs under the Cacla gate; the learner is built by name through
:func:`cpgjax.learners.make_learner` from :func:`learner_kwargs`, which passes only the
settings that learner has:

=============  ========================================================================
field          learner(s) that have it (``None`` = that learner's default)
=============  ========================================================================
lr             enac (alpha, 0.1), cmaes (c_mean, 1), openes (0.05), snes (1)
sigma          all (0.1: exploration std / initial std)
feature        enac (``paper``: the paper's Psi_h = sigma^2 G eps_h, the training default;
               ``natural``: eps_h / sigma^2, the bare factory's without a Gram matrix)
ridge          enac (0 = minimum-norm pseudo-inverse)
baseline       enac (``free``: unpenalised intercept; ``joint``: the literal pseudo-inverse
               of [psi, 1])
memory         power (K best rollouts kept, 0 = current trial only)
transform      power (``clip`` | ``shift``: returns -> non-negative weights)
n_rollouts     all (H; the ES population size is H)
beta, stop_window, stop_tol   the Cacla gate around every learner (critic rate, stop rule)
=============  ========================================================================

Frequency learning (``learn_frequency``, :mod:`cpgjax.control.frequency`, docs/design.md §7)
appends the CPG's ascending and descending frequencies to theta for every learner:
``frequency_sigma`` (0.05) is their exploration std in log-frequency, ``frequency_min`` and
``frequency_max`` (0.5, 2) their bounds as multiples of the gait's frequencies. These three are
refused without ``learn_frequency``, like a learner setting given to a learner without it.

``randomize`` (``--randomize SPEC``) randomises every rollout's physics for any learner
(:mod:`cpgjax.physics.randomize`); it is validated here with the rest and stored in canonical
form by :meth:`TrainConfig.resolved`, so a resume compares ranges, not spellings.
``terrain`` (``--terrain rough:H[:SEED]``, :mod:`cpgjax.physics.terrain`) is the ground of
every rollout, likewise checked and stored canonically (flat is ``None``).

A setting given (not ``None``) to a learner that does not have it is refused, never dropped:
``TrainConfig(learner="power", lr=0.3).validate()`` raises. :meth:`TrainConfig.resolved`
fills the ``None`` settings the learner has with its defaults, so run.json and results.json
record the values a run actually used.

Contact feedback (``feedback``, ``feedback_gain``; :mod:`cpgjax.physics.feedback`) is a run
setting, not a learner's: :func:`check_feedback` refuses an unknown name, a gain outside
(0, 1] or without feedback, and feedback on the native backend.

Validation. :meth:`TrainConfig.validate` checks the run's own settings and then the
learner's with the check its factory runs (:func:`cpgjax.learner_settings.check_learner`), so
each setting's range is stated once. Every refusal is a :class:`ConfigError` whose message
names the offending setting; the CLI renders the same message with the flag instead of the
field (``n_trials`` -> ``--trials``, :data:`FLAGS`). Validation imports neither JAX nor MuJoCo
(the ranges, choices and spec parsers it uses are :mod:`cpgjax.learner_settings`,
:mod:`cpgjax.control.options`, :mod:`cpgjax.physics.options`,
:mod:`cpgjax.physics.randomize_spec` and :func:`cpgjax.physics.terrain.parse_terrain`), so a
bad value on the command line is refused in a fraction of a second.
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import math
import re
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpgjax import learner_settings as LS
from cpgjax.control import options as control_options
from cpgjax.physics import options as physics_options
from cpgjax.physics import terrain as terrain_spec
from cpgjax.physics.randomize_spec import canonical, parse_spec

#: Config fields that are counts: Python ints once resolved (:meth:`TrainConfig.resolved`).
COUNTS = ("n_trials", "n_rollouts", "checkpoint_every", "n_basis", "stop_window", "memory")

#: Config fields whose CLI flag is not ``--`` + the field with dashes.
FLAGS = {"n_trials": "--trials", "n_rollouts": "--rollouts", "task": "TASK"}

#: Names of config fields on a sweep's ``--grid``.
GRID_NAMES = {"n_rollouts": "rollouts"}

#: Config fields that are learner hyperparameters, passed only to learners that have them.
LEARNER_FIELDS = ("lr", "sigma", "feature", "ridge", "baseline", "memory", "transform")
#: Settings of the Cacla gate (every learner has them).
GATE_FIELDS = ("beta", "stop_window", "stop_tol")
#: Traced hyperparameters (batchable in one job) among the config fields.
TRACED_KEYS = ("lr", "sigma", "beta")
#: Run settings beyond the traced hyperparameters that may differ between the runs of one
#: batch (:meth:`cpgjax.training.trainer.Trainer.run`'s ``runs``): the crawl reward's posture
#: target x0 (per rollout in the reward) and eNAC's feature (a traced 0/1 in its hyper).
RUN_KEYS = ("target_spine_angle", "feature")

#: Training defaults of learner settings, with the reason (also where the factory agrees).
#: eNAC: the paper's own features (Algorithm 2.2.3, Psi_h = sigma^2 G eps_h, the ones the
#: paper's experiments use; also the factory's default wherever a basis Gram matrix is given,
#: as the trainer always gives one, so library and CLI agree). With
#: ``natural`` features the paper's alpha = sigma = 0.1 give a step of alpha sigma^2 grad J =
#: 1e-3 grad J: after 30 gallop trials |theta| was 0.002, against an exploration radius
#: sigma sqrt(P) = 1, and the last/first trial return was 0.88-1.10 (native, seeds 0-4).
#: ``paper`` preconditions the step by (sigma^2 G)^-1 (G = basis Gram over the episode,
#: eigenvalues 0.1-25): the same alpha moved |theta| to ~4 and the ratio was 1.71-5.04.
#: Scaling the natural step to the same size (alpha = 190) instead was erratic (0.96x / 2.0x).
#: ``--feature natural`` keeps the textbook eNAC.
TRAIN_DEFAULTS = {"enac": {"feature": "paper"}}


def flag(field: str) -> str:
    """The CLI flag of a config field: ``n_trials`` -> ``--trials``, ``amp_mode`` ->
    ``--amp-mode``."""
    return FLAGS.get(field, "--" + field.replace("_", "-"))


def grid_name(field: str) -> str:
    return GRID_NAMES.get(field, field)


class ConfigError(ValueError):
    """A refused setting. ``str()`` names config fields; :meth:`render` names them with
    another function (the CLI's :func:`flag`, a sweep's :func:`grid_name`)."""

    def __init__(self, render: Callable[[Callable[[str], str]], str]):
        self._render = render
        super().__init__(render(lambda f: f))

    def render(self, name: Callable[[str], str]) -> str:
        return self._render(name)

    def cli_message(self) -> str:
        return self.render(flag)


def _err(template: str, *fields: str, **values) -> ConfigError:
    """ConfigError from a template whose ``{0}``, ``{1}`` ... are the named fields."""
    return ConfigError(lambda name: template.format(*(name(f) for f in fields), **values))


def learner_keys(learner: str) -> tuple[str, ...]:
    """The keywords the named learner's factory accepts
    (:func:`cpgjax.learner_settings.learner_keys`)."""
    return tuple(LS.learner_keys(learner))


def config_keys(learner: str) -> tuple[str, ...]:
    """The config fields a learner uses: its hyperparameters among :data:`LEARNER_FIELDS`,
    ``n_rollouts`` and the gate's settings."""
    keys = set(learner_keys(learner))
    return (*(f for f in LEARNER_FIELDS if f in keys), "n_rollouts", *GATE_FIELDS)


def traced_keys(learner: str) -> tuple[str, ...]:
    """The batchable (traced) config hyperparameters of a learner, e.g. power: sigma, beta."""
    return tuple(k for k in TRACED_KEYS if k in config_keys(learner))


def robot_learner_defaults(task: str) -> dict:
    """The ``[learner]`` table of a robot.toml task (``sigma = ...``, written by ``robot fit``):
    the robot's own defaults, below the command line's and above the learner's. Empty for a
    bundled robot; the spec reader (:mod:`cpgjax.physics.spec`) validates the table."""
    path = Path(str(task))
    if path.suffix != ".toml" or not path.is_file():
        return {}
    try:
        with open(path, "rb") as f:
            table = tomllib.load(f).get("learner", {})
    except tomllib.TOMLDecodeError:
        return {}  # the spec reader names the line
    if not isinstance(table, dict):
        return {}
    return {k: v for k, v in table.items() if k in LEARNER_FIELDS}


def _factory_defaults(learner: str) -> dict:
    """The learner factory's defaults, read off its check (which has the factory's keywords
    and defaults, :data:`cpgjax.learner_settings.CHECKS`)."""
    params = inspect.signature(LS.CHECKS[learner]).parameters
    return {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Settings of a learning run. Defaults are the paper's where it gives them; a learner
    hyperparameter left ``None`` takes the learner's default (see the module docstring)."""

    task: str = "gallop"  # robot name (nao/crawl -> NAO, ghostdog/gallop) or a robot.toml path
    learner: str = "enac"  # any of cpgjax.learners.LEARNERS (always wrapped in Cacla)
    n_trials: int = 100  # trial budget (the Cacla stop can end a run after trial 60)
    n_rollouts: int = 10  # H, rollouts per trial (paper 10); the ES population size
    lr: float | None = None  # eNAC alpha (0.1); ES mean learning rate
    sigma: float | None = None  # exploration std (0.1)
    beta: float = 0.5  # Cacla critic rate (not given by the paper; docs/design.md §2)
    stop_window: int = 60  # Cacla stop: trials over which the return's rise is judged (0 = off)
    stop_tol: float = 0.3  # stop when that rise is at most stop_tol x the rollouts' spread
    feature: str | None = None  # eNAC feature scale: paper (training default) | natural
    ridge: float | None = None  # eNAC ridge (0 = minimum-norm pseudo-inverse)
    baseline: str | None = None  # eNAC intercept: free (default) | joint (literal pinv)
    memory: int | None = None  # PoWER importance-sampling memory K (0 = current trial only)
    transform: str | None = None  # PoWER returns -> weights: shift (default) | clip
    backend: str = "auto"
    mjx_impl: str | None = None  # MJX's implementation: jax (default) | warp (MuJoCo Warp)
    seconds: float | None = None  # episode length (default: robot spec)
    amp_mode: str = "unit"
    n_basis: int = 50
    target_spine_angle: float | None = None  # crawl x0 override
    ascending_freq: float | None = None
    descending_freq: float | None = None
    learn_frequency: bool = False  # learn omega1, omega2 with the weights (docs/design.md §7)
    frequency_sigma: float | None = None  # their exploration std in log-frequency (0.05)
    frequency_min: float | None = None  # lowest learned frequency, x the gait's (0.5)
    frequency_max: float | None = None  # highest learned frequency, x the gait's (2)
    checkpoint_every: int = 10
    # Randomised physics of every rollout (cpgjax.physics.randomize), e.g.
    # "mass=0.2,friction=0.5:1.2,gain=0.7:1.0,delay=0:0.04"; None = the nominal model.
    randomize: str | None = None
    feedback: str | None = None  # contact feedback: phase-reset (MJX only; docs/design.md §9)
    feedback_gain: float | None = None  # its gain K in (0, 1] (default 1, a hard reset)
    # The ground (cpgjax.physics.terrain): None = flat (the robot's own floor), or
    # "rough:H[:SEED]", bumps of up to H metres; resolved to its canonical text.
    terrain: str | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown config keys {unknown}; known: {', '.join(sorted(known))}")
        return cls(**d)

    def replace(self, **kw) -> TrainConfig:
        return dataclasses.replace(self, **kw)

    def resolved(self) -> TrainConfig:
        """This config with the learner's ``None`` hyperparameters set to the robot's
        ``[learner]`` defaults, then the training defaults (:data:`TRAIN_DEFAULTS`), then the
        factory's; validates first."""
        self.validate()
        defaults = {
            **_factory_defaults(self.learner),
            **TRAIN_DEFAULTS.get(self.learner, {}),
            **robot_learner_defaults(self.task),
        }
        fill = {
            k: defaults[k]
            for k in config_keys(self.learner)
            if k in LEARNER_FIELDS and getattr(self, k) is None and k in defaults
        }
        if self.learn_frequency:
            for k, v in frequency_defaults().items():
                if getattr(self, k) is None:
                    fill[k] = v
        if self.randomize is not None:  # equal ranges, equal text: resume compares the text
            fill["randomize"] = canonical(self.randomize)
        if self.terrain is not None:  # flat is None, the robot's own model
            text = terrain_spec.canonical(self.terrain)
            fill["terrain"] = None if text == "flat" else text
        if self.feedback is not None and self.feedback_gain is None:
            fill["feedback_gain"] = physics_options.DEFAULT_GAIN
        counts = {k: int(v) for k in COUNTS if isinstance(v := getattr(self, k), np.integer)}
        return self.replace(**counts, **fill)

    def validate(self) -> None:
        """Refuse a bad setting with a :class:`ConfigError` (one line, naming the setting).
        Imports neither JAX nor MuJoCo (see the module docstring)."""
        if self.learner not in LS.LEARNER_NAMES:
            raise _err(
                "unknown {0} {v!r}; use one of {k}",
                "learner",
                v=self.learner,
                k=", ".join(LS.LEARNER_NAMES),
            )
        for name in ("n_trials", "checkpoint_every", "n_basis"):
            v = getattr(self, name)
            if not is_int(v) or v < 1:
                raise _err("{0} must be a positive integer, got {v!r}", name, v=v)
        try:  # H's rule is the learners' own (every learner factory checks its H with it)
            LS.check_n_rollouts(self.n_rollouts)
        except (ValueError, TypeError) as exc:
            raise _named(str(exc)) from None
        if not is_int(self.n_rollouts):  # 10.0: a count is an int from here down
            raise _err("{0} must be an int, got {v!r}", "n_rollouts", v=self.n_rollouts)
        choices = {"backend": physics_options.BACKENDS, "amp_mode": control_options.AMP_MODES}
        for name, known in choices.items():
            if getattr(self, name) not in known:
                raise _err(
                    "unknown {0} {v!r}; use one of {k}",
                    name,
                    v=getattr(self, name),
                    k=", ".join(known),
                )
        for name in ("seconds", "ascending_freq", "descending_freq"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                unit = "s" if name == "seconds" else "Hz"
                raise _err("{0} must be a finite number > 0 ({u}), got {v!r}", name, u=unit, v=v)
        check_frequency(self)
        check_randomize(self.randomize)
        check_terrain(self.terrain)
        check_feedback(self.feedback, self.feedback_gain, self.backend)
        check_mjx_impl(self.mjx_impl, self.backend)
        has = config_keys(self.learner)
        foreign = [f for f in LEARNER_FIELDS if getattr(self, f) is not None and f not in has]
        if foreign:
            raise foreign_key_error(self.learner, foreign[0])
        # The learner's own ranges (lr, sigma > 0, beta in (0, 1], choices, ...): the check
        # its factory runs, without building it.
        try:
            LS.check_learner(f"cacla_{self.learner}", **learner_kwargs(self, gram=_GRAM_STANDIN))
        except ConfigError:
            raise
        except (ValueError, TypeError) as exc:
            raise _named(str(exc)) from None


def frequency_defaults() -> dict:
    """The frequency settings and their defaults (used only with ``learn_frequency``)."""
    return {
        "frequency_sigma": control_options.DEFAULT_FREQUENCY_SIGMA,
        "frequency_min": control_options.DEFAULT_FREQUENCY_MIN,
        "frequency_max": control_options.DEFAULT_FREQUENCY_MAX,
    }


def check_frequency(config: TrainConfig) -> None:
    """Refuse bad frequency-learning settings: one without ``learn_frequency``, a
    non-positive ``frequency_sigma``, bounds that are not positive, an empty range
    (``frequency_min >= frequency_max``) or one without the gait's own frequency (1)."""
    defaults = frequency_defaults()
    lf = config.learn_frequency
    if not isinstance(lf, bool | np.bool_):
        raise _err("{0} must be true or false, got {v!r}", "learn_frequency", v=lf)
    if not lf:
        given = [k for k in defaults if getattr(config, k) is not None]
        if given:
            raise _err("{0} applies only with {1}", given[0], "learn_frequency")
        return
    values = {k: getattr(config, k) for k in defaults}
    values = {k: defaults[k] if v is None else v for k, v in values.items()}
    for name, v in values.items():
        number = not isinstance(v, bool) and isinstance(v, int | float)
        if not (number and math.isfinite(v) and v > 0):
            what = "in log-frequency" if name == "frequency_sigma" else "x the gait's frequency"
            raise _err("{0} must be a finite number > 0 ({w}), got {v!r}", name, w=what, v=v)
    lo, hi = values["frequency_min"], values["frequency_max"]
    if not lo < hi:
        raise _err(
            "the frequency range {0} {lo:g} .. {1} {hi:g} is empty; {0} must be below {1}",
            "frequency_min",
            "frequency_max",
            lo=lo,
            hi=hi,
        )
    if not lo <= 1.0 <= hi:
        raise _err(
            "the frequency range {0} {lo:g} .. {1} {hi:g} must contain 1, the gait's own "
            "frequency, where learning starts",
            "frequency_min",
            "frequency_max",
            lo=lo,
            hi=hi,
        )


def frequency_learning(config: TrainConfig):
    """The :class:`cpgjax.control.frequency.FrequencyLearning` of a config (None without
    ``learn_frequency``): scale ``frequency_sigma / sigma`` with the run's (resolved) sigma."""
    if not config.learn_frequency:
        return None
    from cpgjax.control import frequency as F

    cfg = config.resolved()
    return F.make(cfg.frequency_sigma, cfg.sigma, cfg.frequency_min, cfg.frequency_max)


def foreign_key_error(learner: str, field: str, name=None) -> ConfigError:
    """``learner 'power' has no hyperparameter --lr; its hyperparameters: --sigma, ...``"""
    own = [f for f in config_keys(learner) if f not in GATE_FIELDS]

    def render(name):
        return (
            f"learner {learner!r} has no hyperparameter {name(field)}; its hyperparameters: "
            f"{', '.join(name(f) for f in own)} (and the Cacla gate's "
            f"{', '.join(name(f) for f in GATE_FIELDS)})"
        )

    return ConfigError(render)


def check_randomize(spec) -> None:
    """``randomize`` is None or a spec :func:`cpgjax.physics.randomize.parse_spec` accepts;
    refused with the parser's one-line reason (unknown key, malformed range, impossible
    value), naming the setting (``--randomize`` on the command line)."""
    if spec is None:
        return
    try:
        parse_spec(spec)
    except ValueError as exc:
        reason = str(exc)
        raise ConfigError(lambda name: f"{name('randomize')}: {reason}") from None


def check_terrain(text) -> None:
    """``terrain`` is None or a spec :func:`cpgjax.physics.terrain.parse_terrain` accepts;
    refused with its one-line reason, naming the setting (``--terrain``)."""
    if text is None:
        return
    try:
        terrain_spec.parse_terrain(text)
    except ValueError as exc:
        reason = str(exc).removeprefix("terrain ")  # "'rough:x': the height ..."
        raise ConfigError(lambda name: f"{name('terrain')} {reason}") from None


def is_int(v) -> bool:
    """Whether ``v`` is an integer count (a Python or NumPy int, not a bool or a float)."""
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def check_mjx_impl(impl, backend: str) -> None:
    """MJX's implementation (:data:`cpgjax.physics.engine.MJX_IMPLS`): a known one, and
    only with the MJX backend (``auto`` may pick native, which would ignore it)."""
    impls = physics_options.MJX_IMPLS
    if impl is None:
        return
    if impl not in impls:
        raise _err("unknown {0} {v!r}; use one of {k}", "mjx_impl", v=impl, k=", ".join(impls))
    if backend != "mjx":
        raise _err(
            "{0} applies to the MJX backend only; add {1} mjx (got {v!r})",
            "mjx_impl",
            "backend",
            v=backend,
        )


def check_feedback(feedback, gain, backend: str) -> None:
    """Contact feedback (:mod:`cpgjax.physics.feedback`): a known name, a gain K in (0, 1]
    only with it, and not on the native backend (which replays precomputed controls)."""
    known = physics_options.FEEDBACKS
    if feedback is not None and feedback not in known:
        raise _err("unknown {0} {v!r}; use one of {k}", "feedback", v=feedback, k=", ".join(known))
    if gain is not None:
        if feedback is None:
            raise _err("{0} applies only with {1} phase-reset", "feedback_gain", "feedback")
        ok = not isinstance(gain, bool) and isinstance(gain, int | float) and math.isfinite(gain)
        if not ok or not 0.0 < gain <= 1.0:
            raise _err(
                "{0} must be in (0, 1] (1 = a hard reset), got {v!r}", "feedback_gain", v=gain
            )
    if feedback is not None and backend == "native":
        raise _err(
            "{0} needs the MJX backend: the native backend computes the whole control "
            "sequence before stepping the physics, which is only valid for open-loop "
            "controllers; use {1} mjx or auto",
            "feedback",
            "backend",
        )


def learner_kwargs(config: TrainConfig, gram=None) -> dict:
    """Keywords of ``cpgjax.learners.make_learner("cacla_<learner>", ...)`` for a config:
    only the settings this learner has, ``None`` ones left to the factory. ``gram`` is the
    basis Gram matrix eNAC's ``paper`` feature needs."""
    has = config_keys(config.learner)
    kw = {
        f: getattr(config, f) for f in LEARNER_FIELDS if f in has and getattr(config, f) is not None
    }
    feature = kw.get("feature", TRAIN_DEFAULTS.get(config.learner, {}).get("feature"))
    if "feature" in has and feature is not None:
        kw["feature"] = feature
    if feature == "paper":
        kw["gram"] = gram
    kw["n_rollouts"] = config.n_rollouts
    kw.update(beta=config.beta, stop_window=config.stop_window, stop_tol=config.stop_tol)
    return kw


#: A square stand-in for eNAC's Gram matrix while validating (the factory only checks that
#: it is square; the real one needs the engine).
_GRAM_STANDIN = np.eye(1, dtype=np.float32)


def _named(message: str) -> ConfigError:
    """A learner factory's message with its config field names rendered as names."""
    fields = sorted({*LEARNER_FIELDS, *GATE_FIELDS, "n_rollouts"}, key=len, reverse=True)
    pattern = re.compile(r"(?<![\w-])(" + "|".join(fields) + r")(?![\w-])")
    parts = pattern.split(message)  # odd items are field names

    def render(name):
        return "".join(name(p) if i % 2 else p for i, p in enumerate(parts))

    return ConfigError(render)


# ---------------------------------------------------------------- inputs of multi-run jobs


def parse_learners(learners) -> tuple[str, ...]:
    """Learner names (a sequence, or one comma-separated string), checked: known
    (:data:`cpgjax.learners.LEARNERS`), unique."""
    known = LS.LEARNER_NAMES
    names = learners.split(",") if isinstance(learners, str) else list(learners)
    names = [str(n).strip().lower() for n in names if str(n).strip()]
    if not names:
        raise ValueError(f"no learners given; known: {', '.join(known)}")
    for n in names:
        if n not in known:
            raise ValueError(f"unknown learner {n!r}; known: {', '.join(known)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"learner {dup[0]!r} given twice; each learner runs once")
    return tuple(names)


def parse_seeds(seeds) -> tuple[int, ...]:
    """``seeds``: a count N (seeds 0..N-1) or an explicit sequence of distinct seeds >= 0."""
    if isinstance(seeds, bool):
        raise ValueError(f"seeds must be a number of seeds >= 1, got {seeds!r}")
    if isinstance(seeds, int | np.integer):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        return tuple(range(int(seeds)))
    out = []
    for s in seeds:
        if isinstance(s, bool) or int(s) != s or not 0 <= int(s) < 2**32:
            raise ValueError(f"a seed must be an integer in [0, 2^32), got {s!r}")
        out.append(int(s))
    if not out:
        raise ValueError("seeds must name at least one seed")
    if len(set(out)) != len(out):
        raise ValueError(f"seeds must be distinct, got {out}")
    return tuple(out)


#: Grid key -> config field (``rollouts`` -> ``n_rollouts``).
GRID_FIELDS = {v: k for k, v in GRID_NAMES.items()}


def parse_grid(items: list[str], config: TrainConfig | None = None) -> list[dict]:
    """A sweep's ``--grid``: ``["lr=0.1,0.2", "sigma=0.05,0.1"]`` -> the crossed list of
    dicts. With ``config``, keys the config's learner does not have are refused (naming its
    hyperparameters)."""
    batchable = [*(traced_keys(config.learner) if config else TRACED_KEYS), "rollouts"]
    axes = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not values.strip():
            raise ValueError(f"--grid {item!r} must look like KEY=V1,V2,...")
        if key not in batchable:
            if config is not None and key in TRACED_KEYS:  # another learner's hyperparameter
                err = foreign_key_error(config.learner, key)
                raise ValueError(f"--grid key {key!r}: {err.render(grid_name)}")
            raise ValueError(
                f"--grid key {key!r} cannot be batched; use one of {', '.join(batchable)} "
                "(run separate jobs for other settings)"
            )
        try:
            vals = [float(v) for v in values.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--grid {item!r}: values must be numbers") from None
        if key == "rollouts":  # a count: an int where the number is one (validated later)
            vals = [int(v) if v.is_integer() else v for v in vals]
        if key in axes:
            raise ValueError(f"--grid key {key!r} given twice")
        axes[key] = vals
    keys = list(axes)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*axes.values())]


def check_grid_point(config: TrainConfig, point: dict) -> TrainConfig:
    """The config of one grid point of a sweep, validated (its errors name the grid key)."""
    fields = {GRID_FIELDS.get(k, k): v for k, v in point.items()}
    unknown = sorted(set(fields) - set(config_keys(config.learner)))
    if unknown:
        raise foreign_key_error(config.learner, unknown[0])
    cfg = config.replace(**fields)
    try:
        cfg.validate()
    except ConfigError as exc:
        shown = ",".join(f"{k}={v:g}" for k, v in point.items())
        raise ValueError(f"--grid {shown}: {exc.render(grid_name)}") from None
    return cfg


def check_count(name: str, value, minimum: int = 1) -> int:
    """An integer setting of a job (trials, a budget, a sample count), at least ``minimum``."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)
