"""One physics on two backends: every model function gives the same numbers on numpy and torch (float64), torch
differentiates them correctly, and a batched call equals per-item calls."""

import numpy as np
import pytest
import torch

from lscbench import Scenario
from lscbench.encoding import decode_action, direct_action_dim, encode_state, state_scale
from lscbench.model import channel, constraints, mobility, reward, signal

S = Scenario(n_antennas=4, n_uavs=3)
B = (2, 3)  # batch axes
N, M, T = S.n_antennas, S.n_uavs, 5  # T: slots of the random per-slot arrays


def _cplx(rng, shape, scale=1.0):
    return scale * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))


def _positions(rng, shape):
    return rng.uniform(-150.0, 150.0, shape + (2,))


def _target(rng, shape):
    xyz = rng.uniform(-150.0, 150.0, shape + (3,))
    xyz[..., 2] = rng.uniform(40.0, 120.0, shape)
    return xyz


def _cases(rng):
    """(name, function, numpy arguments) for every model function; arrays are float64 or complex128."""
    W = _cplx(rng, B + (N, M + N), 1.0)
    Hc = _cplx(rng, B + (N, M), 1e-4)
    hs = _cplx(rng, B + (N,), 1e-4)
    u, u_end = _positions(rng, B + (M,)), _positions(rng, B + (M,))
    path = _positions(rng, B + (T + 1, M))
    target = _target(rng, B + (T + 1,))
    snr = rng.uniform(0.2, 3.0, B + (T,))
    rate = rng.uniform(0.0, 20.0, B + (T,))
    collided = rng.random(B + (T,)) < 0.3
    heading = rng.uniform(-7.0, 7.0, B + (M,))
    straight = rng.random(B + (M,)) < 0.5
    near = u_end + rng.uniform(-6.0, 6.0, u_end.shape)  # some within v of their destination
    config = reward.RewardConfig()
    return [
        ("distance_to_gbs", lambda x: channel.distance_to_gbs(x, S.gbs_xy), (target,)),
        ("path_gain", lambda d: channel.path_gain(d, S), (rng.uniform(10.0, 300.0, B),)),
        ("steering_vector", lambda c: channel.steering_vector(c, N, S.antenna_spacing), (rng.uniform(-1, 1, B),)),
        ("channel_vector", lambda x: channel.channel_vector(x, S), (target,)),
        ("uav_xyz", lambda p: channel.uav_xyz(p, S.uav_altitude), (u,)),
        ("uav_channels", lambda p: channel.uav_channels(p, S), (u,)),
        ("total_power", signal.total_power, (W,)),
        ("scale_to_power", lambda a: signal.scale_to_power(a, S.p_max_w), (W,)),
        ("received_gains", signal.received_gains, (Hc, W)),
        ("sinr", lambda h, w: signal.sinr(h, w, S.noise_uav_w), (Hc, W)),
        ("sum_rate", lambda h, w: signal.sum_rate(h, w, S.noise_uav_w), (Hc, W)),
        ("sensing_snr", lambda h, w: signal.sensing_snr(h, w, S.noise_gbs_w, S.sensing_gain_lin), (hs, W)),
        ("max_sensing_snr", lambda h: signal.max_sensing_snr(h, S.p_max_w, S.noise_gbs_w, S.sensing_gain_lin),
         (hs,)),
        ("heading_step", lambda p, a: mobility.heading_step(p, a, S.uav_speed), (u, heading)),
        ("straight_step", lambda p, e: mobility.straight_step(p, e, S.uav_speed), (near, u_end)),
        ("straight_flight_path", lambda p, e: mobility.straight_flight_path(p, e, T, 40.0), (u, u_end)),
        ("straight_heading", mobility.straight_heading, (u, u_end)),
        ("slots_needed", lambda p, e: mobility.slots_needed(p, e, S.uav_speed), (u, u_end)),
        ("must_fly_straight", lambda p, e: mobility.must_fly_straight(p, e, 2, 40, S.uav_speed), (u, u_end)),
        ("move_uavs", lambda p, e, a, f: mobility.move_uavs(p, e, a, f, S.uav_speed), (near, u_end, heading, straight)),
        ("wrap_angle", mobility.wrap_angle, (heading,)),
        ("gauss_markov_angles", lambda n: mobility.gauss_markov_angles(0.5, 0.9, 0.2, 0.17, n),
         (rng.standard_normal(B + (T - 1,)),)),
        ("target_path", lambda a, e: mobility.target_path(S.target_start, 10.0, a, e),
         (rng.uniform(-3, 3, B + (T,)), rng.uniform(-1, 1, B + (T,)))),
        ("pairwise_uav_distances", lambda p: constraints.pairwise_uav_distances(p, S.uav_altitude), (u,)),
        ("target_distances", lambda p, q: constraints.target_distances(p, S.uav_altitude, q), (u, target[..., 0, :])),
        ("collision_violations", lambda p, q: constraints.collision_violations(p, S.uav_altitude, q, 60.0),
         (path, target)),
        ("collision_surrogate", lambda p, q: constraints.collision_surrogate(p, S.uav_altitude, q, 60.0),
         (path, target)),
        ("collided_moves", lambda p, q: constraints.collided_moves(p, S.uav_altitude, q, 60.0), (path, target)),
        ("mission_met", constraints.mission_met, (path, path[..., -1, :, :])),
        ("speed_met", lambda p: constraints.speed_met(p, 200.0), (path,)),
        ("power_met", lambda w: constraints.power_met(w, 30.0), (_cplx(rng, B + (T, N, M + N)),)),
        ("sensing_met", lambda x: constraints.sensing_met(x, 1.2, "average"), (snr,)),
        ("sensing_met per slot", lambda x: constraints.sensing_met(x, 0.5, "per_slot"), (snr,)),
        ("sensing_shortfall", lambda x: reward.sensing_shortfall(x, S, "linear"), (snr,)),
        ("sensing_shortfall dB", lambda x: reward.sensing_shortfall(x, S, "db"), (snr,)),
        ("immediate_rewards", lambda r, c: reward.immediate_rewards(r, c, config), (rate, collided)),
        ("episode_rewards", lambda r, c, x: reward.episode_rewards(r, c, x, S, config), (rate, collided, snr)),
        ("encode_state", lambda h, g, p, e: encode_state(h, g, p, S, state_scale(S), (e, 2)), (Hc, hs, u, u_end)),
        ("decode_action", lambda y: decode_action(y, S), (rng.uniform(-1, 1, B + (direct_action_dim(S),)),)),
    ]


