import numpy as np
import pytest

from lscbench import Scenario, make_episodes
from lscbench.episodes import straight_flight_channels
from lscbench.model.signal import max_sensing_snr, sensing_snr, sum_rate, total_power
from solvers.engine import solve_slots
from solvers.lambda_fit import least_slack_lambdas
from solvers.sca import polish, solve_slot
from test_sca import random_slots, single_uav_capacities, small_scenario


def stacked(slots):
    return np.array([Hc for Hc, _ in slots]), np.array([hs for _, hs in slots])


@pytest.fixture(scope="module")
def default_slots():
    s = Scenario.preset("default")
    return s, stacked(random_slots(s, 12, seed=11))


def test_returned_beams_are_feasible_and_meet_feasible_targets(default_slots):
    s, (Hc, hs) = default_slots
    best = max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin)
    rng = np.random.default_rng(0)
    # Half the targets are reachable (a share of the maximum), half are not (above it).
    targets = np.where(np.arange(len(Hc)) % 2 == 0, rng.uniform(0.05, 0.95, len(Hc)), 1.05) * best
    for lam in (0.0, 1.0):
        for target in (None, targets):
            r = solve_slots(Hc, hs, s, lam=lam, snr_target=target)
            assert np.all(total_power(r.W) <= s.p_max_w * (1 + 1e-9))
            np.testing.assert_allclose(r.rate, sum_rate(Hc, r.W, s.noise_uav_w), rtol=1e-12)
            np.testing.assert_allclose(r.snr, sensing_snr(hs, r.W, s.noise_gbs_w, s.sensing_gain_lin), rtol=1e-12)
            if target is not None:
                reachable = target <= best
                assert np.all(r.snr[reachable] >= target[reachable])
                assert np.all(r.status[~reachable] == "infeasible")
                np.testing.assert_allclose(r.snr[~reachable], best[~reachable], rtol=1e-9)  # as close as it gets


def test_a_bad_slot_is_reported_not_raised(default_slots):
    s, (Hc, hs) = default_slots
    Hc = Hc[:3].copy()
    Hc[1, 0, 0] = np.nan
    r = solve_slots(Hc, hs[:3], s, lam=np.array([0.0, 0.0, -1.0]))
    assert list(r.status) == ["optimal", "invalid_input", "invalid_input"]  # NaN channel; λ < 0
    assert np.all(r.W[1:] == 0) and np.isnan(r.objective[1:]).all() and np.isfinite(r.objective[0])


def test_each_slot_is_solved_as_if_alone(default_slots):
    s, (Hc, hs) = default_slots
    together = solve_slots(Hc[:4], hs[:4], s, lam=1.0)
    for b in range(4):
        alone = solve_slots(Hc[b : b + 1], hs[b : b + 1], s, lam=1.0)
        np.testing.assert_allclose(alone.W[0], together.W[b], rtol=1e-9, atol=1e-12)


def test_engine_is_at_least_as_good_as_sdr_sca_within_0_1_percent(default_slots):
    s, (Hc, hs) = default_slots
    for lam in (0.0, 2.0):
        fast = solve_slots(Hc[:5], hs[:5], s, lam=lam)
        for b in range(5):
            assert fast.objective[b] >= solve_slot(Hc[b], hs[b], s, lam=lam).objective * (1 - 1e-3)


def test_single_uav_without_sensing_reaches_capacity():
    s = Scenario.preset("default").replace(n_uavs=1)
    Hc, hs = stacked(random_slots(s, 4, seed=3))
    capacity = single_uav_capacities(Hc, s)[:, 0]
    np.testing.assert_allclose(solve_slots(Hc, hs, s, lam=0.0).rate, capacity, rtol=1e-9)


def test_a_huge_weight_gives_the_matched_sensing_beam(default_slots):
    s, (Hc, hs) = default_slots
    r = solve_slots(Hc, hs, s, lam=1e9)
    best = max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin)
    np.testing.assert_allclose(r.snr, best, rtol=1e-6)
    # All power along conj(h_s): every column is parallel to it.
    direction = np.conj(hs) / np.linalg.norm(hs, axis=-1, keepdims=True)
    along = np.abs(np.einsum("bn,bnk->bk", np.conj(direction), r.W)) ** 2
    np.testing.assert_allclose(along.sum(axis=-1), total_power(r.W), rtol=1e-6)


def test_polish_never_lowers_rate_or_snr(default_slots):
    s, (Hc, hs) = default_slots
    fast = solve_slots(Hc[:6], hs[:6], s, lam=1.0)
    polished = polish(Hc[:6], hs[:6], fast.W, s)
    assert np.all(sum_rate(Hc[:6], polished.W, s.noise_uav_w) >= fast.rate)
    assert np.all(sensing_snr(hs[:6], polished.W, s.noise_gbs_w, s.sensing_gain_lin) >= fast.snr)
    assert np.all(total_power(polished.W) <= s.p_max_w * (1 + 1e-6))
    assert set(polished.status) <= {"optimal", "optimal_inaccurate"}


