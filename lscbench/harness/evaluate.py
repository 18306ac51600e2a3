"""Run one unit of work (method, run) on the eval episodes and score it (system-model §7).

The harness, not the method, turns what a method did (positions and beamformers) into records.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import sys
import time
import traceback
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

from lscbench import methods
from lscbench.env import BatchEnv
from lscbench.episodes import Episodes, make_episodes
from lscbench.methods.base import CausalMethod, FitContext, Method, Mission, OracleMethod, Plan, SlotState
from lscbench.model.record import episode_record
from lscbench.model.scenario import Scenario
from lscbench.profiles import Profile

# Method randomness uses spawn-key code 2; episode streams use the split codes 0 and 1.
METHOD_STREAM = 2


@dataclass(frozen=True)
class Unit:
    """One unit of work: a method's run on the eval episodes of a scenario."""

    method: str
    run: int
    scenario: Scenario
    n_episodes: int
    seed: int
    profile: Profile
    device: str = "cpu"
    agents_dir: str | None = None
    """Where a learning method's trained agent is saved (``--save-agents``), in a folder named ``label``."""
    block: tuple[int, int] | None = None
    """Eval episodes first … stop−1 only, for a method whose eval episodes are split across units (harness §3);
    None: all ``n_episodes``."""
    simulated_episodes: int | None = None
    """A learner's budget of simulated episodes over the profile's train episodes (methods.md §9); None: its own."""

    @property
    def episode_range(self) -> tuple[int, int]:
        """(first, stop) of the eval episodes this unit plays."""
        return self.block if self.block is not None else (0, self.n_episodes)

    @property
    def label(self) -> str:
        """``<method>-run<run>-<scenario_hash>`` (``-ep<first>-<last>`` for a block): unique within a
        comparison, sweeps included."""
        label = f"{self.method}-run{self.run}-{self.scenario.content_hash()}"
        return label if self.block is None else f"{label}-ep{self.block[0]}-{self.block[1] - 1}"

    def eval_episodes(self) -> Episodes:
        """The eval episodes this unit plays, numbered as in the whole comparison."""
        first, stop = self.episode_range
        return make_episodes(self.scenario, stop - first, seed=self.seed, split="eval", first=first)

    def identity(self) -> dict[str, Any]:
        """Everything that determines this unit's results (not where they go, nor the device)."""
        settings = methods.get(self.method).settings(self.scenario)
        return {
            "scenario_hash": self.scenario.content_hash(),
            "method": self.method,
            "run": self.run,
            "n_episodes": self.n_episodes,
            "seed": self.seed,
            "profile": dataclasses.asdict(self.profile),
            **({} if self.block is None else {"block": list(self.block)}),
            **({} if self.simulated_episodes is None else {"simulated_episodes": self.simulated_episodes}),
            **({"settings": settings} if settings else {}),  # only where a method has any: other keys stay
        }

    @property
    def key(self) -> str:
        """``label`` plus a hash of ``identity()``: a unit stored under this key can stand in for this one."""
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return f"{self.label}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


@dataclass
class UnitResult:
    """Records of a unit: one per eval episode, one per slot, one per training episode, and its errors."""

    unit: Unit
    episodes: list[dict[str, Any]] = field(default_factory=list)
    slots: list[dict[str, Any]] = field(default_factory=list)
    curves: list[dict[str, Any]] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)
    train_s: float = 0.0
    fitted: dict[str, Any] = field(default_factory=dict)
    machine: dict[str, Any] = field(default_factory=dict)
    """``unit_machine()`` of the process that ran the unit (a local worker, a Ray node), read where it ran."""


def method_rng(seed: int, run: int, episode: int) -> np.random.Generator:
    """The generator a method gets for one eval episode; independent of execution order."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(METHOD_STREAM, run, episode)))


def score_trajectory(
    scenario: Scenario, episodes: Episodes, row: int, positions: np.ndarray, W: np.ndarray
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The record of system-model §7 for row ``row`` of ``episodes``, and its per-slot arrays.

    positions: u(0 … T) (T+1, M, 2) m; W: (T, N, M+N) complex. Returns the record (without decide_ms) and
    ``rate``, ``snr`` (linear), ``power`` (W) and ``bound``, the DPC sum capacity on this trajectory, each (T,).
    ``bf_efficiency`` = sum_rate / Σ_t bound(t) (methods.md §2).
    """
    from solvers.dpc import dpc_bound  # cvxpy loads when the first episode is scored

    record, per_slot = episode_record(scenario, positions, W, episodes.target[row], episodes.uav_end[row])
    per_slot["bound"] = dpc_bound(positions[:-1], scenario)
    record["bf_efficiency"] = float(record["sum_rate"] / np.sum(per_slot["bound"]))
    return record, per_slot


# Solver statuses that are not warnings: a solved slot, and an SNR target out of reach (the method says so).
QUIET_STATUSES = ("optimal", "infeasible")


