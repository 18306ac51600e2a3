import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from lscbench import Scenario, make_episodes
from lscbench.model.mobility import gauss_markov_angles, move_uavs, must_fly_straight, slots_needed, wrap_angle


def test_gauss_markov_memoryless_angles_are_iid_with_std_sigma():
    rng = np.random.default_rng(5)
    mean, std = 0.3, 0.2
    angles = gauss_markov_angles(1.0, 0.0, mean, std, rng.standard_normal((4000, 30)))[:, 1:]
    assert abs(np.mean(angles) - mean) < 0.003
    assert abs(np.std(angles) - std) < 0.003
    lag1 = np.corrcoef(angles[:, :-1].ravel(), angles[:, 1:].ravel())[0, 1]
    assert abs(lag1) < 0.01


def test_gauss_markov_full_memory_keeps_direction():
    s = Scenario.preset("default").replace(gm_memory_azimuth=1.0, gm_memory_elevation=1.0)
    steps = np.diff(make_episodes(s, 20, seed=3).target, axis=1)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[:, :1], steps.shape), atol=1e-9)
    az, el = np.deg2rad(s.target_azimuth0), np.deg2rad(s.target_elevation0)
    expected = s.target_speed * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    np.testing.assert_allclose(steps[0, 0], expected, atol=1e-12)


def test_gauss_markov_long_run_mean_and_std():
    rng = np.random.default_rng(6)
    memory, mean, std = 0.9, np.deg2rad(10.0), np.deg2rad(10.0)
    angles = gauss_markov_angles(np.deg2rad(30.0), memory, mean, std, rng.standard_normal((4000, 120)))
    late = angles[:, 80:]  # 0.9**80 ≈ 2e-4: the start is forgotten
    assert abs(np.mean(late) - mean) < np.deg2rad(0.2)
    # The innovation √(1−μ²) σ makes σ the stationary standard deviation.
    assert abs(np.std(late) - std) < np.deg2rad(0.2)


def test_target_speed_is_constant():
    s = Scenario.preset("default")
    steps = np.linalg.norm(np.diff(make_episodes(s, 10, seed=1).target, axis=1), axis=-1)
    np.testing.assert_allclose(steps, s.target_speed, rtol=1e-12)


@st.composite
def scenarios_and_headings(draw):
    m = draw(st.integers(1, 5))
    T = draw(st.integers(2, 30))
    v = draw(st.floats(1.0, 20.0))
    # Square boxes on a diagonal: the farthest pair is √2 (gap + width) apart, kept within T·v.
    side = T * v / np.sqrt(2) * (1 - 1e-9)
    width = draw(st.floats(0.0, 0.5)) * side
    gap = draw(st.floats(0.0, 1.0)) * (side - width)
    start_box = ((0.0, width), (0.0, width))
    end_box = ((gap, gap + width), (gap, gap + width))
    s = Scenario.preset("default").replace(
        n_uavs=m, n_slots=T, uav_speed=v, uav_start_box=start_box, uav_end_box=end_box, d_min=0.0
    )
    kind = draw(st.sampled_from(["away", "random", "circling"]))
    seed = draw(st.integers(0, 2**16))
    return s, kind, seed


def run_constrained(s, start, end, kind, rng):
    u = start.copy()
    for t in range(s.n_slots):
        if kind == "away":
            offset = u - end
            heading = np.arctan2(offset[:, 1], offset[:, 0])
        elif kind == "random":
            heading = rng.uniform(-np.pi, np.pi, s.n_uavs)
        else:
            heading = np.full(s.n_uavs, 0.7 * t)
        straight = must_fly_straight(u, end, t, s.n_slots, s.uav_speed)
        u, _ = move_uavs(u, end, heading, straight, s.uav_speed)
        assert np.all(slots_needed(u, end, s.uav_speed) <= s.n_slots - t - 1)
    return u


@given(scenarios_and_headings())
def test_constrained_rule_always_completes_the_mission(case):
    s, kind, seed = case
    ep = make_episodes(s, 3, seed=seed)
    rng = np.random.default_rng(seed)
    for i in range(len(ep)):
        final = run_constrained(s, ep.uav_start[i], ep.uav_end[i], kind, rng)
        np.testing.assert_array_equal(final, ep.uav_end[i])


def test_constrained_rule_at_the_exact_limit():
    """A start exactly T·v from its end must fly straight from slot 0 and arrive exactly."""
    s = Scenario.preset("default").replace(
        n_uavs=1, n_slots=5, uav_speed=10.0, uav_start_box=((0.0, 0.0), (0.0, 0.0)),
        uav_end_box=((30.0, 30.0), (40.0, 40.0)), d_min=0.0,
    )
    ep = make_episodes(s, 1)
    assert slots_needed(ep.uav_start[0], ep.uav_end[0], 10.0)[0] == 5
    final = run_constrained(s, ep.uav_start[0], ep.uav_end[0], "away", np.random.default_rng(0))
    np.testing.assert_array_equal(final, ep.uav_end[0])


def test_wrap_angle_range():
    a = np.linspace(-20, 20, 1001)
    w = wrap_angle(a)
    assert np.all((w > -np.pi) & (w <= np.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
