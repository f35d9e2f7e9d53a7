"""The closed loop's settings and their checks, without JAX (docs/design.md §10).

:class:`EnvConfig` (the environment) and :class:`RLConfig` (a whole PPO run) live here, apart
from the modules that import JAX and brax, so that ``cpgjax rl`` refuses a bad value in a
fraction of a second, as ``cpgjax train`` does (:mod:`cpgjax.learner_settings`).
"""

from __future__ import annotations

import dataclasses
import math
import operator
from typing import NamedTuple

ENV_BACKENDS = ("native", "mjx")
#: Shaping presets of ``--shaping`` (:class:`Shaping`).
SHAPINGS = ("default", "none")
#: Starts of the policy (:attr:`RLConfig.policy_init`).
POLICY_INITS = ("zero", "brax")
#: Which policy a run keeps (:attr:`RLConfig.keep`).
KEEPS = ("best", "last")
#: Gait cycles the discount's horizon spans beyond the actuation lag (:func:`derived_discount`).
HORIZON_CYCLES = 4.0
#: The actuation lag (s) the discount's horizon covers: on the GhostDog an amplitude change
#: reaches 63 % of its effect on the joint targets after 0.19 s, and the hip servos add
#: 0.15 s (docs/design.md §10).
ACTUATION_LAG = 0.35
#: Decisions per gait cycle that a task's default decision period aims at
#: (:func:`decision_steps_for`).
DECISIONS_PER_CYCLE = 10


class Shaping(NamedTuple):
    """Weights of the reward's shaping terms (:mod:`cpgjax.rl.env`); 0 turns a term off.
    The reward is in m/s of forward progress, and each weight in that unit."""

    tilt: float = 0.5  # m/s per unit (1 - cos tilt from the keyframe), averaged over the decision
    action_rate: float = 0.1  # m/s per unit mean squared change of the action between decisions
    fall: float = 0.5  # m of progress, once, at a fall

    @classmethod
    def none(cls) -> Shaping:
        return cls(0.0, 0.0, 0.0)


class ResetNoise(NamedTuple):
    """Uniform noise on an episode's start (``--reset-noise``), each in +-X; 0: none."""

    phase: float = 0.0  # rad, one shift of every oscillator's phase (the gait stays locked)
    joints: float = 0.0  # rad, each joint's angle below the free root
    heading: float = 0.0  # rad, the torso's yaw about the vertical

    def is_none(self) -> bool:
        return not any(self)


RESET_NOISE_EXAMPLE = "phase=3.14,joints=0.05,heading=0.3"

#: The strongest training push accepted (N s) and the most pushes per episode.
MAX_PUSH_IMPULSE = 100.0
MAX_PUSHES = 20
PUSHES_EXAMPLE = "6:2"
#: The steepest training slope accepted (deg).
MAX_SLOPE_DEG = 45.0
#: Physics variants a training run draws its episodes' physics from (``--randomize``,
#: ``--slopes``): a fixed bank, one variant picked per episode.
VARIANTS = 256


class Pushes(NamedTuple):
    """Random lateral pushes of training episodes (``--pushes IMPULSE[:PER_EPISODE]``): each
    episode ``per_episode`` pushes of ``impulse`` N s on the torso, each over
    :data:`cpgjax.physics.options.PUSH_DURATION` s (the hard suite's), toward the robot's left
    or right (even odds) at a time uniform over the episode."""

    impulse: float = 0.0  # N s; 0: none
    per_episode: int = 0

    def is_none(self) -> bool:
        return self.impulse == 0.0 or self.per_episode == 0


def parse_pushes(text: str | None) -> Pushes:
    """``IMPULSE[:PER_EPISODE]`` (N s, 0 < IMPULSE <= 100; PER_EPISODE 1..20, default 1) ->
    :class:`Pushes`; None or ``none``: none."""
    if text is None or text.strip() in ("", "none"):
        return Pushes()
    hint = (
        f"write IMPULSE[:PER_EPISODE] in N s (e.g. {PUSHES_EXAMPLE!r}: two 6 N s pushes an episode)"
    )
    parts = text.strip().split(":")
    if len(parts) > 2:
        raise ValueError(f"--pushes {text!r}: too many parts; {hint}")
    try:
        impulse = float(parts[0])
    except ValueError:
        raise ValueError(f"--pushes {text!r}: the impulse is not a number; {hint}") from None
    if not (math.isfinite(impulse) and 0 < impulse <= MAX_PUSH_IMPULSE):
        raise ValueError(
            f"--pushes {text!r}: the impulse must be in (0, {MAX_PUSH_IMPULSE:g}] N s; {hint}"
        )
    n = 1
    if len(parts) == 2:
        s = parts[1].strip()
        if not (s.isdigit() and 1 <= int(s) <= MAX_PUSHES):
            raise ValueError(
                f"--pushes {text!r}: PER_EPISODE must be an integer in 1..{MAX_PUSHES}; {hint}"
            )
        n = int(s)
    return Pushes(impulse, n)


