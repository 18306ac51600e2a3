import numpy as np
import pytest

from lscbench import ConfigError, Scenario, make_episodes
from lscbench.model.channel import uav_xyz
from lscbench.model.constraints import pairwise_uav_distances


def test_same_seed_same_arrays():
    s = Scenario.preset("default")
    a, b = make_episodes(s, 5, seed=7), make_episodes(s, 5, seed=7)
    for name in ("uav_start", "uav_end", "target"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert [a.hash(i) for i in range(5)] == [b.hash(i) for i in range(5)]
    assert make_episodes(s, 1, seed=8).hash(0) != a.hash(0)


def test_episode_can_be_drawn_alone():
    s = Scenario.preset("default")
    batch, alone = make_episodes(s, 6, seed=2), make_episodes(s, 1, seed=2, first=4)
    np.testing.assert_array_equal(batch.target[4], alone.target[0])
    assert batch.hash(4) == alone.hash(0)


def test_shapes():
    s = Scenario.preset("default").replace(n_uavs=3, n_slots=35)
    ep = make_episodes(s, 4)
    assert ep.uav_start.shape == (4, 3, 2) and ep.uav_end.shape == (4, 3, 2) and ep.target.shape == (4, 36, 3)
    np.testing.assert_array_equal(ep.target[:, 0], np.broadcast_to(s.target_start, (4, 3)))


def test_train_and_eval_share_no_episode():
    s = Scenario.preset("default")
    train, evals = make_episodes(s, 300, split="train"), make_episodes(s, 300, split="eval")
    assert not {train.hash(i) for i in range(300)} & {evals.hash(i) for i in range(300)}
    assert len({evals.hash(i) for i in range(300)}) == 300


def test_target_path_does_not_depend_on_m():
    base = Scenario.preset("default")
    paths = [make_episodes(base.replace(n_uavs=m), 8, seed=4).target for m in (1, 2, 5, 8)]
    for p in paths[1:]:
        np.testing.assert_array_equal(p, paths[0])


def test_longer_episode_extends_shorter_target_path():
    base = Scenario.preset("default")
    short = make_episodes(base.replace(n_slots=40), 3).target
    long = make_episodes(base.replace(n_slots=70), 3).target
    np.testing.assert_array_equal(long[:, :41], short)


@pytest.mark.parametrize("d_min", [10.0, 15.0])
def test_separation_rules(d_min):
    # A target start inside the start box at UAV altitude makes the target rule bite.
    s = Scenario.preset("default").replace(n_uavs=8, d_min=d_min, target_start=(-115.0, 105.0, 80.0))
    ep = make_episodes(s, 100, seed=9)
    iu = np.triu_indices(s.n_uavs, k=1)
    for points in (ep.uav_start, ep.uav_end):
        assert np.all(pairwise_uav_distances(points, s.uav_altitude)[:, iu[0], iu[1]] >= d_min)
    to_target = np.linalg.norm(uav_xyz(ep.uav_start, s.uav_altitude) - ep.target[:, :1], axis=-1)
    assert np.all(to_target >= d_min)
    (x0, x1), (y0, y1) = s.uav_start_box
    assert np.all((ep.uav_start[..., 0] >= x0) & (ep.uav_start[..., 0] <= x1))
    assert np.all((ep.uav_start[..., 1] >= y0) & (ep.uav_start[..., 1] <= y1))
    (x0, x1), (y0, y1) = s.uav_end_box
    assert np.all((ep.uav_end[..., 0] >= x0) & (ep.uav_end[..., 0] <= x1))
    assert np.all((ep.uav_end[..., 1] >= y0) & (ep.uav_end[..., 1] <= y1))


def test_impossible_separation_is_a_config_error():
    s = Scenario.preset("default").replace(n_uavs=8, d_min=200.0)
    with pytest.raises(ConfigError, match="d_min"):
        make_episodes(s, 1)
