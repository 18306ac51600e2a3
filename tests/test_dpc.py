"""The batched DPC bound (solvers.dpc.dual_mac_capacity, dpc_bound) against the per-slot Clarabel reference."""

import numpy as np
import pytest

from lscbench import Scenario
from lscbench.model.channel import uav_channels
from lscbench.model.mobility import straight_flight_path
from lscbench.model.signal import scale_to_power, sum_rate
from solvers import dpc
from solvers.beams import rzf_beams
from solvers.dpc import dpc_bound, dpc_sum_capacities, dpc_sum_capacity, dual_mac_capacity

REFERENCE_RTOL = 1e-6
"""Agreement asked of the batched bound and Clarabel (whose own accuracy is ~1e−8 here)."""


def scenario(n: int, m: int) -> Scenario:
    return Scenario.preset("default").replace(n_antennas=n, n_uavs=m)


def snr(s: Scenario) -> float:
    return s.p_max_w / s.noise_uav_w


def random_channels(s: Scenario, count: int, seed: int) -> np.ndarray:
    """UAV channels at random places of the scenario's region: complex (count, N, M)."""
    rng = np.random.default_rng(seed)
    u = np.stack([rng.uniform(-150, 160, (count, s.n_uavs)), rng.uniform(50, 160, (count, s.n_uavs))], axis=-1)
    return uav_channels(u, s)


def badly_conditioned(s: Scenario, seed: int) -> dict[str, np.ndarray]:
    """Channels (N, M), M ≥ 2, that strain a solver: nearly and exactly parallel UAVs, a very weak and a silent one."""
    rng = np.random.default_rng(seed)
    H = random_channels(s, 1, seed)[0]
    jitter = (rng.standard_normal(s.n_antennas) + 1j * rng.standard_normal(s.n_antennas)) * np.abs(H[:, 0]).mean()
    nearly, exactly, weak, silent = H.copy(), H.copy(), H.copy(), H.copy()
    nearly[:, 1] = 1.3 * np.exp(0.4j) * H[:, 0] + 1e-5 * jitter  # |cos| = 1 − O(1e−10)
    exactly[:, 1] = 0.6j * H[:, 0]
    weak[:, -1] *= 1e-4  # 80 dB below the others
    silent[:, -1] = 0.0
    return {"nearly parallel": nearly, "exactly parallel": exactly, "very weak UAV": weak, "silent UAV": silent}


def capacity_nn(Hc: np.ndarray, p: np.ndarray, s: float) -> float:
    """log2 det(I_N + s Σ p_m conj(h_m) h_m^T) in the N×N form, independent of the solver's M×M form."""
    A = np.eye(Hc.shape[0]) + s * (np.conj(Hc) * p) @ Hc.T
    return float(np.linalg.slogdet(A)[1] / np.log(2.0))


SHAPES = [(6, 4), (6, 1), (4, 6), (2, 3), (8, 2), (1, 3)]


@pytest.mark.parametrize("n, m", SHAPES)
def test_batched_bound_matches_clarabel_on_random_channels(n, m):
    s = scenario(n, m)
    Hc = random_channels(s, 8, seed=10 * n + m)
    solution = dual_mac_capacity(Hc, snr(s))
    assert solution.certified.all()
    reference = np.array([dpc_sum_capacity(H, s) for H in Hc])
    assert np.all(np.isfinite(reference))
    np.testing.assert_allclose(solution.capacity, reference, rtol=REFERENCE_RTOL)
    np.testing.assert_array_equal(dpc_sum_capacities(Hc, s), solution.capacity)