def check_slopes(deg) -> float:
    """``--slopes DEG``: a number in [0, 45) degrees (0: flat)."""
    ok = not isinstance(deg, bool) and isinstance(deg, int | float) and math.isfinite(deg)
    if not (ok and 0 <= deg < MAX_SLOPE_DEG):
        raise ValueError(
            f"--slopes must be a slope in degrees in [0, {MAX_SLOPE_DEG:g}), got {deg!r} "
            "(e.g. --slopes 10: each episode on an incline of up to 10 deg)"
        )
    return float(deg)


def check_randomize(text: str | None):
    """``--randomize SPEC`` (:func:`cpgjax.physics.randomize_spec.parse_spec`) for the closed
    loop: its physics factors, without a servo delay (the environment has no delay line)."""
    from cpgjax.physics.randomize_spec import RandomizeSpec, parse_spec

    if text is None:
        return RandomizeSpec()
    spec = parse_spec(text)
    if spec.delay != (0.0, 0.0):
        raise ValueError(
            f"--randomize {text!r}: cpgjax rl randomises mass, friction and gain, not the servo "
            "delay; drop delay=..."
        )
    return spec


def parse_reset_noise(text: str | None) -> ResetNoise:
    """``KEY=X,...`` of :class:`ResetNoise` (keys phase, joints, heading; X >= 0)."""
    if text is None or not text.strip() or text.strip() == "none":
        return ResetNoise()
    values = {}
    for item in text.split(","):
        key, eq, num = item.partition("=")
        key = key.strip()
        if key not in ResetNoise._fields:
            raise ValueError(
                f"--reset-noise: unknown key {key!r}; known keys: "
                f"{', '.join(ResetNoise._fields)} (e.g. {RESET_NOISE_EXAMPLE!r})"
            )
        try:
            v = float(num) if eq else float("nan")
        except ValueError:
            v = float("nan")
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(
                f"--reset-noise: {item.strip()!r} needs a number >= 0 (rad), e.g. "
                f"{RESET_NOISE_EXAMPLE!r}"
            )
        values[key] = v
    return ResetNoise(**values)


def _count(flag: str, v, low: int = 1) -> None:
    """``v`` an integer (Python's or NumPy's, not a bool) of at least ``low``."""
    if isinstance(v, bool) or not hasattr(v, "__index__") or operator.index(v) < low:
        raise ValueError(f"{flag} must be an integer >= {low}, got {v!r}")


