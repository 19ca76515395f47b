"""What an ``mpcgps rl train`` run is: its frozen, validated record, written to
``DIR/config.json``, which a restarted run must match (docs/usage.md).

Pure: no torch, Stable-Baselines3 or Ray, so ``mpcgps rl --help`` answers at once.
"""

from __future__ import annotations

import ast
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.core.files import atomic_write
from flightstack.core.layout import OBSERVATIONS
from flightstack.core.registry import MODEL_ERRORS, WORLDS
from flightstack.core.splits import TRAINING

ALGORITHMS = {"sb3": ("ppo", "sac"), "rllib": ("ppo",)}
"""Each backend's algorithms."""
VEC_ENVS = ("batched", "dummy", "subproc")
"""How the environments are stepped together: the batched vector environment (one compiled
call per step), or Stable-Baselines3's DummyVecEnv (one process) or SubprocVecEnv."""
CONFIG_FILE = "config.json"
"""The run's record in its folder."""
EXTENDABLE = ("steps",)
"""Fields a restarted run may change: more steps continue a finished run."""


@dataclass(frozen=True)
class RlConfig:
    """One reinforcement-learning run."""

    out: Path
    """The run's folder: config.json, checkpoints/, policy.onnx."""
    algo: str = "ppo"
    """The algorithm: ppo or sac (ALGORITHMS[backend])."""
    backend: str = "sb3"
    """Who trains: sb3 (Stable-Baselines3, in this process) or rllib (RLlib on Ray)."""
    world: str = "cylinder"
    """The registered world the environment flies (mpcgps/<World>-v0)."""
    model_error: str = "none"
    """The vehicle's model error, as ``mpcgps sitl`` takes it."""
    observation: str = "paper"
    """The policy's input layout: paper (40) or paper+range (41)."""
    sensor_noise: float = 1.0
    """The sensors' noise, a multiple of the vehicle's."""
    max_duration_s: float = 7.5
    """An episode's cap, simulated seconds (the paper's training episode: 150 steps)."""
    steps: int = 100_000
    """Environment steps to train, over all environments."""
    seed: int = 0
    """The run's seed, in the training range (flightstack/core/splits.py)."""
    envs: int = 1
    """Environments stepped together."""
    vec_env: str = "dummy"
    """sb3's vectorisation (VEC_ENVS)."""
    normalize: bool = True
    """Standardise observations by running statistics (VecNormalize; the exported graph
    applies the same)."""
    checkpoint_every: int = 10_000
    """Steps between checkpoints (taken at the first rollout boundary past each multiple)."""
    params: dict = field(default_factory=dict)
    """The algorithm's constructor keywords beyond the defaults (``--param NAME=VALUE``)."""
    address: str | None = None
    """rllib: the Ray cluster's address (None: a local Ray)."""
    threads: int = 0
    """sb3 batched: the threads its kernel spreads the vehicles over (0: this machine's CPUs).
    How the steps are computed, not what: left out of the record."""

    def __post_init__(self) -> None:
        for name, choices in (("backend", tuple(ALGORITHMS)), ("world", WORLDS.names()),
                              ("model_error", MODEL_ERRORS.names()),
                              ("observation", tuple(OBSERVATIONS)), ("vec_env", VEC_ENVS)):
            if getattr(self, name) not in choices:
                raise ConfigError(f"{name} must be one of {', '.join(choices)}, "
                                  f"got {getattr(self, name)!r}")
        if self.algo not in ALGORITHMS[self.backend]:
            raise ConfigError(f"--algo {self.algo} is not available with --backend "
                              f"{self.backend} (it has {', '.join(ALGORITHMS[self.backend])})")
        if self.seed not in TRAINING:
            raise ConfigError(f"seed {self.seed!r} is outside the training range "
                              f"{TRAINING.first}..{TRAINING.stop - 1}")
        for name, least in (("steps", 1), ("envs", 1), ("checkpoint_every", 1), ("threads", 0)):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= least):
                raise ConfigError(f"{name} must be an integer >= {least}, got {value!r}")

    @property
    def env_kwargs(self) -> dict:
        """QuadrotorEnv's keywords."""
        return {"world": self.world, "model_error": self.model_error,
                "sensor_noise": self.sensor_noise, "observation": self.observation,
                "max_duration_s": self.max_duration_s}

    @property
    def variant(self) -> str:
        """The policy file's variant: backend-algorithm (sb3-ppo, sb3-sac, rllib-ppo)."""
        return f"{self.backend}-{self.algo}"

    def record(self) -> dict:
        """The JSON record written to config.json (out left out: the folder is where it is;
        threads: they do not change the run)."""
        record = asdict(self)
        del record["out"], record["threads"]
        return record

    @property
    def kernel_threads(self) -> int:
        """The batched kernel's threads: threads, or this machine's CPUs (as many as numba
        has)."""
        import numba

        return self.threads or min(os.cpu_count() or 1, numba.config.NUMBA_NUM_THREADS)

    def check_folder(self) -> None:
        """ConfigError naming the first field (other than EXTENDABLE) in which the folder's
        config.json differs, so that a restart is the same run; nothing for a new folder."""
        path = self.out / CONFIG_FILE
        if not path.is_file():
            return
        saved = json.loads(path.read_text())
        for key, value in self.record().items():
            if key not in EXTENDABLE and saved.get(key) != value:
                raise ConfigError(f"{self.out} holds a run with {key}={saved.get(key)!r}, "
                                  f"not {value!r}: give another --out")

    def write_record(self) -> None:
        """Write config.json (once the run has started: a bad option leaves no record)."""
        text = json.dumps(self.record(), indent=2, sort_keys=True).encode()
        atomic_write(self.out / CONFIG_FILE, lambda f: f.write(text))

def parse_params(items: list[str]) -> dict:
    """``NAME=VALUE`` items as keywords, each VALUE a Python literal (``n_steps=256``,
    ``learning_rate=3e-4``, ``net_arch=[64,64]``) or else a string; ConfigError for an item
    without ``=`` or a name given twice."""
    params: dict = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.isidentifier():
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE")
        if name in params:
            raise ConfigError(f"--param {name} given twice")
        try:
            params[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            params[name] = text
    return params

