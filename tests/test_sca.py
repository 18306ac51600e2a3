import numpy as np
import pytest

from lscbench import Scenario, channel_vector, sinr
from lscbench.model.channel import uav_channels
from lscbench.model.signal import max_sensing_snr, scale_to_power, sum_rate, total_power
from solvers.dpc import dpc_sum_capacity
from solvers.sca import SlotData, solve_slot


def random_slots(scenario, count, seed):
    """Channels of UAVs and target at random places in the scenario's region: [(Hc (N, M), hs (N,)), ...]."""
    rng = np.random.default_rng(seed)
    slots = []
    for _ in range(count):
        u = np.stack([rng.uniform(-150, 160, scenario.n_uavs), rng.uniform(50, 160, scenario.n_uavs)], axis=-1)
        q = np.array([rng.uniform(-60, 100), rng.uniform(90, 180), rng.uniform(70, 120)])
        slots.append((uav_channels(u, scenario), channel_vector(q, scenario)))
    return slots


@pytest.fixture(scope="module")
def default_results():
    s = Scenario.preset("default")
    out = []
    for k, (Hc, hs) in enumerate(random_slots(s, 4, seed=1)):
        for lam in (0.0, 3.0):
            out.append((Hc, hs, lam, solve_slot(Hc, hs, s, lam=lam)))
    return s, out


def test_rank_one_recovery_reproduces_the_sdr(default_results):
    s, results = default_results
    for Hc, hs, lam, r in results:
        assert r.status in ("optimal", "optimal_inaccurate")
        data = SlotData.from_channels(Hc, hs, s)
        signal, received, snr = data.terms(r.covariances)
        np.testing.assert_allclose(sinr(Hc, r.W, s.noise_uav_w), signal / (1 + received - signal), rtol=1e-6)
        assert r.snr == pytest.approx(snr, rel=1e-6)
        assert r.objective == pytest.approx(r.sdr_objective, rel=1e-6)
        assert r.recovery_min_eig >= -1e-9  # W_s W_s^H = ΣR_k + R_s − Σ w w^H is PSD before any clipping


def test_returned_beams_respect_the_power_budget(default_results):
    s, results = default_results
    for *_, r in results:
        assert total_power(r.W) <= s.p_max_w * (1 + 1e-6)
        assert total_power(r.W) >= 0.99 * s.p_max_w  # the budget is used


def test_sca_objective_never_decreases(default_results):
    _, results = default_results
    for *_, r in results:
        trace = np.array(r.trace)
        assert len(trace) >= 2
        assert np.all(np.diff(trace) >= -1e-6 * np.abs(trace[:-1]))


def test_snr_targets_are_met_or_reported_infeasible():
    s = Scenario.preset("default")
    for Hc, hs in random_slots(s, 3, seed=2):
        best = float(max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin))
        for target in (0.3 * best, 0.8 * best):
            r = solve_slot(Hc, hs, s, lam=0.0, snr_target=target)
            assert r.status in ("optimal", "optimal_inaccurate")
            assert r.snr >= target * (1 - 1e-6)
            assert total_power(r.W) <= s.p_max_w * (1 + 1e-6)
        r = solve_slot(Hc, hs, s, snr_target=1.1 * best)
        assert r.status == "infeasible" and total_power(r.W) <= s.p_max_w * (1 + 1e-6)


def test_single_uav_without_sensing_reaches_capacity():
    s = Scenario.preset("default").replace(n_uavs=1)
    for Hc, hs in random_slots(s, 3, seed=3):
        capacity = np.log2(1 + s.p_max_w * np.sum(np.abs(Hc) ** 2) / s.noise_uav_w)
        assert solve_slot(Hc, hs, s, lam=0.0).rate == pytest.approx(capacity, rel=1e-4)
        assert dpc_sum_capacity(Hc, s) == pytest.approx(capacity, rel=1e-6)


def test_dpc_bound_dominates_sca_and_random_beams(default_results):
    s, results = default_results
    rng = np.random.default_rng(4)
    for Hc, hs, lam, r in results:
        bound = dpc_sum_capacity(Hc, s)
        assert bound >= r.rate * (1 - 1e-7)
        shape = (50, s.n_antennas, s.n_uavs + s.n_antennas)
        W = scale_to_power(rng.standard_normal(shape) + 1j * rng.standard_normal(shape), s.p_max_w)
        assert np.all(sum_rate(Hc, W, s.noise_uav_w) <= bound)


def small_scenario(**fields):
    """Ten slots of flight next to the target's start: quick to solve, and the target matters."""
    return Scenario.preset("default").replace(
        n_slots=10, uav_start_box=((-120.0, -100.0), (80.0, 100.0)), uav_end_box=((-60.0, -40.0), (80.0, 100.0)),
        **fields,
    )


def test_problems_are_dpp_and_compiled_once_per_shape():
    from solvers import dpc, sca

    assert sca.compiled_problem(6, 4) is sca.compiled_problem(6, 4)
    assert sca.compiled_problem(6, 4).problem.is_dcp(dpp=True)
    s = Scenario.preset("default")
    Hc, _ = random_slots(s, 1, seed=6)[0]
    dpc_sum_capacity(Hc, s)
    compiled = dpc._COMPILED[(6, 4)]
    dpc_sum_capacity(Hc, s)
    assert dpc._COMPILED[(6, 4)] is compiled and compiled.problem.is_dcp(dpp=True)
