"""The differentiable rollout and the APG learners (methods.md §9)."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from lscbench import Scenario, compare, make_episodes
from lscbench.agents import SCHEMES, Agent, AgentConfig, load, train_agent
from lscbench.agents.apg import training_return
from lscbench.agents.rollout import rollout
from lscbench.encoding import direct_action_dim
from lscbench.env import BatchEnv
from lscbench.harness.evaluate import Unit, run_unit
from lscbench.model.constraints import collided_moves
from lscbench.model.record import episode_record
from lscbench.model.scenario import ConfigError
from lscbench.profiles import PROFILES, Profile

TINY = ["--set", "n_antennas=3", "--set", "n_uavs=3", "--set", "n_slots=8", "--set", "uav_speed=50"]


def small_scenario() -> Scenario:
    """M = 2, T = 20; the speed keeps the boxes reachable."""
    return Scenario.preset("default").replace(n_uavs=2, n_slots=20, uav_speed=20.0)


def _trained_actor(s: Scenario, config: AgentConfig, seed: int = 0) -> Agent:
    """An actor moved off its initialisation, so that headings are neither zero nor all straight."""
    agent = Agent(s, dataclasses.replace(config, gradient_steps=3, batch_episodes=4), seed)
    return train_agent(s, agent.config, make_episodes(s, 4, seed=seed, split="train"), seed)[0]


@pytest.mark.parametrize("straight_rule, observe_mission", [(True, False), (False, True)])
def test_rollout_matches_batch_env_step_for_step(straight_rule, observe_mission):
    s = Scenario.preset("default")
    config = dataclasses.replace(SCHEMES["apg"], straight_rule=straight_rule, observe_mission=observe_mission)
    agent = _trained_actor(s, config)
    episodes = make_episodes(s, 6, seed=3, split="eval")
    with torch.no_grad():
        played = rollout(agent.actor, s, episodes, straight_rule, config.formulation())
    env = BatchEnv(s, episodes, straight_rule, formulation=config.formulation())
    obs, hidden = env.reset(), None
    for t in range(s.n_slots):
        np.testing.assert_array_equal(played.states[:, t].numpy(), obs)
        y, hidden = agent.actor_step(obs, hidden)
        obs, _, _, info = env.step(y)
        np.testing.assert_array_equal(played.straight[:, t].numpy(), info["straight"])
        np.testing.assert_allclose(played.positions[:, t + 1].numpy(), env.positions[:, t + 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(played.rate[:, t].numpy(), info["rate"], rtol=1e-12)
        np.testing.assert_allclose(played.snr[:, t].numpy(), info["snr"], rtol=1e-12)
    flown = collided_moves(played.positions.numpy(), s.uav_altitude, episodes.target, s.d_min)
    np.testing.assert_array_equal(flown, env.collided)
    assert played.straight.any() == straight_rule  # the rule did act where it applies


def test_training_return_is_eq16_where_nothing_collides():
    s = Scenario.preset("default")
    agent = _trained_actor(s, SCHEMES["apg"])
    episodes = make_episodes(s, 8, seed=4, split="eval")
    with torch.no_grad():
        played = rollout(agent.actor, s, episodes, sharpness=1e3)  # a sharp surrogate: ~0 outside D_min
    config = agent.config.reward()
    env_returns = []
    env = BatchEnv(s, episodes, reward=config)
    obs, hidden, total = env.reset(), None, 0.0
    for _ in range(s.n_slots):
        y, hidden = agent.actor_step(obs, hidden)
        obs, r, _, _ = env.step(y)
        total = total + r
    env_returns = total
    clean = ~collided_moves(played.positions.numpy(), s.uav_altitude, episodes.target, s.d_min).any(axis=-1)
    assert clean.any()
    np.testing.assert_allclose(training_return(played, s, config).numpy()[clean], env_returns[clean], rtol=1e-9)


class FixedOutputs(torch.nn.Module):
    """An "actor" whose output is one learnable vector y in every slot (beams, then headings y_u = a_u/π)."""

    def __init__(self, y: torch.Tensor) -> None:
        super().__init__()
        self.y = torch.nn.Parameter(y)

    def forward(self, x: torch.Tensor, h=None):
        return self.y.expand(x.shape[0], 1, -1).float(), h


def test_the_collision_term_pushes_apart_two_uavs_closer_than_d_min():
    """Two UAVs 12 m apart that fly towards each other meet at the next slot. The gradient of the training
    return's collision term, −δ1 Σ_t c̃(t), through the rollout (headings → positions → surrogate) turns them
    apart: a small ascent step on it raises the term (less charge) and widens their closest approach."""
    s = Scenario.preset("default").replace(n_uavs=2, n_slots=8, n_antennas=3,
                                           uav_start_box=((-101.0, -99.0), (90.0, 110.0)),
                                           uav_end_box=((-61.0, -59.0), (90.0, 110.0)))
    episodes = make_episodes(s, 1, seed=0, split="train")
    far_target = np.array([1e4, 1e4, s.uav_altitude])  # the target stays out of the way
    episodes = dataclasses.replace(episodes, uav_start=np.array([[[-100.0, 94.0], [-100.0, 106.0]]]),
                                   uav_end=np.array([[[-60.0, 94.0], [-60.0, 106.0]]]),
                                   target=np.broadcast_to(far_target, episodes.target.shape).copy())
    config = SCHEMES["apg"]
    n_beam = direct_action_dim(s) - s.n_uavs  # the beam entries of the direct action layout, then the M headings
    y = torch.zeros(n_beam + 2, dtype=torch.float32)
    y[:n_beam] = 0.1
    y[n_beam:] = torch.tensor([0.45, -0.45])  # headings ±81°: the two turn towards each other
    actor = FixedOutputs(y)

    def collision_term():
        """apg's training return less the same return with no collision charge, and the closest approach."""
        played = rollout(actor, s, episodes, sharpness=config.collision_sharpness)
        uncharged = dataclasses.replace(played, collision_surrogate=torch.zeros_like(played.collision_surrogate))
        term = training_return(played, s, config.reward()) - training_return(uncharged, s, config.reward())
        gap = torch.linalg.vector_norm(played.positions[0, :, 0] - played.positions[0, :, 1], dim=-1)
        return term.sum(), gap.min().item()

    term, closest = collision_term()
    assert closest < s.d_min
    term.backward()
    heading_grad = actor.y.grad[n_beam:]
    assert heading_grad[0] < 0 < heading_grad[1]  # ascent turns UAV 0 (the lower) down and UAV 1 up
    with torch.no_grad():
        actor.y += 0.05 * actor.y.grad / actor.y.grad.norm()
    after, widened = collision_term()
    assert after.item() > term.item() and widened > closest