@pytest.mark.parametrize("n, m", SHAPES)
def test_certificate_brackets_the_capacity(n, m):
    """achieved = f(p) at feasible powers (recomputed in the N×N form) ≤ capacity ≤ achieved·(1 + 1e−9), and no
    feasible powers, random or at a vertex, reach above the certified value."""
    s = scenario(n, m)
    Hc = random_channels(s, 6, seed=20 * n + m)
    solution = dual_mac_capacity(Hc, snr(s))
    rng = np.random.default_rng(30 * n + m)
    for H, p, achieved, capacity in zip(Hc, solution.powers, solution.achieved, solution.capacity):
        assert np.all(p >= 0) and abs(np.sum(p) - 1) <= 1e-14
        assert capacity_nn(H, p, snr(s)) == pytest.approx(achieved, rel=1e-12)
        assert achieved <= capacity <= achieved * (1 + dpc.GAP_RTOL + 2 * dpc.BOUND_MARGIN)
        trials = np.concatenate([np.eye(m), rng.dirichlet(np.full(m, 0.5), size=200)])
        assert max(capacity_nn(H, q, snr(s)) for q in trials) <= capacity * (1 + 1e-12)


def test_single_uav_bound_is_the_closed_form():
    s = scenario(6, 1)
    Hc = random_channels(s, 8, seed=3)
    closed = np.log2(1 + snr(s) * np.sum(np.abs(Hc[:, :, 0]) ** 2, axis=-1))
    np.testing.assert_allclose(dual_mac_capacity(Hc, snr(s)).capacity, closed, rtol=1e-11)
    np.testing.assert_allclose([dpc_sum_capacity(H, s) for H in Hc], closed, rtol=REFERENCE_RTOL)
    # At very low SNR too (s‖h‖² ~ 1e−10): log of 1 + tiny keeps only a few digits, log1p keeps them all.
    faint = 1e-5 * Hc
    closed = np.log1p(snr(s) * np.sum(np.abs(faint[:, :, 0]) ** 2, axis=-1)) / np.log(2.0)
    np.testing.assert_allclose(dual_mac_capacity(faint, snr(s)).capacity, closed, rtol=1e-11)


def test_certifies_across_extreme_gain_ranges():
    """Users' gains s‖h_m‖² spread over 1e−8 … 1e8 in one slot: every slot certifies, and the bound lies between
    the best single user's rate at full power, f(e_m) = log2(1 + s‖h_m‖²) (feasible, so ≤ C), and the sum of
    the single-user rates (log det is subadditive)."""
    rng = np.random.default_rng(11)
    for n, m in [(6, 4), (2, 5), (8, 2), (1, 3)]:
        H = rng.standard_normal((50, n, m)) + 1j * rng.standard_normal((50, n, m))
        H *= 10 ** rng.uniform(-4, 4, (50, 1, m)) / np.linalg.norm(H, axis=-2, keepdims=True)
        solution = dual_mac_capacity(H, 1.0)
        assert solution.certified.all()
        # Feasible to rounding: powers above the simplex would lift f, and the bound, above C.
        assert np.all(solution.powers >= 0) and np.all(np.abs(np.sum(solution.powers, axis=-1) - 1) <= 1e-14)
        single = np.log1p(np.sum(np.abs(H) ** 2, axis=-2)) / np.log(2.0)  # (50, M)
        assert np.all(solution.capacity >= np.max(single, axis=-1))
        assert np.all(solution.capacity <= np.sum(single, axis=-1) * (1 + 1e-9))


@pytest.mark.parametrize("n, m", [(6, 4), (4, 6), (6, 2), (2, 3)])
def test_batched_bound_on_badly_conditioned_channels(n, m):
    s = scenario(n, m)
    cases = badly_conditioned(s, seed=n + 7 * m)
    solution = dual_mac_capacity(np.stack(list(cases.values())), snr(s))
    assert solution.certified.all()
    for (name, H), capacity in zip(cases.items(), solution.capacity):
        if m == 2:
            # Independent of both solvers: f(θ, 1 − θ) is concave in θ, so golden-section search finds its max.
            reference = golden_section_max(lambda th: capacity_nn(H, np.array([th, 1 - th]), snr(s)))
            assert capacity == pytest.approx(reference, rel=1e-9), name
            assert capacity >= reference * (1 - 1e-12), name  # a bound: never below the true optimum
        else:
            assert capacity == pytest.approx(dpc_sum_capacity(H, s), rel=REFERENCE_RTOL), name
    # Adding a user raises the capacity by at least 0 and at most its single-user rate at full power
    # (log det(I + A + B) − log det(I + A) ≤ log det(I + B)); the values are upper ends within GAP_RTOL.
    weak, silent = solution.capacity[2], solution.capacity[3]
    single = np.log2(1 + snr(s) * np.sum(np.abs(cases["very weak UAV"][:, -1]) ** 2))
    assert -dpc.GAP_RTOL * silent <= weak - silent <= single + dpc.GAP_RTOL * weak


