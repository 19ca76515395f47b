"""MPC-guided policy search, the paper's Algorithm 2 with eq. (1)–(5).

For k = 1..K, per training condition i (docs/algorithm.md §1.5, docs/decisions.md §5–§10; one
pass per iteration):

1. **Offline iLQG** on eq. (3): ℓ − uᵀλ_i − ν_i log π̂_i (the task cost alone while no policy
   exists), from the condition's start, warm-started from the previous iteration's controls.
2. **Rollouts**: M episodes per condition from x_1 ~ p_i(x_1) on the SITL vehicles over
   MAVLink in lockstep, flown by the variant's controller (training/controllers.py).
3. **Policy step**, eq. (2): weighted least squares of the network on the targets
   μ* = μ_p − (ν P)⁻¹ λ from the rollouts' onboard observations (training/policy.py).
4. **Linearization**: π̂_i refitted by linear regression with the GMM prior (docs/algorithm.md §3).
5. **Duals**: λ_i and ν_i (training/duals.py).

After each iteration the policy also flies every condition in process from its onboard
observations alone (training/inprocess.py); the iteration's checkpoint is written last.
"""

from __future__ import annotations

import logging
import os
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightstack.core import codec
from flightstack.core.errors import ConfigError
from flightstack.core.layout import OBSERVATION, OBSERVATIONS, STATE
from flightstack.core.scenario import Scenario
from flightstack.core.worldfile import save_world
from groundstation.conditions import conditions
from groundstation.cost import TaskCost, TaskTargets
from groundstation.episode import StartState
from groundstation.ilqg import ILQG
from groundstation.model import Model
from groundstation.rollout import Rollout
from groundstation.warmstart import stabilized_hover_controls
from training import policy as policy_lib
from training.augment import with_turned_copies
from training.config import TrainConfig, training_scenario
from training.controllers import ConditionPlan, with_policy
from training.duals import Duals, kl_controller_to_policy, update_duals
from training.inprocess import PolicyFlight, fly_batch
from training.linearization import PolicyLinearization
from training.policyprior import PolicyPrior
from training.progress import Progress
from training.runfolder import (
    RunFolder,
    atomic_write,
    load_checkpoint,
    require,
    save_checkpoint,
)
from training.starts import training_set
from training.surrogate import PolicyTerm, policy_features
from training.workers import RolloutResult, RolloutsFailed, RolloutTask, WorkerPool

_YAW_COPY_STREAM = 0x596177  # "Yaw": the turned copies' headings

log = logging.getLogger(__name__)


@dataclass
class ConditionState:
    """What GPS carries from one iteration to the next for one condition."""

    duals: Duals
    linearization: PolicyLinearization | None = None
    """π̂_i; None until the first policy exists."""
    offline_us: np.ndarray | None = None
    """The last offline solution's controls (T, 4), the next solve's warm start."""
    pool_y: np.ndarray | None = None
    """The GMM prior's pool: features (n, T, 12) of the newest complete rollouts."""
    pool_o: np.ndarray | None = None
    """... and their observations (n, T, layout.size): the prior's actions are the policy's
    μ_π(o) there, recomputed every iteration (docs/algorithm.md §3.1; gps PolicyPriorGMM.update)."""


@dataclass
class TrainState:
    """Everything a checkpoint holds."""

    iteration: int
    """GPS iterations complete."""
    conditions: list[ConditionState]
    network: policy_lib.PolicyNetwork | None = None
    sigma_pi: np.ndarray | None = None
    """Σ_π (4, 4)."""
    metrics: list[dict] = field(default_factory=list)


@dataclass
class IterationData:
    """One iteration's rollouts, stacked per condition (M, T, ...) with a validity mask."""

    rollouts: list[list[Rollout]]
    valid: list[np.ndarray]
    """(M, T) bool per condition: step t was flown."""


