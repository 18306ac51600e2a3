"""Budgets counted the same way for every learner (methods.md §9): what a learner records of its training is what it
did, and ``--simulated-episodes`` reaches every learner."""

import importlib.util
import math
from collections import Counter

import numpy as np
import pytest
import torch
from torch.optim.optimizer import register_optimizer_step_post_hook

import lscbench
from lscbench import methods
from lscbench.cli import parse_overrides, scenario_with_overrides
from lscbench.env import BatchEnv
from lscbench.methods import learning
from lscbench.methods.base import FitContext

from conftest import SMALL_SMOKE

SB3 = importlib.util.find_spec("stable_baselines3") is not None
TINY = [*SMALL_SMOKE[:-2], "n_slots=8", "uav_speed=50"]  # trains in seconds


def counted_fit(name: str, simulated: int, monkeypatch) -> tuple[dict, int, int, int]:
    """Fit ``name`` on the tiny scenario at ``simulated`` episodes, counting what it did independently of its own
    bookkeeping: (what it recorded, env resets, episodes rolled out through the torch model, the optimiser steps of
    its most-stepped optimiser)."""
    monkeypatch.setattr(learning.ValCurve, "__call__", lambda self, agent, finished: None)  # val scoring resets too
    resets, rolled, steps = [0], [0], Counter()
    reset = BatchEnv.reset

    def counting_reset(env):
        resets[0] += 1
        return reset(env)

    monkeypatch.setattr(BatchEnv, "reset", counting_reset)
    from lscbench.agents import apg

    rollout = apg.rollout

    def counting_rollout(actor, scenario, episodes, *args):
        rolled[0] += len(episodes)
        return rollout(actor, scenario, episodes, *args)

    monkeypatch.setattr(apg, "rollout", counting_rollout)
    hook = register_optimizer_step_post_hook(lambda opt, args, kwargs: steps.update([id(opt)]))
    try:
        method = methods.get(name)
        records = method.fit(scenario_with_overrides("default", TINY),
                             FitContext(run=0, training_seed=0, training_episodes=4, simulated_episodes=simulated))
    finally:
        hook.remove()
    used = method.training_used()
    assert len(records) == method.training_records(4, simulated)
    return used, resets[0], rolled[0], max(steps.values(), default=0)


@pytest.mark.parametrize("name", ["deeplsc", "ac2", "apg"])
def test_the_core_records_the_episodes_it_played_and_the_steps_it_took(name, monkeypatch):
    used, resets, rolled, steps = counted_fit(name, 10, monkeypatch)
    batch = methods.get(name).config().batch_episodes
    expected = math.ceil(10 / batch) * batch if name == "apg" else 10  # APG rolls out whole batches
    assert used["simulated_episodes"] == expected == (rolled if name == "apg" else resets)
    assert used["gradient_steps"] == steps and used["train_episodes"] == 4


@pytest.mark.skipif(not SB3, reason="needs the extra rl (stable-baselines3)")
@pytest.mark.parametrize("most_batches", [None, 26])  # 26 batches of 130: 5 episodes at once
@pytest.mark.parametrize("name, simulated", [("sb3-ppo", 10), ("sb3-td3", 130)])  # TD3 learns after 1000 slots
def test_sb3_learners_record_the_episodes_they_played_and_the_steps_they_took(name, simulated, most_batches,
                                                                             monkeypatch):
    from lscbench.methods import sb3

    if most_batches is not None:
        monkeypatch.setattr(sb3, "MAX_BATCHES", most_batches if name == "sb3-td3" else 2)
    at_once = sb3.parallel_episodes(simulated, 1)
    assert at_once == (1 if most_batches is None else 5)
    used, resets, _, steps = counted_fit(name, simulated, monkeypatch)
    # The vectorised env resets its BatchEnv before the first batch and again after each one, the last included.
    assert used["simulated_episodes"] == simulated == (resets - 1) * at_once
    assert used["gradient_steps"] == steps > 0 and used["train_episodes"] == 4


def test_simulated_episodes_reach_every_learner():
    learners = [name for name in methods.names() if methods.get(name).learning and not name.endswith("-safe")
                and name != "deeplsc-tuned" and (SB3 or not name.startswith("sb3-"))]
    results = lscbench.run(learners, overrides=parse_overrides(TINY), profile="smoke", episodes=1, jobs=2,
                           simulated_episodes=5, progress=False)
    assert results.errors == []
    rows = results.episodes.set_index("method")
    for name in learners:
        apg = name.startswith("apg")
        batch = methods.get(name).config().batch_episodes if apg else 1  # APG rolls out whole batches
        assert rows.loc[name, "simulated_episodes"] == math.ceil(5 / batch) * batch, name
        assert rows.loc[name, "train_episodes"] == (20 if apg else 5), name  # APG draws from all 20 of smoke
    assert results.meta["simulated_episodes"] == 5
    assert np.isfinite(results.summary["simulated_episodes"]).sum() == len(learners)
