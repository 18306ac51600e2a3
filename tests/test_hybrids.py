"""The hybrid model-free learners (methods.md §9): an SB3 learner's headings, optimised beams."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from lscbench import methods, make_episodes  # noqa: E402
from lscbench.cli import scenario_with_overrides  # noqa: E402
from lscbench.harness.evaluate import method_rng, rollout_causal  # noqa: E402
from lscbench.methods.base import FitContext  # noqa: E402
from lscbench.methods.model_based import zf_share_beams  # noqa: E402
from lscbench.methods.sb3 import HYBRID_SNR_MARGIN_DB  # noqa: E402
from lscbench.model.channel import channel_vector, uav_channels  # noqa: E402
from lscbench.vec_env import BatchVecEnv  # noqa: E402
from solvers.engine import solve_slots  # noqa: E402
from solvers.sca import polish  # noqa: E402

from conftest import SMALL_SMOKE  # noqa: E402

TINY = [*SMALL_SMOKE[:-2], "n_slots=8", "uav_speed=50"]


@pytest.mark.parametrize("name", ["ppo-hybrid", "td3-hybrid"])
def test_a_hybrid_plays_the_engine_beams_of_the_positions_it_flew(name):
    s = scenario_with_overrides("default", TINY)
    method = methods.get(name)
    method.fit(s, FitContext(run=0, training_seed=0, training_episodes=4, fit_episodes=2))
    episodes = make_episodes(s, 1, seed=0, split="eval")
    done = rollout_causal(method, s, episodes, 0, method_rng(0, 0, 0))
    design = s.replace(snr_min=s.snr_min + HYBRID_SNR_MARGIN_DB)
    Hc = uav_channels(done.positions[:-1], s)  # the channels of the flown positions, slot by slot
    hs = channel_vector(episodes.target[0, :-1], s)
    engine = solve_slots(Hc, hs, design, lam=method.lam)
    np.testing.assert_allclose(done.W, polish(Hc, hs, engine.W, design).W, rtol=1e-9, atol=1e-12)
    assert not np.allclose(done.positions[1:], done.positions[:-1])  # it flew


def test_the_vectorised_env_flies_the_learner_s_headings_under_the_beamformer_s_beams():
    s = scenario_with_overrides("default", TINY)
    beams = lambda Hc, hs: zf_share_beams(Hc, hs, s, 0.3)  # noqa: E731
    # Without the straight-flight rule every move flies the learner's heading as it chose it.
    venv = BatchVecEnv(s, make_episodes(s, 3, seed=0, split="train"), 3, straight_rule=False, beamformer=beams)
    assert venv.action_space.shape == (s.n_uavs,)
    venv.reset()
    rng = np.random.default_rng(0)
    for t in range(s.n_slots - 1):  # the last step starts the next batch
        core = venv.core
        Hc, hs, u = core.current_state()
        action = rng.uniform(-1, 1, (3, s.n_uavs))
        venv.step(action)
        np.testing.assert_array_equal(core.W[:, t], beams(Hc, hs))
        np.testing.assert_allclose(core.positions[:, t + 1] - u, s.uav_speed * np.stack(
            [np.cos(np.pi * action), np.sin(np.pi * action)], axis=-1), rtol=1e-12, atol=1e-9)