CASE_NAMES = [name for name, _, _ in _cases(np.random.default_rng(0))]


def _as_tuple(out):
    return out if isinstance(out, tuple) else (out,)


def _case(name):
    return next(case for case in _cases(np.random.default_rng(7)) if case[0] == name)


def _assert_close(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype.kind == b.dtype.kind
    if a.dtype.kind in "biu":
        np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(np.max(np.abs(a)), 1e-300))


@pytest.mark.parametrize("name", CASE_NAMES)
def test_numpy_and_torch_agree_to_1e12(name):
    _, fn, args = _case(name)
    on_numpy = _as_tuple(fn(*args))
    on_torch = _as_tuple(fn(*(torch.as_tensor(a) for a in args)))
    for x, y in zip(on_numpy, on_torch, strict=True):
        assert isinstance(x, (np.ndarray, np.generic)) and isinstance(y, torch.Tensor)
        _assert_close(x, y.numpy())


@pytest.mark.parametrize("name", CASE_NAMES)
def test_a_batched_call_equals_per_item_calls(name):
    _, fn, args = _case(name)
    batched = _as_tuple(fn(*args))
    for index in np.ndindex(B):
        single = _as_tuple(fn(*(a[index] for a in args)))
        for x, y in zip(batched, single, strict=True):
            _assert_close(x[index], y)