def test_gradients_reach_every_actor_parameter_and_none_is_nan():
    s = small_scenario()
    agent = Agent(s, SCHEMES["apg"], 0)
    played = rollout(agent.actor, s, make_episodes(s, 4, seed=0, split="train"))
    (-training_return(played, s, agent.config.reward()).mean()).backward()
    for name, p in agent.actor.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().max() > 0, name  # in the graph is not enough: the return must depend on it


def test_apg_beats_random_fivefold_on_a_small_scenario():
    s = small_scenario()
    profile = Profile("sanity", training_episodes=45, runs=1, fit_episodes=1)  # 60 steps: 30x random here
    learned = run_unit(Unit("apg", 0, s, 8, 0, profile))
    baseline = run_unit(Unit("random", 0, s, 8, 0, profile))
    assert not learned.errors and not baseline.errors
    learned_rate = np.mean([r["sum_rate"] for r in learned.episodes])
    assert learned_rate >= 5 * np.mean([r["sum_rate"] for r in baseline.episodes])
    assert all(r["mission_ok"] for r in learned.episodes)
    assert len(learned.curves) == SCHEMES["apg"].for_train_episodes(45).gradient_steps == 60
    first, last = (np.mean([c["sum_rate"] for c in part]) for part in (learned.curves[:20], learned.curves[-20:]))
    assert last > first


def test_apg_training_curves_are_deterministic_across_jobs(tmp_path):
    frames = []
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        args = ["--methods", "apg", "--profile", "smoke", "--runs", "2", "--episodes", "1", "--jobs", str(jobs),
                "--out", str(out), "--save-agents", *TINY]
        assert compare.main(args) == 0
        frames.append(pd.read_parquet(out / "curves.parquet"))
    pd.testing.assert_frame_equal(*(f.drop(columns="train_wall_s") for f in frames))  # less the wall-clock seconds
    curves = frames[0]
    assert sorted(curves["run"].unique()) == [0, 1]
    by_run = [curves[curves["run"] == run]["sum_rate"].to_numpy() for run in (0, 1)]
    assert len(by_run[0]) == len(by_run[1]) and not np.array_equal(by_run[0], by_run[1])  # seeds differ
    assert len(list((tmp_path / "jobs1").rglob("weights.pt"))) == 2


def test_the_batch_record_is_the_harness_record_averaged():
    s = small_scenario()
    agent = Agent(s, dataclasses.replace(SCHEMES["apg"], gradient_steps=1, batch_episodes=3), 5)
    episodes = make_episodes(s, 5, seed=5, split="train")
    _, records = train_agent(s, agent.config, episodes, 5)
    rows = np.sort(np.random.default_rng(np.random.SeedSequence(5, spawn_key=(3,)).spawn(2)[1])
                   .integers(0, 5, size=3))
    fresh = Agent(s, agent.config, 5)
    with torch.no_grad():
        played = rollout(fresh.actor, s, episodes.select(rows))
    singles = [episode_record(s, played.positions[i].numpy(), played.W[i].numpy(), episodes.target[rows[i]],
                              episodes.uav_end[rows[i]])[0] for i in range(3)]
    assert records[0]["sum_rate"] == pytest.approx(np.mean([r["sum_rate"] for r in singles]), rel=1e-12)
    assert records[0]["feasible_share"] == np.mean([r["feasible"] for r in singles])
    assert records[0]["n_collisions"] == sum(r["n_collisions"] for r in singles)