def solver_warnings(statuses: list[str | None]) -> int:
    """Slots whose solver reported something other than a clean solve (e.g. ``optimal_inaccurate``)."""
    return sum(status is not None and status not in QUIET_STATUSES for status in statuses)


@dataclass
class Rollout:
    """What a method did in one episode: positions (T+1, M, 2) m, W (T, N, M+N), the mean milliseconds per slot
    decision, each slot's solver status (None for methods without a solver) and the method's own record fields."""

    positions: np.ndarray
    W: np.ndarray
    decide_ms: float
    statuses: list[str | None]
    record_fields: dict[str, Any]


def rollout_causal(
    method: CausalMethod, scenario: Scenario, episodes: Episodes, row: int, rng: np.random.Generator
) -> Rollout:
    """Drive a causal method through one episode with the shared dynamics."""
    env = BatchEnv(scenario, episodes.select([row]), straight_rule=method.straight_rule, safety=method.safety)
    env.reset()
    policy = method.start_episode(scenario, Mission(episodes.uav_start[row], episodes.uav_end[row]), rng)
    decide_s, statuses, replaced = 0.0, [], 0
    for t in range(scenario.n_slots):
        Hc, hs, u = env.current_state()
        tic = time.perf_counter()
        decision = policy.decide(SlotState(t, Hc[0], hs[0], u[0]))
        decide_s += time.perf_counter() - tic
        statuses.append(decision.solver_status)
        W = _checked_array("W", decision.W, (scenario.n_antennas, scenario.n_uavs + scenario.n_antennas))
        headings, moved = decision.headings, decision.next_positions
        if headings is not None:
            headings = _checked_array("headings", headings, (scenario.n_uavs,))[None]
        if moved is not None:
            moved = _checked_array("next_positions", moved, (scenario.n_uavs, 2))[None]
        info = env.step_decoded(W[None], headings, moved)[3]
        replaced += int(np.sum(info.get("safety_changed", 0)))
    fields = policy.record_fields() if hasattr(policy, "record_fields") else {}
    if method.safety:
        fields = dict(fields, safety_changes=replaced)  # UAV moves the safety layer replaced (methods.md §9)
    return Rollout(env.positions[0], env.W[0], 1e3 * decide_s / scenario.n_slots, statuses, fields)


def rollout_oracle(
    method: OracleMethod, scenario: Scenario, episodes: Episodes, row: int, rng: np.random.Generator
) -> Rollout:
    """Ask the oracle for its plan of one episode; the decision time is the planning time per slot."""
    s = scenario
    tic = time.perf_counter()
    plan: Plan = method.plan(s, episodes.select([row]), rng)
    elapsed = time.perf_counter() - tic
    positions = _checked_array("positions", plan.positions, (s.n_slots + 1, s.n_uavs, 2)).astype(float)
    W = _checked_array("W", plan.W, (s.n_slots, s.n_antennas, s.n_uavs + s.n_antennas))
    if not np.allclose(positions[0], episodes.uav_start[row], rtol=0, atol=1e-9):
        raise ValueError("plan positions[0] must be the UAV starts u^I")
    statuses = list(plan.solver_status) if plan.solver_status is not None else [None] * s.n_slots
    if len(statuses) != s.n_slots:
        raise ValueError(f"method returned {len(statuses)} solver statuses, expected {s.n_slots}")
    return Rollout(positions, W, 1e3 * elapsed / s.n_slots, statuses, dict(plan.record_fields))