class EnvConfig(NamedTuple):
    """Settings of :class:`cpgjax.rl.env.CPGEnv`; validated by :meth:`check`."""

    backend: str = "native"
    seconds: float = 10.0  # episode length, s
    amplitude_bound: float = 0.5  # amplitude scale in [1 - b, 1 + b]
    frequency_bound: float = 0.5  # frequency factor in [1 - b, 1 + b]
    contacts: bool | None = None  # foot contacts in the observation; None: when the spec has feet
    shaping: Shaping = Shaping()
    fall_tilt: float = 1.2  # rad from the keyframe's posture
    fall_height: float = 0.4  # x the keyframe torso height
    mjx_impl: str | None = None  # "jax" (default) or "warp"
    nthread: int | None = None  # native threads (default: the cores this process may use)
    amp_mode: str = "unit"
    n_basis: int = 50
    #: MuJoCo Warp only: the worlds that one program vmaps over (envs x seeds); its contact
    #: and constraint buffers are shared by them and sized for that many.
    warp_worlds: int = 1
    #: Control steps each action is held (one decision); its rewards are summed.
    decision_steps: int = 4
    #: Observe the previous action, the DMP state (y, z) and the actuators' internal state
    #: besides the oscillators and the body (a Markov state of the controller).
    markov: bool = True
    #: Noise on each training episode's start (the evaluation episode starts without).
    reset_noise: ResetNoise = ResetNoise()
    #: Training physics (``--randomize`` text, :mod:`cpgjax.physics.randomize`): every
    #: training episode runs on one of :data:`VARIANTS` drawn variants (the evaluation
    #: episode on the nominal model).
    randomize: str | None = None
    #: Training slopes (deg): each variant on an incline of angle uniform in [0, slopes]
    #: rising toward a uniform direction (a tilted gravity, :mod:`cpgjax.physics.perturb`).
    slopes: float = 0.0
    #: Random lateral pushes of training episodes (``--pushes`` text, :class:`Pushes`).
    pushes: str | None = None
    #: The ground (``--terrain``, :mod:`cpgjax.physics.terrain`) of training and evaluation.
    terrain: str | None = None
    #: The bank of physics variants (``randomize``, ``slopes``) and the key it is drawn with.
    variants: int = VARIANTS
    variant_seed: int = 0

    @property
    def randomized(self) -> bool:
        """Whether training episodes draw a physics variant (``randomize`` or ``slopes``)."""
        return not check_randomize(self.randomize).is_nominal() or self.slopes > 0

    def check(self) -> EnvConfig:
        if self.backend not in ENV_BACKENDS:
            raise ValueError(
                f"unknown backend {self.backend!r} for the closed-loop environment; use one of "
                f"{', '.join(ENV_BACKENDS)}"
            )
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ValueError(f"--seconds must be a positive episode length, got {self.seconds!r}")
        for name in ("amplitude_bound", "frequency_bound"):
            v = getattr(self, name)
            if not (0.0 <= v < 1.0):
                raise ValueError(f"{name} must be in [0, 1) (a fraction of the gait's), got {v!r}")
        if any(not (w >= 0 and math.isfinite(w)) for w in self.shaping):
            raise ValueError(f"shaping weights must be finite and >= 0, got {tuple(self.shaping)}")
        if not (0.0 < self.fall_tilt <= math.pi):
            raise ValueError(f"fall_tilt must be in (0, pi] rad, got {self.fall_tilt!r}")
        if not (0.0 <= self.fall_height < 1.0):
            raise ValueError(f"fall_height must be in [0, 1), got {self.fall_height!r}")
        _count("--decision-steps", self.decision_steps)
        noise = ResetNoise(*self.reset_noise)
        if any(not (v >= 0 and math.isfinite(v)) for v in noise):
            raise ValueError(f"--reset-noise values must be finite and >= 0, got {noise}")
        check_randomize(self.randomize)
        check_slopes(self.slopes)
        parse_pushes(self.pushes)
        from cpgjax.physics.terrain import parse_terrain

        parse_terrain(self.terrain)
        _count("variants", self.variants)
        return self


def derived_discount(decision_s: float, period_s: float, lag_s: float = ACTUATION_LAG) -> float:
    """The discount per decision whose horizon ``decision_s / (1 - gamma)`` spans
    :data:`HORIZON_CYCLES` gait cycles plus the actuation lag: ``gamma = 1 - decision_s / H``,
    ``H = HORIZON_CYCLES period_s + lag_s`` (docs/design.md §10). A decision of 64 ms on a
    0.5 s gait: H = 2.35 s, gamma = 0.973."""
    horizon = HORIZON_CYCLES * float(period_s) + float(lag_s)
    return 1.0 - float(decision_s) / max(horizon, 2.0 * float(decision_s))


def decision_steps_for(period_s: float, dt: float) -> int:
    """Control steps per decision such that one gait cycle of ``period_s`` holds about
    :data:`DECISIONS_PER_CYCLE` decisions: ``round(period_s / (D dt))``, at least 1
    (docs/design.md §10). The GhostDog's 0.588 s cycle at 16 ms: 4 (9.2 decisions a cycle);
    the NAO crawl's 1 s at 10 ms: 10."""
    return max(1, round(float(period_s) / (DECISIONS_PER_CYCLE * float(dt))))


def gait_timing(task: str) -> tuple[float, float]:
    """``(period_s, control_dt)`` of a task's robot, read from its robot.toml alone (no
    MuJoCo): the cycle is half a period at the ascending frequency and half at the
    descending one (paper 2.1.1), the slowest cell's where they differ."""
    import tomllib

    from cpgjax.physics.bundled import TASK_ROBOTS, resolve_spec

    spec = tomllib.loads(resolve_spec(TASK_ROBOTS.get(task, task)).read_text())
    gait = spec.get("gait", {})

    def slowest(v) -> float:
        return min(float(x) for x in v) if isinstance(v, list) else float(v)

    asc = slowest(gait.get("ascending_freq", 1.0))
    desc = slowest(gait.get("descending_freq", 1.0))
    return 0.5 / asc + 0.5 / desc, float(spec["control_dt"])


