"""The training configuration: TOML into frozen dataclasses (docs/style.md principle 4).

A config file has top-level keys for the experiment (task, model error, variant, N, M, T, K,
workers) and one table per part: ``[mpc]``, ``[policy]``, ``[duals]``, ``[prior]``,
``[start]``, ``[cost]``. Every key is optional (the defaults are the paper's settings, reference
docs/algorithm.md §6.3 and docs/decisions.md §1–§14); an unknown key, a wrong type or an
out-of-range value is a ConfigError naming the file and the field (for an unknown key, also the
near match if any).
``to_toml`` writes a complete, reloadable copy (the run folder's ``config.toml``,
docs/design.md §5).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from flightstack.core.choices import DEFAULT_HORIZON, DEFAULT_ITERATIONS
from flightstack.core.errors import ConfigError, unknown_key
from flightstack.core.layout import OBSERVATIONS
from flightstack.core.registry import MODEL_ERRORS, gps_variant_names, task_names
from flightstack.core.scenario import Scenario, resolve_scenario
from flightstack.core.splits import TRAINING
from groundstation.cost import CostWeights
from training.policyprior import PriorSettings


@dataclass(frozen=True)
class MpcSettings:
    """The rollouts' receding-horizon controller (docs/decisions.md §2, §11, §12)."""

    horizon: int = DEFAULT_HORIZON
    """MPC window, control steps (1 s)."""
    iterations: int = DEFAULT_ITERATIONS
    """iLQG iterations per control step."""
    noise_scale: float = 1.0
    """Scale of the sampled action noise: u ~ N(K̃x + k̃, noise_scale² Q̃uu⁻¹)
    (docs/decisions.md §12)."""


@dataclass(frozen=True)
class PolicySettings:
    """The network and its supervised step (paper §V-C, docs/algorithm.md §4)."""

    hidden: tuple[int, ...] = (40, 40)
    """Hidden layer widths (ReLU)."""
    batches: int = 20000
    """Adam minibatches per GPS iteration."""
    batch_size: int = 50
    """Samples per minibatch."""
    learning_rate: float = 1e-3
    """Adam step size."""
    weight_decay: float = 5e-3
    """Coefficient of Σ½‖θ‖² in the loss (docs/algorithm.md §4.2)."""
    targets_at_observed_velocity: bool = False
    """Evaluate the controllers' means at the velocity the policy observed instead of the
    motion capture's (training.gps.Trainer._target_states); False = the paper's targets."""
    yaw_copies: int = 0
    """Copies of every sample, each turned to a random heading, added to the policy step
    (training.augment); 0 = the paper's data only."""
    input_std_floor: tuple[float, ...] = ()
    """Least standard deviation each input is scaled by, per sensor: (ranges m, velocity
    m/s, attitude, body rates rad/s) (training.policy.observation_std_floor); () = 1e-3 for
    every input, the GPS code's."""


@dataclass(frozen=True)
class DualSettings:
    """λ and ν of the BADMM-style updates (docs/algorithm.md §1.3, §1.4; docs/decisions.md §8,
    §9)."""

    initial_nu: float = 0.01
    """ν_t at the first iteration (gps `init_pol_wt`)."""
    dual_rate: float = 0.1
    """α of λ_t ← λ_t + α ν_t P_t mean_j(μ_π − μ_p)."""
    nu_lower_sigmas: float = 1.0
    """Mode 3: ν_t halves where KL_t < mean − this·std over t."""
    nu_upper_sigmas: float = 0.5
    """Mode 3: ν_t doubles where KL_t ≥ mean + this·std over t."""
    nu_decrease: float = 0.5
    """Mode 3 factor for a small KL."""
    nu_increase: float = 2.0
    """Mode 3 factor for a large KL."""