def _checked_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(value)
    if array.shape != shape:
        raise ValueError(f"method returned {name} of shape {array.shape}, expected {shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"method returned non-finite {name}")
    return array


def slot_rows(
    keys: dict[str, Any], positions: np.ndarray, target: np.ndarray, per_slot: dict[str, np.ndarray],
    statuses: list[str | None],
) -> list[dict[str, Any]]:
    """Rows of slots.parquet for one episode: slots 0 … T−1 with rate, snr, power, u(t), q(t) and the method's
    solver status ("" without a solver); a last row, slot T, carries only the final positions (its per-slot
    values are NaN)."""
    T, M = positions.shape[0] - 1, positions.shape[1]
    rows = []
    for t in range(T + 1):
        row = dict(keys, slot=t)
        for name, values in per_slot.items():
            row[name] = float(values[t]) if t < T else float("nan")
        for m in range(M):
            row[f"u{m}_x"], row[f"u{m}_y"] = float(positions[t, m, 0]), float(positions[t, m, 1])
        row["target_x"], row["target_y"], row["target_z"] = (float(c) for c in target[t])
        row["solver_status"] = (statuses[t] or "") if t < T else ""
        rows.append(row)
    return rows


def episode_keys(unit: Unit, method: Method, episodes: Episodes, row: int) -> dict[str, Any]:
    """The identifying columns of one unit's row for one eval episode."""
    return {
        "method": unit.method,
        "oracle": bool(method.oracle),
        "safety": bool(method.safety),
        "run": unit.run,
        "episode": int(episodes.index[row]),
        "episode_hash": episodes.hash(row),
        "scenario_hash": unit.scenario.content_hash(),
        "seed": unit.seed,
    }


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def unit_machine() -> dict[str, Any]:
    """Where this process runs a unit: the CPU model and, where torch is loaded, its intra-op threads. A learner's
    training curve is the same for the same seed, code and torch build on the same CPU model and thread count;
    across CPU models the float32 kernels round differently, and training grows that difference."""
    torch = sys.modules.get("torch")
    return {"cpu": cpu_model(), "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads() if torch is not None else None}


def crashed_unit(unit: Unit, trace: str) -> UnitResult:
    """The result of a unit whose worker died: every episode row failed, and the traceback kept."""
    episodes = unit.eval_episodes()
    method = methods.get(unit.method)
    result = UnitResult(unit, errors=[{"method": unit.method, "run": unit.run, "stage": "worker", "traceback": trace}],
                        machine=dict(unit_machine(), torch_threads=None))  # the worker's threads died with it
    for row in range(len(episodes)):
        keys = episode_keys(unit, method, episodes, row)
        result.episodes.append(dict(keys, **failed_record(), decide_ms=float("nan"), status="error", wall_s=0.0))
    return result


def run_unit(
    unit: Unit,
    on_episode: Callable[[], None] = lambda: None,
    on_training: Callable[[dict[str, Any]], None] = lambda record: None,
) -> UnitResult:
    """Fit the method (train split) and evaluate it on every eval episode. Failures become ``status="error"``
    rows with their traceback in ``errors``; nothing raises.

    ``on_episode`` is called after each eval episode, ``on_training`` with each training record.
    """
    result = UnitResult(unit)
    s = unit.scenario
    episodes = unit.eval_episodes()
    method: Method = methods.get(unit.method)
    fit_error, used = None, {}
    tic = time.perf_counter()
    try:
        p = unit.profile
        context = FitContext(unit.run, unit.seed + unit.run, p.training_episodes, p.fit_episodes, unit.device,
                             unit.simulated_episodes, on_training_episode=on_training)
        result.curves = [dict(r, method=unit.method, run=unit.run) for r in method.fit(s, context)]
        result.fitted = method.fitted_parameters()
        used = method.training_used()
        if unit.agents_dir is not None and method.learning:
            method.save(Path(unit.agents_dir) / unit.label)
    except Exception:
        fit_error = traceback.format_exc()
        result.errors.append({"method": unit.method, "run": unit.run, "stage": "fit", "traceback": fit_error})
    result.train_s = time.perf_counter() - tic
    result.machine = unit_machine()

    for row in range(len(episodes)):
        keys = episode_keys(unit, method, episodes, row)
        tic = time.perf_counter()
        try:
            if fit_error is not None:
                raise RuntimeError("fit failed; see the unit's fit error")
            rng = method_rng(unit.seed, unit.run, int(episodes.index[row]))
            rollout = rollout_oracle if isinstance(method, OracleMethod) else rollout_causal
            done = rollout(method, s, episodes, row, rng)
            record, per_slot = score_trajectory(s, episodes, row, done.positions, done.W)
            clash = sorted(set(done.record_fields) & set(record))
            if clash:
                raise ValueError(f"method's own record fields {clash} would replace the harness's")
            record.update(done.record_fields, solver_warnings=solver_warnings(done.statuses))
            decide_ms = done.decide_ms
            result.slots.extend(slot_rows(keys, done.positions, episodes.target[row], per_slot, done.statuses))
            status = "ok"
        except Exception:
            if fit_error is None:
                result.errors.append(
                    {"method": unit.method, "run": unit.run, "episode": keys["episode"],
                     "stage": "evaluate", "traceback": traceback.format_exc()}
                )
            record, decide_ms, status = failed_record(), float("nan"), "error"
        result.episodes.append(
            dict(keys, **record, **used, decide_ms=decide_ms, status=status, wall_s=time.perf_counter() - tic)
        )
        on_episode()
    return result


def failed_record() -> dict[str, Any]:
    """The §7 record of an episode whose method failed: no metrics, nothing met, and a feasible sum-rate of 0
    (harness §1: it is not feasible)."""
    nan = float("nan")
    return {
        "sum_rate": nan, "mean_rate": nan, "sensing_snr_db": nan, "min_slot_snr_db": nan, "bf_efficiency": nan,
        "mission_ok": False, "n_collisions": -1, "power_ok": False, "speed_ok": False,
        "sensing_ok": False, "feasible": False, "feasible_sum_rate": 0.0, "min_uav_distance_m": nan,
        "min_target_distance_m": nan, "solver_warnings": 0,
    }