#: The frequency factor's bound where a robot's best constant action lies beyond the default
#: [0.5, 1.5] (docs/design.md §10, ``experiments/rl_constant_actions.py``): the NAO crawl's
#: farthest constant actions are x 1.75-1.9 its gait's frequency (0.71 m in 10 s, against
#: 0.65 m at most within x 1.5), so its range is the widest that keeps the clock running,
#: [0.1, 1.9].
FREQUENCY_BOUNDS = {"nao": 0.9}


def task_defaults(task: str) -> dict:
    """The settings of a task that follow from its gait (docs/design.md §10): the decision
    period (:func:`decision_steps_for`) and, where the robot has one, its frequency bound
    (:data:`FREQUENCY_BOUNDS`); ``RLConfig``'s own defaults otherwise."""
    from cpgjax.physics.bundled import TASK_ROBOTS

    out = {"decision_steps": decision_steps_for(*gait_timing(task))}
    robot = TASK_ROBOTS.get(task, task)
    if robot in FREQUENCY_BOUNDS:
        out["frequency_bound"] = FREQUENCY_BOUNDS[robot]
    return out


#: What a run's config meant before it named these (its settings then): one decision per
#: control step, the observation without the controller's state, the last policy kept,
#: brax's start.
EARLIER = {"decision_steps": 1, "markov": False, "keep": "last", "policy_init": "brax"}