@dataclass(frozen=True)
class StartSettings:
    """The initial-state distribution p_i(x_1) around each condition's start (Algorithm 2)."""

    position_std_m: float = 0.1
    """Standard deviation of each start position component."""
    velocity_std_m_s: float = 0.1
    """Standard deviation of each start velocity component."""
    speeds_m_s: tuple[float, ...] = ()
    """Start speeds spread over the conditions (training/starts.py); () = the paper's."""
    altitudes_m: tuple[float, ...] = ()
    """Start (and target) altitudes spread over the conditions; () = the paper's 1.5 m."""
    vertical_speeds_m_s: tuple[float, ...] = ()
    """Start vertical velocities (NED, down positive) spread over the conditions; () = 0."""
    headings_deg: tuple[float, ...] = ()
    """Headings the conditions' tasks are turned by (training/starts.py); () = 0."""
    along_offsets_m: tuple[float, ...] = ()
    """Start offsets along the task direction spread over the conditions; () = 0."""
    yaw_offsets_deg: tuple[float, ...] = ()
    """Start headings off the task direction spread over the conditions; () = 0."""
    lateral_spread_m: float = 0.0
    """The conditions' lateral offsets stretched to span ± this (training/starts.py); 0 = the
    paper's (1.25 m in the hallway, 1.7 m at the cylinder)."""


@dataclass(frozen=True)
class TrainConfig:
    """One guided-policy-search run (Algorithm 2)."""

    task: str = "cylinder"
    """Training task, a registered world with conditions (flightstack/core/registry.py): the
    paper's 'cylinder' or 'hallway'."""
    model_error: str = "none"
    """What the controllers' model gets wrong, a registered model error: the paper's none,
    mass, rotor-bias, perturbed (docs/decisions.md §13)."""
    variant: str = "mpc-surrogate"
    """Rollout controller, a registered variant: the paper's offline, mpc-true-cost or
    mpc-surrogate (docs/decisions.md §13)."""
    seed: int = 0
    """Seeds start states, action noise, SGD and the GMM."""
    iterations: int = 5
    """K, GPS iterations."""
    conditions: int = 0
    """N, training conditions (evenly spaced over the task's set); 0 = all of them."""
    samples: int = 4
    """M, rollouts per condition and iteration."""
    steps: int = 150
    """T, control steps per rollout (0.05 s each)."""
    workers: int = 0
    """W, vehicle instances flying in parallel; 0 = the machine's core count."""
    first_instance: int = 0
    """Instance number of the first vehicle (system id 1 + i); its ports are picked by the OS
    (flightstack/launch.py), so a run never collides with a PX4, MAVSDK or another run."""
    evaluate_steps: int = 150
    """Steps of the in-process policy flights after each iteration."""
    observation: str = "paper"
    """What the policy reads: 'paper' (40-D, §V-A; every paper figure) or 'paper+range'
    (41-D, with the downward rangefinder; flightstack.core.layout.OBSERVATIONS)."""
    d_safe_m: float = 0.0
    """d_safe of the task cost's hinge max(d_safe − signed_distance(p), 0) (paper §V-A; the
    signed distance is from the vehicle's centre); 0 = the training world's task.d_safe_m.
    A plan that minimizes the cost passes an obstacle at d_safe, and the MPC that tracks it
    on a wrong model strays inward of it (docs/decisions.md §21)."""
    mpc: MpcSettings = field(default_factory=MpcSettings)
    """[mpc]"""
    policy: PolicySettings = field(default_factory=PolicySettings)
    """[policy]"""
    duals: DualSettings = field(default_factory=DualSettings)
    """[duals]"""
    prior: PriorSettings = field(default_factory=PriorSettings)
    """[prior]"""
    start: StartSettings = field(default_factory=StartSettings)
    """[start]"""
    cost: CostWeights = field(default_factory=CostWeights)
    """[cost]: the task cost's weights (paper §V-A; groundstation.cost.CostWeights)."""

    def condition_indices(self, total: int) -> tuple[int, ...]:
        """The conditions trained on, of the task's total: all, or N evenly spaced ones."""
        count = self.conditions or total
        if count >= total:
            return tuple(range(total))
        return tuple(sorted({round(i * (total - 1) / max(count - 1, 1)) for i in range(count)}))


def _choices() -> dict[str, tuple[str, ...]]:
    """The registered names a field takes (read when checked: a test's own entries count)."""
    return {"task": task_names(), "model_error": MODEL_ERRORS.names(),
            "variant": gps_variant_names(), "observation": tuple(OBSERVATIONS)}



_POSITIVE = {"hidden", "altitudes_m", "iterations", "samples", "steps", "evaluate_steps",
             "horizon",
             "batches", "batch_size", "learning_rate", "initial_nu", "nu_decrease",
             "nu_increase", "min_samples_per_cluster", "max_clusters", "max_samples",
             "strength"}