def _real_w(rng, n_batch=2):
    return torch.tensor(rng.standard_normal((2, n_batch, N, M + N)), requires_grad=True)


def test_gradcheck_sum_rate_through_beams_and_positions(rng):
    u = torch.tensor(_positions(rng, (2, M)), requires_grad=True)
    parts = _real_w(rng)

    def rate(u, parts):
        W = torch.complex(parts[0], parts[1]) * 0.1
        return signal.sum_rate(channel.uav_channels(u, S), W, S.noise_uav_w)

    assert torch.autograd.gradcheck(rate, (u, parts))


def test_gradcheck_sensing_snr_through_beams(rng):
    hs = torch.as_tensor(channel.channel_vector(_target(rng, (2,)), S))
    parts = _real_w(rng)
    assert torch.autograd.gradcheck(
        lambda p: signal.sensing_snr(hs, torch.complex(p[0], p[1]), S.noise_gbs_w, S.sensing_gain_lin), (parts,))


@pytest.mark.parametrize("units", ["linear", "db"])
def test_gradcheck_reward_through_rates_and_snrs(rng, units):
    config = reward.RewardConfig(penalty_units=units)
    rate = torch.tensor(rng.uniform(0, 20, (3, T)), requires_grad=True)
    snr = torch.tensor(rng.uniform(0.2, 1.2, (3, T)), requires_grad=True)  # short of Γ_min: the penalty is active
    collided = torch.as_tensor(rng.random((3, T)) < 0.3)
    assert torch.autograd.gradcheck(lambda r, x: reward.episode_rewards(r, collided, x, S, config), (rate, snr))


def test_gradcheck_collision_surrogate_and_moves(rng):
    path = torch.tensor(_positions(rng, (2, T + 1, M)) * 0.2, requires_grad=True)
    target = torch.as_tensor(_target(rng, (2, T + 1)))
    assert torch.autograd.gradcheck(
        lambda p: constraints.collision_surrogate(p, S.uav_altitude, target, 60.0), (path,))
    heading = torch.tensor(rng.uniform(-3, 3, (2, M)), requires_grad=True)
    u, u_end = torch.as_tensor(_positions(rng, (2, M))), torch.as_tensor(_positions(rng, (2, M)))
    straight = torch.tensor([[True, False, False], [False, True, False]])
    assert torch.autograd.gradcheck(lambda a: mobility.move_uavs(u, u_end, a, straight, S.uav_speed)[0], (heading,))


def test_an_overridden_heading_carries_no_gradient(rng):
    heading = torch.tensor(rng.uniform(-3, 3, (1, M)), requires_grad=True)
    u, u_end = torch.as_tensor(_positions(rng, (1, M))), torch.as_tensor(_positions(rng, (1, M)))
    straight = torch.tensor([[True, False, True]])
    mobility.move_uavs(u, u_end, heading, straight, S.uav_speed)[0].sum().backward()
    assert torch.all(heading.grad[straight] == 0) and torch.all(heading.grad[~straight] != 0)


def test_collision_surrogate_counts_deep_violations_and_vanishes_far_apart():
    target = np.array([0.0, 0.0, 0.0])  # far below the UAVs
    on_top = np.array([[0.0, 0.0], [0.0, 0.0], [500.0, 0.0]])
    apart = np.array([[0.0, 0.0], [300.0, 0.0], [0.0, 300.0]])
    surrogate = lambda p: constraints.collision_surrogate(p, 80.0, target, 10.0, sharpness=50.0)  # noqa: E731
    assert surrogate(on_top) == pytest.approx(1.0, rel=1e-6)
    assert constraints.collision_violations(on_top, 80.0, target, 10.0) == 1
    assert surrogate(apart) < 1e-100