@dataclasses.dataclass(frozen=True)
class RLConfig:
    """Every setting of a closed-loop PPO run; validated by :meth:`validate`."""

    task: str = "gallop"
    backend: str = "native"  # native or mjx (the CLI resolves auto)
    n_envs: int = 64
    #: Environment (control) steps per seed, whatever the decision period: the budget in
    #: the physics' time, comparable between decision periods.
    total_steps: int = 1_000_000
    seconds: float = 10.0  # episode length
    amplitude_bound: float = 0.5
    frequency_bound: float = 0.5
    contacts: bool | None = None
    shaping: str = "default"
    from_run: str | None = None  # an episodic run's folder whose learned theta is modulated
    mjx_impl: str | None = None
    #: Control steps each action is held (:attr:`EnvConfig.decision_steps`).
    decision_steps: int = 4
    markov: bool = True  # :attr:`EnvConfig.markov`
    #: ``--reset-noise`` text (:func:`parse_reset_noise`); None: none.
    reset_noise: str | None = None
    #: Robust training (:class:`EnvConfig`): ``--randomize``, ``--slopes``, ``--pushes``,
    #: ``--terrain`` (None / 0: off).
    randomize: str | None = None
    slopes: float = 0.0
    pushes: str | None = None
    terrain: str | None = None
    # PPO (brax's names)
    unroll_length: int = 20  # decisions
    num_minibatches: int = 4
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    #: Discount per decision; None: :func:`derived_discount` of the decision period and the
    #: gait's period.
    discounting: float | None = None
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    max_grad_norm: float | None = 1.0
    reward_scaling: float = 1.0  # the rewards are in m/s already
    normalize_observations: bool = True
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    checkpoint_every: int = 10  # iterations
    #: Start env i's first episode i/n_envs of the way in (a shorter first episode), so the
    #: envs' episodes are spread over time and every iteration samples every part of an
    #: episode (otherwise all start together, from the same keyframe, and each iteration
    #: sees one part: the start transient or the steady gait). False: brax's own start.
    stagger: bool = True
    #: The policy's start: "zero" (its output layer zeroed, so the untrained deterministic
    #: policy is the zero action, the open-loop gait, with exploration std ``init_std``
    #: before the tanh) or "brax" (brax's own initialisation, as mujoco_playground trains:
    #: a random mean, std softplus(0) = 0.69).
    policy_init: str = "zero"
    init_std: float = 0.3
    #: The policy a run ends with: "best" (of the start and the policy after every chunk of
    #: ``checkpoint_every`` iterations, by the deterministic evaluation episode) or "last".
    keep: str = "best"

    def replace(self, **kw) -> RLConfig:
        return dataclasses.replace(self, **kw)

    @classmethod
    def for_task(cls, task: str, **given) -> RLConfig:
        """The config of ``cpgjax rl TASK``: the task's own defaults (:func:`task_defaults`),
        then ``given`` (None values dropped) over them."""
        kw = {**task_defaults(task), **{k: v for k, v in given.items() if v is not None}}
        return cls(task=task, **kw)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["policy_hidden"] = list(self.policy_hidden)
        d["value_hidden"] = list(self.value_hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RLConfig:
        """The config a results.json holds; one written before decisions existed (no
        ``decision_steps``) gets the settings it ran with (:data:`EARLIER`)."""
        names = {f.name for f in dataclasses.fields(cls)}
        d = {**EARLIER, **d} if "decision_steps" not in d else d
        if d.get("reward_scaling") is None:  # then 1/dt on rewards in m per control step
            d = {**d, "reward_scaling": 1.0}
        kw = {k: v for k, v in d.items() if k in names}
        for k in ("policy_hidden", "value_hidden"):
            if k in kw:
                kw[k] = tuple(int(x) for x in kw[k])
        return cls(**kw)

    @property
    def decisions_per_iteration(self) -> int:
        """Decisions of one PPO iteration: every env unrolls ``unroll_length`` decisions
        ``num_minibatches`` times (brax's ``batch_size = n_envs``)."""
        return self.n_envs * self.unroll_length * self.num_minibatches

    @property
    def steps_per_iteration(self) -> int:
        """Environment (control) steps of one PPO iteration."""
        return self.decisions_per_iteration * self.decision_steps

    @property
    def n_iterations(self) -> int:
        return self.total_steps // self.steps_per_iteration

    def validate(self) -> RLConfig:
        _count("--envs", self.n_envs)
        _count("--steps", self.total_steps)
        _count("--decision-steps", self.decision_steps)
        _count("--unroll-length", self.unroll_length)
        _count("--minibatches", self.num_minibatches)
        _count("--epochs", self.num_updates_per_batch)
        _count("--checkpoint-every", self.checkpoint_every)
        if self.total_steps < self.steps_per_iteration:
            raise ValueError(
                f"--steps {self.total_steps} is fewer than one PPO iteration "
                f"({self.n_envs} envs x {self.unroll_length} decisions x {self.num_minibatches} "
                f"minibatches x {self.decision_steps} control steps = "
                f"{self.steps_per_iteration} steps); raise --steps or lower --envs"
            )
        if self.policy_init not in POLICY_INITS:
            raise ValueError(
                f"--policy-init must be one of {', '.join(POLICY_INITS)}, got {self.policy_init!r}"
            )
        if not (self.init_std > 0.001 and math.isfinite(self.init_std)):
            raise ValueError(f"--init-std must be > 0.001, got {self.init_std!r}")
        if self.shaping not in SHAPINGS:
            raise ValueError(
                f"--shaping must be one of {', '.join(SHAPINGS)}, got {self.shaping!r}"
            )
        if self.keep not in KEEPS:
            raise ValueError(f"--keep must be one of {', '.join(KEEPS)}, got {self.keep!r}")
        for name in ("learning_rate", "gae_lambda", "clipping_epsilon", "reward_scaling"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if self.discounting is not None and not (0 < self.discounting < 1):
            raise ValueError(f"--discount must be in (0, 1), got {self.discounting!r}")
        if not self.gae_lambda <= 1:
            raise ValueError(f"gae_lambda must be <= 1, got {self.gae_lambda!r}")
        if not (self.entropy_cost >= 0 and math.isfinite(self.entropy_cost)):
            raise ValueError(f"--entropy-cost must be >= 0, got {self.entropy_cost!r}")
        self.env_config().check()
        if self.mjx_impl == "warp" and self.terrain and self.contacts is not False:
            from cpgjax.physics.terrain import parse_terrain

            if not parse_terrain(self.terrain).is_flat:
                raise ValueError(
                    "--terrain rough on MuJoCo Warp needs --no-contacts: its foot-contact "
                    "observation assumes flat ground (or use --mjx-impl jax)"
                )
        return self

    def env_config(self, worlds: int | None = None) -> EnvConfig:
        """The environment's settings; ``worlds``: envs x seeds one program steps (MuJoCo
        Warp sizes its shared buffers for them; default ``n_envs``)."""
        return EnvConfig(
            warp_worlds=self.n_envs if worlds is None else int(worlds),
            backend=self.backend,
            seconds=self.seconds,
            amplitude_bound=self.amplitude_bound,
            frequency_bound=self.frequency_bound,
            contacts=self.contacts,
            shaping=Shaping() if self.shaping == "default" else Shaping.none(),
            mjx_impl=self.mjx_impl,
            decision_steps=self.decision_steps,
            markov=self.markov,
            reset_noise=parse_reset_noise(self.reset_noise),
            randomize=self.randomize,
            slopes=float(self.slopes),
            pushes=self.pushes,
            terrain=self.terrain,
        )
