import numpy as np
import pytest

from lscbench import Scenario, channel_vector, sinr
from lscbench.model.channel import uav_channels
from lscbench.model.signal import max_sensing_snr, scale_to_power, sum_rate, total_power
from solvers.dpc import dpc_sum_capacities, dpc_sum_capacity
from solvers.sca import SlotData, solve_slot


def single_uav_capacities(Hc, scenario):
    """log2(1 + P‖h_m‖²/σ²) per UAV, the rate of all the power on MRT to UAV m alone: Hc (..., N, M) → (..., M)."""
    return np.log2(1 + scenario.p_max_w * np.sum(np.abs(Hc) ** 2, axis=-2) / scenario.noise_uav_w)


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
        capacity = single_uav_capacities(Hc, s)[0]
        assert solve_slot(Hc, hs, s, lam=0.0).rate == pytest.approx(capacity, rel=1e-4)
        assert dpc_sum_capacity(Hc, s) == pytest.approx(capacity, rel=1e-6)


def test_dpc_bound_dominates_sca_and_random_beams(default_results):
    s, results = default_results
    rng = np.random.default_rng(4)
    for Hc, hs, lam, r in results:
        bound = dpc_sum_capacity(Hc, s)
        assert bound >= r.rate * (1 - 1e-7)
        assert dpc_sum_capacities(Hc[None], s)[0] >= r.rate  # the certified bound needs no solver slack
        shape = (50, s.n_antennas, s.n_uavs + s.n_antennas)
        W = scale_to_power(rng.standard_normal(shape) + 1j * rng.standard_normal(shape), s.p_max_w)
        assert np.all(sum_rate(Hc, W, s.noise_uav_w) <= bound)


def small_scenario(**fields):
    """Ten slots of flight next to the target's start: quick to solve, and the target matters."""
    return Scenario.preset("default").replace(
        n_slots=10, uav_start_box=((-120.0, -100.0), (80.0, 100.0)), uav_end_box=((-60.0, -40.0), (80.0, 100.0)),
        **fields,
    )


# Solves one slot in a new interpreter, so its SCA problem is compiled afresh: channels in, results out, as .npy.
FRESH_SOLVE = """
import sys
import numpy as np
from lscbench import Scenario
from solvers.sca import solve_slot
Hc, hs = np.load(sys.argv[1]), np.load(sys.argv[2])
r = solve_slot(Hc, hs, Scenario.preset("default").replace(n_uavs=1), lam=0.0)
np.save(sys.argv[3], np.array([r.rate, r.snr, r.objective, r.iterations]))
"""


def test_reused_compiled_problem_gives_the_answer_of_a_fresh_one(tmp_path):
    """The SCA problem is compiled once per shape and re-solved through its parameters (DPP): a slot solved after
    another of the same shape with a different weight and SNR target must give what a freshly compiled problem
    gives, so no parameter value of the earlier solve leaks into the later one. One UAV without sensing reaches
    the closed-form capacity, which a leaked weight or target (power spent on sensing) would cost."""
    import subprocess
    import sys
    from pathlib import Path

    from solvers import sca

    s = Scenario.preset("default").replace(n_uavs=1)
    assert sca.compiled_problem(s.n_antennas, 1) is sca.compiled_problem(s.n_antennas, 1)
    (Ha, hsa), (Hb, hsb) = random_slots(s, 2, seed=7)
    target = 0.8 * float(max_sensing_snr(hsa, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin))

    first = solve_slot(Ha, hsa, s, lam=3.0, snr_target=target)  # sets every parameter to values B must not see
    assert first.status in ("optimal", "optimal_inaccurate") and first.snr >= target * (1 - 1e-6)
    reused = solve_slot(Hb, hsb, s, lam=0.0)
    again = solve_slot(Ha, hsa, s, lam=3.0, snr_target=target)  # and back: B's values must not stay either

    paths = [tmp_path / name for name in ("Hc.npy", "hs.npy", "out.npy")]
    np.save(paths[0], Hb)
    np.save(paths[1], hsb)
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", FRESH_SOLVE, *map(str, paths)], cwd=root, check=True, timeout=300)
    rate, snr, objective, iterations = np.load(paths[2])

    assert reused.status in ("optimal", "optimal_inaccurate")
    assert reused.iterations == iterations
    assert reused.rate == pytest.approx(rate, rel=1e-9)
    assert reused.snr == pytest.approx(snr, rel=1e-9)
    assert reused.objective == pytest.approx(objective, rel=1e-9)
    capacity = single_uav_capacities(Hb, s)[0]
    assert reused.rate == pytest.approx(capacity, rel=1e-4)
    assert again.objective == pytest.approx(first.objective, rel=1e-9) and again.snr == pytest.approx(first.snr)
