"""The contract every registered method keeps (architecture.md; scikit-learn's ``parametrize_with_checks``).

Every check is parametrised over ``lscbench.methods.names()``, so a method is covered the day it is registered.
Each method is fitted and evaluated through the harness (``run_unit``) on a tiny scenario at a profile cut down
for this module, twice with the same seed (the determinism check), once per module (the ``runs`` fixture). Spies
around the harness's rollout functions keep what the method actually did: the fitted instance, every
``Decision`` (copied) and the flown positions and beams. The checks recompute the rules and the scores from those
with the spec's formulas written out here (system-model §3, §5–§7), not by trusting the record's own flags.

Checks, per method:

- ``test_fits_and_plays``: ``check`` passes (a refusal skips with its reason), ``fit`` and every eval episode
  succeed, the training records are dicts (as many as the method declares), and neither fitting nor deciding
  draws an episode of the eval split (methods.md §1: nothing of the eval split).
- ``test_missing_extra_skips_naming_it``: with the optional extras' packages hidden, a method that needs one is
  refused by ``check`` with a one-line ConfigError naming ``lscbench[<extra>]``, and the contract skips it.
- ``test_run_leaves_registered_settings_alone``: a method's run changes no registered class's configuration.
- ``test_decisions_obey_the_rules``: system-model §3 and §6 on what was done: power ≤ P_max in every slot,
  every move ≤ v, the straight-flight rule replayed slot by slot on the decided headings (or the method's own
  next positions flown as given), and the mission met wherever the rule applies or the method flies its own
  trajectory (an oracle's plan included).
- ``test_records_are_valid``: status ok, finite metrics, the eval episodes' hashes, sum_rate = Σ slot rates, the
  slot rows against the rollout, rates/SNR/power/collisions recomputed independently, each flag equal to the
  test's own check, ``feasible`` the conjunction of the flags, rate ≤ the DPC bound.
- ``test_deterministic``: a second run with the same seed and run gives identical records (timing columns aside),
  fitted parameters, beams, positions and training records.
- ``test_oracle_status_is_truthful``: the records' ``oracle`` column, the ``oracle`` attribute and the base class
  (``CausalMethod`` or ``OracleMethod``) agree.
- ``test_causal_methods_ignore_the_future``: a causal method, fitted, plays a copy of the eval episode whose
  target path is changed after slot T_CUT only; its beams of slots 0 … T_CUT and positions u(0 … T_CUT+1) must
  equal those the harness recorded on the episode. ``test_causality_check_catches_a_leak`` shows that the check
  flags a method that peeks one slot ahead.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import lscbench.episodes as episodes_module
import lscbench.harness.evaluate as evaluate
import lscbench.methods as methods_module
from lscbench import methods
from lscbench.episodes import Episodes, make_episodes
from lscbench.harness.evaluate import Rollout, Unit, UnitResult, method_rng, run_unit
from lscbench.methods.base import CausalMethod, Decision, Method, OracleMethod, SlotState
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.profiles import Profile

from spec_physics import (
    channels,
    collisions,
    rule_forces_straight,
    slot_powers,
    slot_rates,
    slot_snrs,
    straight_move,
    watts,
)

SCENARIO = Scenario.preset("default").replace(n_antennas=3, n_uavs=2, n_slots=8, uav_speed=50.0)
"""Tiny, and the rule still binds: start–end pairs lie 170–330 m apart and T·v = 400 m, so a UAV may turn in the
first slots and must fly straight in the last."""
PROFILE = Profile("contract", training_episodes=1, runs=1, fit_episodes=2)
"""Smaller than ``smoke``: one train episode (enough to run every learner's machinery once), and two fit episodes
for the λ and ρ fits."""
SEED, RUN = 3, 0
T_CUT = SCENARIO.n_slots // 2 - 1
"""The causality check changes the target's path after this slot."""

TIMING_COLUMNS = {"wall_s", "decide_ms", "train_wall_s"}
"""Columns that measure time, which no rerun repeats."""
FINITE_FIELDS = ("sum_rate", "mean_rate", "sensing_snr_db", "min_slot_snr_db", "bf_efficiency", "feasible_sum_rate",
                 "min_uav_distance_m", "min_target_distance_m", "decide_ms", "wall_s")
FLAGS = ("mission_ok", "power_ok", "speed_ok", "sensing_ok")
RTOL = 1e-6  # system-model §7's tolerances for power and speed
MISSION_ATOL = 1e-6

def n_eval_episodes(method: Method) -> int:
    """Two eval episodes, one for a method that declares its episodes slow (the oracle)."""
    return 1 if method.episodes_per_unit else 2


# ---- running a method once through the harness, with spies ---------------------------------------------------


@dataclass
class Played:
    """One eval episode as the harness played it: its rollout and, for a causal method, its decisions."""

    rollout: Rollout
    decisions: list[Decision] | None


@dataclass
class Run:
    method: Method
    """The instance that the harness fitted and played."""
    result: UnitResult
    played: list[Played]
    episodes: Episodes
    draws: list[tuple[str, str]] = field(default_factory=list)
    """(phase, split) of every episode drawn during the run: phase ``fit``, ``decide`` or ``harness``."""
    settings_before: dict[str, str] = field(default_factory=dict)
    settings_after: dict[str, str] = field(default_factory=dict)


class RecordingPolicy:
    """Passes a policy's decisions through, keeping a copy of each (a method may reuse its arrays)."""

    def __init__(self, policy: Any, decisions: list[Decision]) -> None:
        self._policy, self._decisions = policy, decisions

    def decide(self, state: SlotState) -> Decision:
        decision = self._policy.decide(state)
        self._decisions.append(dataclasses.replace(
            decision, W=np.array(decision.W, copy=True),
            headings=None if decision.headings is None else np.array(decision.headings, dtype=float, copy=True),
            next_positions=None if decision.next_positions is None else np.array(decision.next_positions,
                                                                                  dtype=float, copy=True)))
        return decision

    def __getattr__(self, name: str) -> Any:  # record_fields, if the policy has them
        return getattr(self._policy, name)


def registered_settings() -> dict[str, str]:
    """Per registered name, a text of its class's own attributes (nested configuration included), to see whether
    running one method changes what it or another is configured with."""
    texts = {}
    for name in methods.names():
        parts = []
        for klass in type(methods.get(name)).__mro__:
            for key, value in sorted(vars(klass).items()):
                if not (key.startswith("__") or callable(value)
                        or isinstance(value, (property, classmethod, staticmethod))):
                    parts.append(f"{klass.__qualname__}.{key}={value!r}")
        texts[name] = "\n".join(parts)
    return texts


PRISTINE = registered_settings()
"""The registered configuration at collection, before any test of the session has run a method."""


def play(name: str) -> Run:
    """``run_unit`` of ``name`` on SCENARIO under PROFILE, with spies that keep what the method did."""
    probe = methods.get(name)
    try:
        probe.check(SCENARIO)
    except ConfigError as refusal:
        pytest.skip(f"{name} refused by check: {refusal}")
    n = n_eval_episodes(probe)
    unit = Unit(name, RUN, SCENARIO, n, SEED, PROFILE)
    captured: dict[str, Any] = {}
    played: list[Played] = []
    draws: list[tuple[str, str]] = []
    phase = ["harness"]
    real_get, real_causal, real_oracle = methods_module.get, evaluate.rollout_causal, evaluate.rollout_oracle
    real_episode_rng = episodes_module.episode_rng

    def spy_get(wanted: str) -> Method:
        method = real_get(wanted)
        if wanted == name and "method" not in captured:
            captured["method"] = method
            real_fit = method.fit

            def fit(scenario, context):
                phase[0] = "fit"
                try:
                    return real_fit(scenario, context)
                finally:
                    phase[0] = "harness"

            method.fit = fit
        return method

    def spy_causal(method, scenario, episodes, row, rng):
        decisions: list[Decision] = []
        real_start = method.start_episode
        method.start_episode = lambda *args: RecordingPolicy(real_start(*args), decisions)
        phase[0] = "decide"
        try:
            done = real_causal(method, scenario, episodes, row, rng)
        finally:
            phase[0] = "harness"
            del method.start_episode
        played.append(Played(done, decisions))
        return done

    def spy_oracle(method, scenario, episodes, row, rng):
        phase[0] = "decide"
        try:
            done = real_oracle(method, scenario, episodes, row, rng)
        finally:
            phase[0] = "harness"
        played.append(Played(done, None))
        return done

    def spy_episode_rng(seed, split, index, part):
        draws.append((phase[0], split))
        return real_episode_rng(seed, split, index, part)

    before = registered_settings()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(methods_module, "get", spy_get)
        patch.setattr(evaluate, "rollout_causal", spy_causal)
        patch.setattr(evaluate, "rollout_oracle", spy_oracle)
        patch.setattr(episodes_module, "episode_rng", spy_episode_rng)
        result = run_unit(unit)
    method = captured["method"]
    vars(method).pop("fit", None)  # the instance's own fit again
    return Run(method, result, played, make_episodes(SCENARIO, n, seed=SEED, split="eval"), draws,
               before, registered_settings())


class Runs:
    """Each method's two runs, made on first use and kept for the module."""

    def __init__(self) -> None:
        self._runs: dict[tuple[str, int], Run] = {}

    def get(self, name: str, repeat: int = 0) -> Run:
        key = (name, repeat)
        if key not in self._runs:
            self._runs[key] = play(name)
        return self._runs[key]

    def ok(self, name: str, repeat: int = 0) -> Run:
        """The run, which must have fitted and played every episode."""
        run = self.get(name, repeat)
        traces = "\n".join(error["traceback"] for error in run.result.errors)
        assert not run.result.errors, f"{name} failed:\n{traces}"
        assert [r["status"] for r in run.result.episodes] == ["ok"] * len(run.episodes)
        assert len(run.played) == len(run.episodes)
        return run


@pytest.fixture(scope="module")
def runs() -> Runs:
    return Runs()


NAMES = methods.names()
# Every check of every method on one pytest -n 2 --dist loadgroup worker, which plays each method once (``runs``).
pytestmark = pytest.mark.xdist_group("contract")


# ---- the checks ----------------------------------------------------------------------------------------------


def test_registry_lists_every_method_once():
    assert NAMES == sorted(set(NAMES)) and len(NAMES) > 0
    for name in NAMES:
        method = methods.get(name)
        assert method.name == name
        assert methods.get(name) is not method, "get must return a fresh instance"


@pytest.mark.parametrize("name", NAMES)
def test_fits_and_plays(runs, name):
    run = runs.ok(name)
    curves = run.result.curves
    assert all(isinstance(record, dict) and record["method"] == name for record in curves)
    if hasattr(run.method, "training_records"):
        assert len(curves) == run.method.training_records(PROFILE.training_episodes)
    assert isinstance(run.result.fitted, dict)
    peeked = sorted({phase for phase, split in run.draws if split == "eval" and phase != "harness"})
    assert not peeked, f"{name} drew eval-split episodes while it was in phase(s) {peeked}"
    assert ("harness", "eval") in run.draws  # the spy saw the harness draw its eval episodes


def optional_modules() -> dict[str, str]:
    """Module → extra, for the packages of pyproject.toml's optional extras that methods may need."""
    extras = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    modules = {}
    for extra, requirements in extras.items():
        for requirement in requirements:
            package = requirement.split(";")[0].split("[")[0]
            for stop in "<>=!~ ":
                package = package.split(stop)[0]
            modules[package.replace("-", "_").lower()] = extra
    return modules


@pytest.mark.parametrize("name", NAMES)
def test_missing_extra_skips_naming_it(name):
    """With every optional extra's packages hidden, a method that then cannot run is refused by ``check`` with a
    one-line ConfigError naming the extra, and the contract skips it with that reason instead of failing."""
    hidden = optional_modules()
    method = methods.get(name)
    try:
        method.check(SCENARIO)
    except ConfigError:
        pytest.skip(f"{name} is refused even with every extra installed")
    real_find_spec = importlib.util.find_spec

    def find_spec(module, *args, **kwargs):
        return None if module.split(".")[0] in hidden else real_find_spec(module, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(importlib.util, "find_spec", find_spec)
        try:
            method.check(SCENARIO)
        except ConfigError as refusal:
            text = str(refusal)
            assert "\n" not in text, f"{name}'s refusal is not one line: {text!r}"
            assert any(f"lscbench[{extra}]" in text for extra in set(hidden.values())), (
                f"{name}'s refusal names no extra: {text}")
            with pytest.raises(pytest.skip.Exception, match=rf"{name} refused by check: .*lscbench\["):
                play(name)
            return
    # Here the method's check accepts the scenario without any extra: it declares that it needs none.


@pytest.mark.parametrize("name", NAMES)
def test_run_leaves_registered_settings_alone(runs, name):
    """Running a method changes no registered class's configuration, so that what runs next is what it says."""
    run = runs.get(name)
    before, after = run.settings_before, run.settings_after
    changed = {other: after[other] for other in after if after[other] != before.get(other)}
    assert not changed, f"running {name} changed the registered settings of {sorted(changed)}"
    if before[name] != PRISTINE[name]:
        pytest.skip(f"an earlier run in this process had already changed {name}'s settings; whether {name}'s own "
                    "run would, this process cannot tell")


@pytest.mark.parametrize("name", NAMES)
def test_decisions_obey_the_rules(runs, name):
    run = runs.ok(name)
    s, method = SCENARIO, run.method
    for row, done in enumerate(run.played):
        u, W = done.rollout.positions, done.rollout.W
        start, end = run.episodes.uav_start[row], run.episodes.uav_end[row]
        assert u.shape == (s.n_slots + 1, s.n_uavs, 2)
        assert W.shape == (s.n_slots, s.n_antennas, s.n_uavs + s.n_antennas)
        np.testing.assert_allclose(u[0], start, rtol=0, atol=1e-9)
        power = slot_powers(W)
        assert np.all(power <= watts(s.p_max) * (1 + RTOL)), f"slot powers {power} W > P_max {watts(s.p_max)} W"
        steps = np.linalg.norm(np.diff(u, axis=0), axis=-1)
        assert np.all(steps <= s.uav_speed * (1 + RTOL)), f"moves up to {steps.max()} m > v = {s.uav_speed} m"
        own_trajectory = method.oracle
        if done.decisions is not None:
            assert len(done.decisions) == s.n_slots
            for t, decision in enumerate(done.decisions):
                np.testing.assert_array_equal(W[t], decision.W)  # the beams flown are the beams decided
                if decision.next_positions is not None:
                    own_trajectory = True
                    np.testing.assert_allclose(u[t + 1], decision.next_positions, rtol=0, atol=1e-9)
                    continue
                for m in range(s.n_uavs):
                    straight = straight_move(u[t, m], end[m], s.uav_speed)
                    if decision.headings is None or (method.straight_rule and rule_forces_straight(u[t, m], end[m],
                                                                                                   t, s)):
                        expected = straight
                    else:
                        a = decision.headings[m]
                        expected = u[t, m] + s.uav_speed * np.array([np.cos(a), np.sin(a)])
                    if method.safety and not np.allclose(u[t + 1, m], expected, rtol=0, atol=1e-9):
                        # The safety layer replaced the move (methods.md §9): by the straight one, or by a heading.
                        assert (np.allclose(u[t + 1, m], straight, rtol=0, atol=1e-9)
                                or math.isclose(np.linalg.norm(u[t + 1, m] - u[t, m]), s.uav_speed, rel_tol=1e-9))
                        continue
                    np.testing.assert_allclose(u[t + 1, m], expected, rtol=0, atol=1e-9,
                                               err_msg=f"UAV {m}'s move in slot {t} breaks system-model §3")
        if method.safety and min_pair_distance(straight_flights(start, end, s)) >= s.d_min:
            # From straight flights that keep D_min, the layer keeps every pair of UAVs apart to the end.
            assert min_pair_distance(u) >= s.d_min, f"{name} flew UAVs {min_pair_distance(u)} m apart"
        if method.straight_rule or own_trajectory:
            miss = np.linalg.norm(u[-1] - end, axis=-1)
            assert np.all(miss <= MISSION_ATOL), f"u(T) misses u^F by {miss} m"


def min_pair_distance(u: np.ndarray) -> float:
    """The smallest horizontal distance between two UAVs over a path (T+1, M, 2), by loops."""
    return min(float(np.linalg.norm(u[t, i] - u[t, j]))
               for t in range(len(u)) for i in range(u.shape[1]) for j in range(i + 1, u.shape[1]))


def straight_flights(start: np.ndarray, end: np.ndarray, s: Scenario) -> np.ndarray:
    """Every UAV flown straight home for T slots: (T+1, M, 2)."""
    path = [start]
    for _ in range(s.n_slots):
        path.append(np.array([straight_move(path[-1][m], end[m], s.uav_speed) for m in range(s.n_uavs)]))
    return np.stack(path)


@pytest.mark.parametrize("name", NAMES)
def test_records_are_valid(runs, name):
    run = runs.ok(name)
    s, result, T = SCENARIO, run.result, SCENARIO.n_slots
    assert [r["episode"] for r in result.episodes] == list(range(len(run.episodes)))
    for row, (record, done) in enumerate(zip(result.episodes, run.played)):
        assert record["method"] == name and record["run"] == RUN and record["seed"] == SEED
        assert record["scenario_hash"] == s.content_hash()
        assert record["episode_hash"] == run.episodes.hash(row)
        for key in FINITE_FIELDS:
            assert np.isfinite(record[key]), f"{key} = {record[key]}"
        assert isinstance(record["n_collisions"], int) and record["n_collisions"] >= 0
        assert isinstance(record["solver_warnings"], int) and 0 <= record["solver_warnings"] <= T

        slots = [r for r in result.slots if r["episode"] == row]
        assert [r["slot"] for r in slots] == list(range(T + 1))
        assert all(r["episode_hash"] == record["episode_hash"] for r in slots)
        rate = np.array([r["rate"] for r in slots[:T]])
        snr = np.array([r["snr"] for r in slots[:T]])
        power = np.array([r["power"] for r in slots[:T]])
        bound = np.array([r["bound"] for r in slots[:T]])
        assert np.all(np.isfinite(rate) & np.isfinite(snr) & np.isfinite(power) & np.isfinite(bound))
        assert all(math.isnan(slots[T][key]) for key in ("rate", "snr", "power", "bound"))
        np.testing.assert_allclose(record["sum_rate"], rate.sum(), rtol=1e-12)
        np.testing.assert_allclose(record["mean_rate"], rate.sum() / T, rtol=1e-12)
        np.testing.assert_allclose(record["bf_efficiency"], rate.sum() / bound.sum(), rtol=1e-12)
        assert np.all(rate <= bound * (1 + 1e-6) + 1e-9), "a slot's rate exceeds its DPC bound"

        # The slot rows hold what the method did, and the scores follow from it by the spec's formulas.
        u, W, target = done.rollout.positions, done.rollout.W, run.episodes.target[row]
        flown = np.array([[[r[f"u{m}_x"], r[f"u{m}_y"]] for m in range(s.n_uavs)] for r in slots])
        np.testing.assert_array_equal(flown, u)
        np.testing.assert_array_equal([[r["target_x"], r["target_y"], r["target_z"]] for r in slots], target)
        np.testing.assert_allclose(rate, slot_rates(u, W, s), rtol=1e-9)
        np.testing.assert_allclose(snr, slot_snrs(target, W, s), rtol=1e-9)
        np.testing.assert_allclose(power, slot_powers(W), rtol=1e-12)
        mean_snr = slot_snrs(target, W, s).mean()
        np.testing.assert_allclose(record["sensing_snr_db"], 10 * np.log10(mean_snr), rtol=1e-9, atol=1e-9)
        goal = 10 ** (s.snr_min / 10)
        own = {
            "power_ok": bool(np.all(slot_powers(W) <= watts(s.p_max) * (1 + RTOL))),
            "speed_ok": bool(np.all(np.linalg.norm(np.diff(u, axis=0), axis=-1) <= s.uav_speed * (1 + RTOL))),
            "mission_ok": bool(np.all(np.linalg.norm(u[-1] - run.episodes.uav_end[row], axis=-1) <= MISSION_ATOL)),
            "sensing_ok": bool(mean_snr >= goal if s.sensing_constraint == "average"
                               else np.all(slot_snrs(target, W, s) >= goal)),
        }
        assert {flag: record[flag] for flag in FLAGS} == own
        assert record["n_collisions"] == collisions(u, target, s)
        feasible = all(own.values()) and record["n_collisions"] == 0
        assert record["feasible"] is feasible
        assert record["feasible_sum_rate"] == (record["sum_rate"] if feasible else 0.0)


def same(a: Any, b: Any) -> bool:
    """Equality that counts NaN equal to NaN, through dicts and lists."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def untimed(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows]


@pytest.mark.parametrize("name", NAMES)
def test_deterministic(runs, name):
    first, second = runs.ok(name, 0), runs.ok(name, 1)
    for a, b in zip(untimed(first.result.episodes), untimed(second.result.episodes)):
        differ = {k: (a[k], b[k]) for k in a if not same(a[k], b.get(k))}
        assert not differ, f"episode {a['episode']} differs between two runs with one seed: {differ}"
    assert same(untimed(first.result.slots), untimed(second.result.slots))
    assert same(untimed(first.result.curves), untimed(second.result.curves)), "training records differ"
    assert same(first.result.fitted, second.result.fitted), (first.result.fitted, second.result.fitted)
    for a, b in zip(first.played, second.played):
        np.testing.assert_array_equal(a.rollout.positions, b.rollout.positions)
        np.testing.assert_array_equal(a.rollout.W, b.rollout.W)


@pytest.mark.parametrize("name", NAMES)
def test_oracle_status_is_truthful(runs, name):
    run = runs.ok(name)
    method = run.method
    assert isinstance(method, CausalMethod) != isinstance(method, OracleMethod), "exactly one of the two interfaces"
    kind = "an OracleMethod" if isinstance(method, OracleMethod) else "a CausalMethod"
    assert method.oracle is isinstance(method, OracleMethod), f"{name}: oracle = {method.oracle!r}, yet {kind}"
    marked = {record["oracle"] for record in run.result.episodes}
    assert marked == {isinstance(method, OracleMethod)}, f"{name}'s records say oracle = {marked}"


def with_future_changed(episodes: Episodes, after: int) -> Episodes:
    """The same episodes with each target path q(after+1 … T) changed: from q(after) on, the target flies its
    own steps mirrored horizontally (same speed), so every later position moves by metres."""
    target = episodes.target.copy()
    steps = np.diff(episodes.target[:, after:], axis=1) * np.array([-1.0, -1.0, 1.0])
    target[:, after + 1:] = episodes.target[:, after:after + 1] + np.cumsum(steps, axis=1)
    return dataclasses.replace(episodes, target=target)


def assert_ignores_the_future(method: CausalMethod, episodes: Episodes, after: int, row: int = 0,
                              played: Rollout | None = None) -> None:
    """A causal method's beams of slots 0 … ``after`` and moves to u(1 … after+1) in row ``row`` of ``episodes``
    must not change when only the target's path after slot ``after`` does (methods.md §1). ``played``: the
    rollout of the row as the harness played it, if there is one (else it is played here)."""
    s = episodes.scenario
    changed = with_future_changed(episodes, after)
    np.testing.assert_array_equal(changed.target[:, : after + 1], episodes.target[:, : after + 1])
    np.testing.assert_array_equal(changed.uav_start, episodes.uav_start)
    np.testing.assert_array_equal(changed.uav_end, episodes.uav_end)
    shift = np.linalg.norm(changed.target[row, after + 1:] - episodes.target[row, after + 1:], axis=-1)
    assert np.all(shift > 1.0), "the changed future must differ from slot after+1 on"
    rng = lambda: method_rng(SEED, RUN, int(episodes.index[row]))  # noqa: E731  the harness's generator
    a = played if played is not None else evaluate.rollout_causal(method, s, episodes, row, rng())
    b = evaluate.rollout_causal(method, s, changed, row, rng())
    np.testing.assert_allclose(b.W[: after + 1], a.W[: after + 1], rtol=1e-12, atol=1e-15,
                               err_msg=f"beams of slots 0 … {after} depend on the target after slot {after}")
    np.testing.assert_allclose(b.positions[: after + 2], a.positions[: after + 2], rtol=0, atol=1e-12,
                               err_msg=f"u(0 … {after + 1}) depends on the target after slot {after}")


@pytest.mark.parametrize("name", NAMES)
def test_causal_methods_ignore_the_future(runs, name):
    run = runs.ok(name)
    if run.method.oracle:
        pytest.skip(f"{name} is an oracle: it may see the future, and its records say so")
    assert_ignores_the_future(run.method, run.episodes, T_CUT, row=0, played=run.played[0].rollout)


class PeekingMethod(CausalMethod):
    """Not registered: a 'causal' method that reads the target's next position from the harness's frames."""

    name = "contract-peeking"

    def start_episode(self, scenario, mission, rng):
        return PeekingPolicy(scenario)


class PeekingPolicy:
    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario

    def decide(self, state: SlotState) -> Decision:
        s = self.scenario
        frame = sys._getframe(1)
        while not any(isinstance(value, Episodes) for value in frame.f_locals.values()):
            frame = frame.f_back
        episodes = next(value for value in frame.f_locals.values() if isinstance(value, Episodes))
        ahead = channels(episodes.target[0, state.t + 1], s)  # the leak: q(t+1)
        W = np.zeros((s.n_antennas, s.n_uavs + s.n_antennas), dtype=complex)
        W[:, s.n_uavs] = np.sqrt(watts(s.p_max)) * np.conj(ahead) / np.linalg.norm(ahead)
        return Decision(W, None)


def test_causality_check_catches_a_leak():
    episodes = make_episodes(SCENARIO, 1, seed=SEED, split="eval")
    with pytest.raises(AssertionError, match="depend on the target after slot"):
        assert_ignores_the_future(PeekingMethod(), episodes, T_CUT)