_NON_NEGATIVE = {"seed", "conditions", "workers", "first_instance", "noise_scale",
                 "weight_decay", "dual_rate", "nu_lower_sigmas", "nu_upper_sigmas",
                 "position_std_m", "velocity_std_m_s", "speeds_m_s", "input_std_floor",
                 "yaw_copies", "lateral_spread_m", "d_safe_m"}


def _check_value(name: str, value, where: str) -> None:
    """Range and choice checks of one field (ConfigError naming it)."""
    choices = _choices()
    if name in choices and value not in choices[name]:
        raise ConfigError(f"{where}: must be one of {', '.join(choices[name])}, got {value!r}")
    if name == "hidden" and value == ():
        raise ConfigError(f"{where}: expected a non-empty array, got []")
    numbers = value if isinstance(value, tuple) else (value,)
    for number in numbers:
        if isinstance(number, int | float) and not isinstance(number, bool):
            if not math.isfinite(number):
                raise ConfigError(f"{where}: must be finite, got {number!r}")
            if name in _POSITIVE and number <= 0:
                raise ConfigError(f"{where}: must be > 0, got {number!r}")
            if name in _NON_NEGATIVE and number < 0:
                raise ConfigError(f"{where}: must be >= 0, got {number!r}")
            if name == "seed" and number not in TRAINING:
                raise ConfigError(f"{where}: a training seed lies in {TRAINING.first}.."
                                  f"{TRAINING.stop - 1} (flightstack/core/splits.py), got "
                                  f"{number!r}")


def _convert(kind, value, where: str):
    """value as the field type ``kind`` (int, float, str, tuple[int, ...]) or ConfigError."""
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected an array, got {value!r}")
        item = typing.get_args(kind)[0]
        return tuple(_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(f"unsupported field type {kind!r}")


def _build(cls, data: dict, source: str, table: str):
    """An instance of the dataclass cls from a TOML table; nested tables for dataclass fields.
    An unknown key is an error that names the table's nearest key when one is close (difflib),
    since most are typos."""
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"[{table}] " if table else ""
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise unknown_key(source, unknown[0], known, table)
    values = {}
    for name, value in data.items():
        kind = hints[name]
        where = f"{source}: {prefix}{name}"
        if dataclasses.is_dataclass(kind):
            if not isinstance(value, dict):
                raise ConfigError(f"{source}: [{name}] must be a table")
            values[name] = _build(kind, value, source, name)
            continue
        if isinstance(kind, types.UnionType):
            raise TypeError(f"unsupported field type {kind!r}")
        values[name] = _convert(kind, value, where)
        _check_value(name, values[name], where)
    return cls(**values)


def load_config(path: str | Path) -> TrainConfig:
    """Read a training config file; ConfigError naming the file and field on any problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config: {exc.strerror}") from exc
    return config_from_toml(text, str(path))


def config_from_toml(text: str, source: str = "<config>") -> TrainConfig:
    """A TrainConfig from TOML text (load_config without the file)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    config = _build(TrainConfig, data, source, "")
    if len(config.policy.input_std_floor) not in (0, 4):
        raise ConfigError(f"{source}: [policy] input_std_floor must be [] or 4 numbers (ranges, "
                          f"velocity, attitude, body rates), got {config.policy.input_std_floor}")
    if config.mpc.horizon > config.steps:
        raise ConfigError(f"{source}: [mpc] horizon ({config.mpc.horizon}) exceeds steps "
                          f"({config.steps})")
    return config


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def to_toml(config: TrainConfig) -> str:
    """The complete config as TOML text; config_from_toml(to_toml(c)) == c."""
    top, tables = [], []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            lines = [f"[{f.name}]"] + [f"{g.name} = {_toml_value(getattr(value, g.name))}"
                                       for g in dataclasses.fields(value)]
            tables.append("\n".join(lines))
        else:
            top.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


def training_scenario(config: TrainConfig) -> Scenario:
    """The run's task (its world), model error (its true and nominal parameters) and variant,
    resolved once in the registries (flightstack/core/scenario.py); its seed's range."""
    return resolve_scenario(world=config.task, model_error=config.model_error,
                            task=config.task, variant=config.variant, split=TRAINING.name)