def golden_section_max(f, lo=0.0, hi=1.0, iterations=200) -> float:
    """max of a concave f on [lo, hi], endpoints included."""
    ratio = (np.sqrt(5) - 1) / 2
    a, b = lo, hi
    for _ in range(iterations):
        c, d = b - ratio * (b - a), a + ratio * (b - a)
        if f(c) >= f(d):
            b = d
        else:
            a = c
    return max(f(lo), f(hi), f(0.5 * (a + b)))


@pytest.mark.parametrize("n, m", [(6, 4), (4, 6), (6, 2), (6, 1)])
def test_batched_bound_dominates_random_and_zf_beams(n, m):
    s = scenario(n, m)
    Hc = np.concatenate([random_channels(s, 4, seed=40 + n + m)] + (
        [np.stack(list(badly_conditioned(s, seed=50 + n + m).values()))] if m >= 2 else []
    ))
    bound = dpc_sum_capacities(Hc, s)
    rng = np.random.default_rng(6)
    for H, b in zip(Hc, bound):
        shape = (100, n, m + n)
        W = scale_to_power(rng.standard_normal(shape) + 1j * rng.standard_normal(shape), s.p_max_w)
        assert np.all(sum_rate(H, W, s.noise_uav_w) <= b)
        for noise in (s.noise_uav_w, 1e-6 * s.noise_uav_w):  # MMSE, and nearly plain zero-forcing
            Wc = rzf_beams(H, noise, s.p_max_w)
            W = np.concatenate([Wc, np.zeros((n, n), dtype=complex)], axis=1)
            assert sum_rate(H, W, s.noise_uav_w) <= b


def test_dpc_bound_along_a_trajectory_matches_the_per_slot_reference():
    s = scenario(6, 4)
    rng = np.random.default_rng(8)
    start = np.stack([rng.uniform(-150, -80, 4), rng.uniform(60, 150, 4)], axis=-1)
    end = np.stack([rng.uniform(90, 160, 4), rng.uniform(50, 160, 4)], axis=-1)
    positions = straight_flight_path(start, end, s.n_slots, s.uav_speed)[:-1:4]  # every 4th slot: (10, M, 2)
    bound = dpc_bound(positions, s)
    assert bound.shape == (len(positions),)
    reference = [dpc_sum_capacity(H, s) for H in uav_channels(positions, s)]
    np.testing.assert_allclose(bound, reference, rtol=REFERENCE_RTOL)


def test_uncertified_slots_fall_back_to_clarabel_and_bad_channels_give_nan(monkeypatch):
    s = scenario(6, 4)
    Hc = random_channels(s, 3, seed=9)
    Hc[1, 0, 0] = np.nan
    batched = dpc_sum_capacities(Hc, s)
    assert np.isnan(batched[1]) and np.all(np.isfinite(batched[[0, 2]]))
    monkeypatch.setattr(dpc, "MAX_STEPS", 0)  # no slot certifies at the uniform start: all go to Clarabel
    assert not dual_mac_capacity(Hc[[0, 2]], snr(s), max_steps=0).certified.any()
    fallback = dpc_sum_capacities(Hc, s)
    assert np.isnan(fallback[1])
    assert fallback[0] == dpc_sum_capacity(Hc[0], s) and fallback[2] == dpc_sum_capacity(Hc[2], s)
    np.testing.assert_allclose(fallback[[0, 2]], batched[[0, 2]], rtol=REFERENCE_RTOL)