def test_lambda_search_meets_the_requirement_with_little_slack():
    base = small_scenario()
    ep = make_episodes(base, 2, seed=5)
    Hc, hs = straight_flight_channels(base, ep)
    rate_only = least_slack_lambdas(Hc, hs, base.replace(snr_min=-100.0))
    assert list(rate_only.regime) == ["free", "free"] and np.all(rate_only.lam == 0)
    best = np.mean(max_sensing_snr(hs, base.p_max_w, base.noise_gbs_w, base.sensing_gain_lin), axis=-1)
    # A requirement halfway (in dB) between what rate-only beams leak and the maximum binds for sure.
    leak, reach = np.max(rate_only.avg_snr), np.min(best)
    assert leak < reach
    s = base.replace(snr_min=float(5 * np.log10(leak * reach)))
    fit = least_slack_lambdas(Hc, hs, s)
    assert list(fit.regime) == ["binding", "binding"] and np.all(fit.lam > 0)
    slack = fit.avg_snr / s.snr_min_lin - 1
    assert np.all((0 <= slack) & (slack <= 0.01))
    assert np.all(total_power(fit.W) <= s.p_max_w * (1 + 1e-6))
    for i in range(2):  # the batched search is the search of each episode alone
        alone = least_slack_lambdas(Hc[i : i + 1], hs[i : i + 1], s)
        assert alone.lam[0] == fit.lam[i]
        # W_s is defined up to a unitary within its covariance; rates and SNRs are not.
        np.testing.assert_allclose(alone.rate[0], fit.rate[i], rtol=1e-9)
        np.testing.assert_allclose(alone.snr[0], fit.snr[i], rtol=1e-9)
    assert list(least_slack_lambdas(Hc, hs, base.replace(sensing_gain_db=0.0)).regime) == ["infeasible"] * 2


@pytest.mark.parametrize("moved_m", [0.0, 40.0])
def test_the_engine_never_serves_worse_than_the_best_single_uav_alone(moved_m):
    """At λ = 0, MRT to one UAV with all the power is feasible, so the optimum is at least max_m log2(1 + P‖h_m‖²/σ²).
    The rate-optimal beams often serve one or two UAVs; an engine whose starts all serve everyone settles on the
    wrong one (it did on 4 of these 120 slots before its subset starts)."""
    from lscbench.bench import engine_sample

    s = Scenario.preset("default")
    Hc, hs, _ = engine_sample(s, 60, moved_m=moved_m)
    single = single_uav_capacities(Hc, s).max(axis=-1)
    assert np.all(solve_slots(Hc, hs, s, lam=0.0).rate >= single * (1 - 1e-9))


def test_the_floored_step_is_the_surrogates_maximiser_under_both_constraints():
    """The engine's step under an SNR target (its two multipliers by Newton's method) against CVXPY on the same
    convex problem: maximise 2 Re tr(C^H X) − tr(X^H D X) subject to ‖X‖_F² ≤ 1 and the linearised energy
    2 Re Σ_k conj(p_k) q^H x_k − E0 ≥ goal, on random problems with a rank-deficient D, as A is when M < N."""
    import cvxpy as cp

    from solvers.engine import _energy_floored

    rng = np.random.default_rng(3)
    n, k, batch = 6, 5, 12
    d = np.sort(rng.uniform(0.1, 50.0, (batch, n)), axis=-1)
    d[:, :2] = 0.0
    C = 3.0 * (rng.standard_normal((batch, n, k)) + 1j * rng.standard_normal((batch, n, k)))
    C[:, :2] = 0.0  # the null space of A carries no linear term at λ = 0
    q = rng.standard_normal((batch, n)) + 1j * rng.standard_normal((batch, n))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    proj = rng.standard_normal((batch, k)) + 1j * rng.standard_normal((batch, k))
    proj *= rng.uniform(0.3, 0.9, (batch, 1)) / np.linalg.norm(proj, axis=-1, keepdims=True)
    C[:3] = 10.0 * q[:3, :, None] * proj[:3, None, :]  # a linear term towards the floor: the floor is slack there
    energy0 = np.sum(np.abs(proj) ** 2, axis=-1)
    goal = rng.uniform(0.01, 0.95, batch) * (2 * np.sqrt(energy0) - energy0)  # reachable: L ≤ 2√E0 − E0

    def linearised(X):
        return 2 * np.real(np.sum(np.conj(proj)[:, None, :] * np.conj(q)[:, :, None] * X, axis=(-2, -1))) - energy0

    def surrogate(X):
        return (2 * np.real(np.sum(np.conj(C) * X, axis=(-2, -1)))
                - np.sum(d[:, :, None] * np.abs(X) ** 2, axis=(-2, -1)))

    X, mu = _energy_floored(d, C, q, proj, goal)
    X_warm, _ = _energy_floored(d, C, q, proj, goal, warm=mu * rng.uniform(0.5, 2.0, mu.shape))
    for ours in (X, X_warm):
        assert np.all(np.sum(np.abs(ours) ** 2, axis=(-2, -1)) <= 1 + 1e-9)
        assert np.all(linearised(ours) >= goal * (1 - 1e-9))
    for b in range(batch):
        V = cp.Variable((n, k), complex=True)
        value = 2 * cp.real(cp.sum(cp.multiply(np.conj(C[b]), V))) - cp.sum(cp.multiply(d[b][:, None], cp.abs(V) ** 2))
        energy = 2 * cp.real(cp.sum(cp.multiply(np.outer(np.conj(q[b]), np.conj(proj[b])), V))) - energy0[b]
        cp.Problem(cp.Maximize(value), [cp.sum(cp.abs(V) ** 2) <= 1, energy >= goal[b]]).solve(solver=cp.CLARABEL)
        reference = float(value.value)
        for ours in (X, X_warm):
            assert surrogate(ours)[b] >= reference - 1e-6 * abs(reference)