class Trainer:
    """Runs Algorithm 2 in a run folder (module docstring)."""

    def __init__(self, config: TrainConfig, run: RunFolder, workers: int | None = None,
                 signing_key: Path | None = None, scenario: Scenario | None = None):
        self.config = config
        self.run = run
        self.scenario = scenario or training_scenario(config)
        """The run's task, model error (true and nominal parameters) and variant, resolved once
        from the config (or by the caller, as a table's cell does) and handed down."""
        if (self.scenario.task.name, self.scenario.model_error.name,
                self.scenario.variant.name) != (config.task, config.model_error, config.variant):
            raise ValueError("Trainer: the scenario is not the config's")
        self.signing_key = signing_key
        """MAVLink 2 signing key file the workers' vehicles and links use (None: unsigned)."""
        self.workers = workers or config.workers or os.cpu_count() or 1
        self.indices = config.condition_indices(len(conditions(self.scenario.task)))
        s = config.start
        self.world, self.conditions = training_set(
            self.scenario.task, self.indices, s.speeds_m_s, s.altitudes_m, s.vertical_speeds_m_s,
            s.headings_deg, s.along_offsets_m, s.yaw_offsets_deg, s.lateral_spread_m)
        """The training world (the task's, or its turned copies) and its conditions."""
        self.layout = OBSERVATIONS[config.observation]
        """What the policy reads: the first layout.size entries of a rollout's o."""
        self.true_params, self.params = self.scenario.true_params, self.scenario.nominal_params
        """What the vehicle flies, and what the controllers' model assumes."""
        self.model = Model(self.params)
        d_safe_m = config.d_safe_m or self.world.task.d_safe_m
        self.targets = [TaskTargets.along(c.task_velocity_ned_m_s, c.task_altitude_m, d_safe_m)
                        for c in self.conditions]
        """Each condition's task targets."""
        self.task_costs = [TaskCost(t, self.world, self.params.hover_speed_rad_s, config.cost)
                           for t in self.targets]
        self.timings: dict[str, float] = {}

    # ---- state -------------------------------------------------------------------------------

    def initial_state(self) -> TrainState:
        steps = self.config.steps
        return TrainState(0, [ConditionState(Duals.initial(steps, self.config.duals))
                              for _ in self.indices])

    def train(self, state: TrainState | None = None) -> TrainState:
        """Iterate from ``state`` (a fresh run if None) to K; checkpoint after each."""
        state = state or self.initial_state()
        world_path = save_world(self.world, self.run.path / "world.json")
        with WorkerPool(self.config, self.scenario, self.run.path / "logs", self.workers,
                        world_path, self.signing_key) as pool:
            for k in range(state.iteration + 1, self.config.iterations + 1):
                self.run.clear_iteration(k)
                state = self.iteration(k, state, pool)
                self.save(state)
                log.info("iteration %d: %s", k, state.metrics[-1])
        return state

    # ---- one iteration -----------------------------------------------------------------------

    def iteration(self, k: int, state: TrainState, pool: WorkerPool) -> TrainState:
        """Steps 1–5 of the module docstring, each timed."""
        self.timings = {}
        wall0 = time.monotonic()
        plans = self._timed("offline", self.offline_phase, k, state)
        data = self._timed("rollouts", self.rollout_phase, k, plans, pool)
        network, sigma_pi, loss = self._timed("sgd", self.policy_phase, k, state, data)
        mu_pi = self._policy_means(network, data)
        conditions = self._timed("fit", self.fit_phase, k, state, data, network, mu_pi,
                                 sigma_pi)
        kl_linearized = self._linearized_kl(conditions, data)
        conditions, kl = self._timed("duals", self.dual_phase, conditions, data, mu_pi,
                                     sigma_pi)
        flights = self._timed("evaluate", self.evaluate_policy, network)
        metrics = self._metrics(k, plans, data, kl, conditions, flights, loss,
                                time.monotonic() - wall0)
        metrics["kl_linearized_mean"] = kl_linearized
        for ci, plan in enumerate(plans):
            conditions[ci].offline_us = plan.offline.us
        return TrainState(k, conditions, network, sigma_pi, state.metrics + [metrics])

    def _timed(self, phase: str, fn, *args):
        t0 = time.monotonic()
        result = fn(*args)
        self.timings[phase] = time.monotonic() - t0
        return result

    def offline_phase(self, k: int, state: TrainState) -> list[ConditionPlan]:
        """Offline iLQG on eq. (3) per condition; each plan pickled for the workers."""
        plans = []
        with Progress(len(self.conditions), f"offline {k}") as bar:
            for ci, cond in enumerate(self.conditions):
                cs = state.conditions[ci]
                policy = None
                if cs.linearization is not None:
                    lin = cs.linearization
                    policy = PolicyTerm.from_policy(lin.K, lin.k, lin.S, cs.duals.nu,
                                                    cs.duals.lam)
                x0 = cond.initial_state()
                targets = self.targets[ci]
                us0 = cs.offline_us if cs.offline_us is not None else stabilized_hover_controls(
                    self.model, x0, targets.velocity_ned_m_s, targets.altitude_m,
                    self.config.steps)
                solution = ILQG(self.model).solve(with_policy(self.task_costs[ci], policy), x0,
                                                  us0, final_pass=True)
                plan = ConditionPlan(cond.index, solution, policy, targets)
                atomic_write(self.run.plan_path(k, cond.index),
                             lambda f, plan=plan: pickle.dump(plan, f))
                plans.append(plan)
                bar.update(1, cost=solution.cost)
        return plans

    def start_states(self, k: int, cond) -> list[tuple[StartState, int, int]]:
        """M draws x_1 ~ p_i(x_1) around the condition's start, with the seeds of their action
        noise and of their sensor noise."""
        starts = []
        s = self.config.start
        for j in range(self.config.samples):
            rng = np.random.default_rng([self.config.seed, k, cond.index, j])
            p = np.asarray(cond.p_ned_m) + rng.normal(0.0, s.position_std_m, 3)
            v = np.asarray(cond.v_ned_m_s) + rng.normal(0.0, s.velocity_std_m_s, 3)
            starts.append((StartState(tuple(p), cond.yaw_rad, tuple(v)),
                           int(rng.integers(2 ** 31)),
                           int(rng.integers(2 ** 31)) % (codec.PARAM_INT32_MAX + 1)))
        return starts

    def rollout_phase(self, k: int, plans: list[ConditionPlan], pool: WorkerPool) -> IterationData:
        """N × M rollouts on the worker pool; the rollouts loaded back, per condition."""
        tasks = []
        for cond in self.conditions:
            for j, (start, seed, sensor_seed) in enumerate(self.start_states(k, cond)):
                tasks.append(RolloutTask(k, cond.index, j, start, seed, sensor_seed,
                                         str(self.run.plan_path(k, cond.index)),
                                         str(self.run.rollout_path(k, cond.index, j))))
        counts = {"flown": 0, "crashes": 0, "failed": 0}
        with Progress(len(tasks), f"rollouts {k}") as bar:
            def progress(result: RolloutResult) -> None:
                counts["flown"] += result.ok
                counts["crashes"] += result.crashed
                counts["failed"] += not result.ok
                bar.update(1, **counts)
            results = pool.run(tasks, progress)
        failed = [r for r in results if not r.ok]
        if failed:
            raise RolloutsFailed(f"iteration {k}: {len(failed)} rollouts could not be flown; "
                                 f"first: {failed[0].task.out_path}: {failed[0].error}")
        return self._load(tasks)

    def _load(self, tasks: list[RolloutTask]) -> IterationData:
        steps = self.config.steps
        by_condition = {i: [] for i in self.indices}
        for task in tasks:
            by_condition[task.condition].append(Rollout.load(task.out_path))
        rollouts = [by_condition[i] for i in self.indices]
        valid = []
        for group in rollouts:
            mask = np.zeros((len(group), steps), bool)
            for j, r in enumerate(group):
                mask[j, :r.steps] = True
            valid.append(mask)
        return IterationData(rollouts, valid)

    def policy_phase(self, k: int, state: TrainState, data: IterationData):
        """Eq. (2): the network on every flown step's (o, μ*, Q̃uu, ν), with [policy] yaw_copies
        turned copies of each (training.augment); Σ_π in closed form."""
        o, mu_p, precision, nu, lam = [], [], [], [], []
        for ci, group in enumerate(data.rollouts):
            duals = state.conditions[ci].duals
            for r in group:
                n = r.steps
                o.append(r.o[:, :self.layout.size])
                mu_p.append(np.einsum("tij,tj->ti", r.K, self._target_states(r)) + r.k)
                precision.append(r.Quu)
                nu.append(duals.nu[:n])
                lam.append(duals.lam[:n])
        o, precision, nu = np.concatenate(o), np.concatenate(precision), np.concatenate(nu)
        samples = policy_lib.policy_targets(np.concatenate(mu_p), precision, nu,
                                            np.concatenate(lam))
        o, rows = with_turned_copies(o, self.config.policy.yaw_copies,
                                     [_YAW_COPY_STREAM, self.config.seed, k])
        target, sample_precision, weight = (samples.target[rows], samples.precision[rows],
                                            samples.weight[rows])
        network = state.network
        if network is None:
            network = policy_lib.PolicyNetwork(self.config.policy.hidden,
                                               seed=self.config.seed, layout=self.layout)
            floor = self.config.policy.input_std_floor
            network.fit_normalization(o, target,
                                      policy_lib.observation_std_floor(*floor, self.layout)
                                      if floor else policy_lib.OBSERVATION_STD_FLOOR)
        settings = self.config.policy
        with Progress(settings.batches, f"sgd {k}") as bar:
            def progress(done: int, total: int, loss: float) -> None:
                bar.update(done - bar.done, loss=loss)
            loss = policy_lib.train_policy(
                network, o, target, sample_precision, weight,
                batches=settings.batches, batch_size=settings.batch_size,
                lr=settings.learning_rate, weight_decay=settings.weight_decay,
                seed=self.config.seed * 1000 + k, progress=progress)
        return network, policy_lib.policy_covariance(precision, nu), loss

    def _target_states(self, r: Rollout) -> np.ndarray:
        """The states (T, 13) the policy step evaluates the controllers at: the rollout's, or
        with the velocity the policy observed in place of the true one
        ([policy] targets_at_observed_velocity).

        Why: the policy sees the velocity sensor (noise 0.05 m/s) and the controllers the
        motion capture. Regressed on a noisy input, the network learns E[μ_p(x) | o], whose
        slope in v_z is the controllers' times var(v_z) / (var(v_z) + var(noise)), about a
        fifth in the paper-size runs: too weak a vertical loop for a policy with no altitude
        in its observation. With the controller evaluated where the policy believes the
        vehicle is, the input and the target carry the same noise.
        """
        if not self.config.policy.targets_at_observed_velocity:
            return r.x
        x = r.x.copy()
        x[:, STATE.v_ned] = r.o[:, OBSERVATION.v_ned]
        return x

    def _policy_means(self, network, data: IterationData) -> list[np.ndarray]:
        """μ_π(o) (M, T, 4) per condition, zero where not flown."""
        result = []
        for group in data.rollouts:
            mu = np.zeros((len(group), self.config.steps, 4))
            for j, r in enumerate(group):
                mu[j, :r.steps] = policy_lib.predict(network, r.o[:, :self.layout.size])
            result.append(mu)
        return result

    def fit_phase(self, k: int, state: TrainState, data: IterationData, network,
                  mu_pi: list[np.ndarray], sigma_pi: np.ndarray) -> list[ConditionState]:
        """π̂_i by linear regression with the GMM prior on each condition's complete rollouts.

        The prior is fitted on the pool of the newest complete rollouts, [y; μ_π(o)] with
        μ_π the network just trained (not the one each rollout was flown with). Crashed
        (short) rollouts stay out of the fit; a condition with fewer than two complete ones
        keeps its previous π̂.
        """
        settings = self.config.prior
        result = []
        for ci, group in enumerate(data.rollouts):
            cs = state.conditions[ci]
            full = data.valid[ci].all(axis=1)
            if full.sum() < 2:
                log.warning("condition %d: %d complete rollouts; keeping the previous π̂",
                            self.indices[ci], int(full.sum()))
                result.append(ConditionState(cs.duals, cs.linearization, cs.offline_us,
                                             cs.pool_y, cs.pool_o))
                continue
            complete = [r for r, f in zip(group, full, strict=True) if f]
            y = np.stack([policy_features(r.x) for r in complete])
            o = np.stack([r.o[:, :self.layout.size] for r in complete])
            u = mu_pi[ci][full]
            pool_y = y if cs.pool_y is None else np.concatenate([cs.pool_y, y])
            pool_o = o if cs.pool_o is None else np.concatenate([cs.pool_o, o])
            pool_y, pool_o = pool_y[-settings.max_samples:], pool_o[-settings.max_samples:]
            pool_u = policy_lib.predict(network, pool_o.reshape(-1, pool_o.shape[-1]))
            prior = PolicyPrior(settings,
                                np.random.default_rng([self.config.seed, k, self.indices[ci]]))
            prior.update(pool_y, pool_u.reshape(*pool_o.shape[:2], -1), mode="replace")
            result.append(ConditionState(cs.duals, prior.fit(y, u, sigma_pi), cs.offline_us,
                                         pool_y, pool_o))
        return result

    def _controller_means(self, group: list[Rollout]) -> tuple[np.ndarray, np.ndarray]:
        """μ_p = K x + k (M, T, 4) and Q̃uu (M, T, 4, 4) of the rollouts, identity where not
        flown (masked out by the callers)."""
        steps = self.config.steps
        mu_p = np.zeros((len(group), steps, 4))
        quu = np.tile(np.eye(4), (len(group), steps, 1, 1))
        for j, r in enumerate(group):
            mu_p[j, :r.steps] = np.einsum("tij,tj->ti", r.K, r.x) + r.k
            quu[j, :r.steps] = r.Quu
        return mu_p, quu

    def _linearized_kl(self, conditions: list[ConditionState], data: IterationData) -> float:
        """Mean KL(p ‖ π̂) over the flown steps: the controllers against the refitted
        linearized policy N(K̄ y(x) + k̄, S̄) at the rollouts' states."""
        total, count = 0.0, 0
        for ci, group in enumerate(data.rollouts):
            lin = conditions[ci].linearization
            if lin is None:
                continue
            mu_p, quu = self._controller_means(group)
            y = np.zeros((len(group), self.config.steps, 12))
            for j, r in enumerate(group):
                y[j, :r.steps] = policy_features(r.x)
            mu_lin = np.einsum("tij,mtj->mti", lin.K, y) + lin.k
            kl = kl_controller_to_policy(mu_p, quu, mu_lin, np.asarray(lin.S))
            total += float(kl[data.valid[ci]].sum())
            count += int(data.valid[ci].sum())
        return total / max(count, 1)

    def dual_phase(self, conditions: list[ConditionState], data: IterationData,
                   mu_pi: list[np.ndarray], sigma_pi: np.ndarray):
        """λ_i and ν_i per condition; the mean KL(p‖π) of each condition."""
        kls = []
        for ci, group in enumerate(data.rollouts):
            mu_p, quu = self._controller_means(group)
            cs = conditions[ci]
            duals, kl = update_duals(cs.duals, mu_pi[ci], mu_p, quu, data.valid[ci], sigma_pi,
                                     self.config.duals)
            conditions[ci] = ConditionState(duals, cs.linearization, cs.offline_us, cs.pool_y,
                                            cs.pool_o)
            kls.append(kl)
        return conditions, np.array(kls)

    def evaluate_policy(self, network) -> list[PolicyFlight]:
        """The policy from every training condition's start, in process, onboard inputs only."""
        return fly_batch(policy_lib.numpy_policy(network), self.world, self.conditions,
                         self.config.evaluate_steps, self.true_params, layout=self.layout)


    def _metrics(self, k, plans, data, kl, conditions, flights, loss, wall_s) -> dict:
        costs, crashes, rollouts = [], 0, 0
        for task_cost, group in zip(self.task_costs, data.rollouts, strict=True):
            for r in group:
                rollouts += 1
                crashes += r.crashed
                if r.steps > 1:
                    costs.append(float(np.mean(task_cost.value(r.x, r.u[:-1]))))
        nu = np.concatenate([c.duals.nu for c in conditions])
        lam = np.concatenate([c.duals.lam for c in conditions])
        return {"iteration": k, "rollouts": rollouts, "crashes": int(crashes),
                "task_cost_mean": float(np.mean(costs)) if costs else None,
                "offline_cost_mean": float(np.mean([p.offline.cost for p in plans])),
                "kl_mean": float(np.mean(kl)), "nu_mean": float(np.mean(nu)),
                "nu_min": float(np.min(nu)), "nu_max": float(np.max(nu)),
                "lambda_norm_mean": float(np.mean(np.linalg.norm(lam, axis=1))),
                "policy_loss": float(loss),
                "policy_crashes": int(sum(f.crashed for f in flights)),
                "policy_flights": len(flights),
                "wall_s": {**{p: round(t, 3) for p, t in self.timings.items()},
                           "total": round(wall_s, 3)}}

    # ---- checkpoints -------------------------------------------------------------------------

    def save(self, state: TrainState) -> Path:
        """The iteration's checkpoint, then metrics.jsonl (both atomic)."""
        arrays = {f"net/{name}": value for name, value in
                  policy_lib.network_arrays(state.network).items()}
        arrays["sigma_pi"] = state.sigma_pi
        for ci, cs in enumerate(state.conditions):
            arrays[f"c{ci}/lam"] = cs.duals.lam
            arrays[f"c{ci}/nu"] = cs.duals.nu
            arrays[f"c{ci}/offline_us"] = cs.offline_us
            if cs.linearization is not None:
                arrays[f"c{ci}/lin_K"] = cs.linearization.K
                arrays[f"c{ci}/lin_k"] = cs.linearization.k
                arrays[f"c{ci}/lin_S"] = cs.linearization.S
                arrays[f"c{ci}/pool_y"] = cs.pool_y
                arrays[f"c{ci}/pool_o"] = cs.pool_o
        meta = {"iteration": state.iteration, "conditions": list(self.indices),
                "hidden": list(self.config.policy.hidden), "metrics": state.metrics}
        path = save_checkpoint(self.run.checkpoint_path(state.iteration), arrays, meta)
        self.run.write_metrics(state.metrics)
        return path

    def load(self, k: int) -> TrainState:
        """The state after iteration k; ConfigError naming the file and field if corrupt."""
        path = self.run.checkpoint_path(k)
        arrays, meta = load_checkpoint(path)
        if meta.get("iteration") != k or meta.get("conditions") != list(self.indices):
            raise ConfigError(f"{path}: field 'meta' does not belong to iteration {k} of this "
                              f"run's conditions")
        if not isinstance(meta.get("metrics"), list) or len(meta["metrics"]) != k:
            raise ConfigError(f"{path}: field 'meta.metrics' must list {k} iterations")
        if meta.get("hidden") != list(self.config.policy.hidden):
            raise ConfigError(f"{path}: field 'meta.hidden' must be this run's layers "
                              f"{list(self.config.policy.hidden)}, got {meta.get('hidden')!r}")
        T = self.config.steps
        conditions = []
        for ci in range(len(self.indices)):
            duals = Duals(require(arrays, path, f"c{ci}/lam", (T, 4)),
                          require(arrays, path, f"c{ci}/nu", (T,)))
            cs = ConditionState(duals, None, require(arrays, path, f"c{ci}/offline_us", (T, 4)))
            if f"c{ci}/lin_K" in arrays:
                cs.linearization = PolicyLinearization(
                    K=require(arrays, path, f"c{ci}/lin_K", (T, 4, 12)),
                    k=require(arrays, path, f"c{ci}/lin_k", (T, 4)),
                    S=require(arrays, path, f"c{ci}/lin_S", (T, 4, 4)))
                cs.pool_y = require(arrays, path, f"c{ci}/pool_y", (None, T, 12))
                cs.pool_o = require(arrays, path, f"c{ci}/pool_o",
                                    (len(cs.pool_y), T, self.layout.size))
            conditions.append(cs)
        net = {name[4:]: value for name, value in arrays.items() if name.startswith("net/")}
        network = policy_lib.network_from_arrays(net, tuple(meta["hidden"]), str(path),
                                                 self.layout)
        return TrainState(k, conditions, network, require(arrays, path, "sigma_pi", (4, 4)),
                          meta["metrics"])