def test_a_saved_apg_policy_loads_and_acts_identically(tmp_path):
    s = small_scenario()
    agent = _trained_actor(s, SCHEMES["apg"], seed=2)
    agent.save(tmp_path / "a", "apg")
    restored = load(tmp_path / "a")
    assert restored.config == agent.config and restored.critic is None
    for key, tensor in agent.actor.state_dict().items():
        torch.testing.assert_close(restored.actor.state_dict()[key], tensor, rtol=0, atol=0)
    episodes = make_episodes(s, 3, seed=3, split="eval")
    with torch.no_grad():
        a, b = (rollout(x.actor, s, episodes) for x in (agent, restored))
    torch.testing.assert_close(a.W, b.W, rtol=0, atol=0)
    torch.testing.assert_close(a.positions, b.positions, rtol=0, atol=0)


def test_apg_steps_scale_down_with_the_profile_and_no_other_learner_changes():
    apg, hybrid = SCHEMES["apg"], SCHEMES["apg-hybrid"]
    assert [apg.for_train_episodes(PROFILES[p].training_episodes).gradient_steps for p in PROFILES] == [27, 400, 400]
    assert hybrid.for_train_episodes(20).gradient_steps == 10 and apg.for_train_episodes(1).gradient_steps == 2
    assert dataclasses.replace(apg, gradient_steps=1).for_train_episodes(1).gradient_steps == 1
    assert SCHEMES["deeplsc"].for_train_episodes(20) == SCHEMES["deeplsc"]
    assert apg.for_train_episodes(20) == dataclasses.replace(apg, gradient_steps=27)  # nothing else changes
    learned = run_unit(Unit("apg", 0, small_scenario(), 1, 0, PROFILES["smoke"]))
    assert len(learned.curves) == 27 and {c["batch_episodes"] for c in learned.curves} == {apg.batch_episodes}


def test_apg_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="^gradient_steps: must be an integer >= 1"):
        AgentConfig(algorithm="apg", gradient_steps=0)
    with pytest.raises(ConfigError, match="^beams: must be one of actor, engine"):
        AgentConfig(algorithm="apg", beams="zf")
    with pytest.raises(ConfigError, match="^beams: must be actor unless algorithm is apg"):
        AgentConfig(beams="engine")
    with pytest.raises(ConfigError, match="^collision_sharpness: must be a number in"):
        AgentConfig(algorithm="apg", collision_sharpness=0.0)
    with pytest.raises(ConfigError, match=r"^snr_margin_db: must be in \[0, 20\]"):
        AgentConfig(algorithm="apg", snr_margin_db=-1.0)


def test_apg_hybrid_meets_its_design_requirement_on_the_flights_it_learned(monkeypatch):
    from lscbench import methods
    from lscbench.agents.rollout import rollout as play
    from lscbench.methods.base import FitContext
    from lscbench.model.channel import channel_vector, uav_channels
    from solvers.engine import solve_slots

    s = Scenario.preset("default").replace(n_antennas=3, n_uavs=3, n_slots=8, uav_speed=50.0)
    monkeypatch.setitem(SCHEMES, "apg-hybrid", dataclasses.replace(SCHEMES["apg-hybrid"], gradient_steps=3,
                                                                   batch_episodes=2))
    hybrid = methods.get("apg-hybrid")
    records = hybrid.fit(s, FitContext(run=0, training_seed=0, training_episodes=4, fit_episodes=3))
    assert len(records) == hybrid.training_records(4) == 1  # 3 steps at quick's 300 train episodes, 1 at 4
    assert hybrid.fitted_parameters()["fit_episodes"] == 3
    design = hybrid.config().design(s)
    assert design.snr_min == s.snr_min + SCHEMES["apg-hybrid"].snr_margin_db
    episodes = make_episodes(s, 3, seed=0, split="train")
    with torch.no_grad():
        flown = play(hybrid.agent.actor, s, episodes).positions.numpy()
    Hc, hs = uav_channels(flown[:, :-1], s), channel_vector(episodes.target[:, :-1], s)
    beams = solve_slots(Hc.reshape(-1, 3, 3), hs.reshape(-1, 3), design, lam=hybrid.lam)
    average = beams.snr.reshape(3, s.n_slots).mean(axis=-1)
    assert np.all(average >= design.snr_min_lin * (1 - 1e-9))
