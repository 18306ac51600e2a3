"""The paper's tables, and the numbers behind its figures, from the rows of results directories.

Inputs are rows of ``episodes``, ``slots`` and ``curves`` (harness §1) already narrowed to the scenarios of one
figure by ``paper_figs.data.select``. Rates are bps/Hz summed over an episode's slots (``sum_rate``); SNRs dB.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lscbench.harness.stats import Bootstrap, probability_of_improvement, summary_table
from paper_figs.data import HYBRID, MODEL_GRADIENT, ORACLE, RANDOM, methods_present

MOVING_WINDOW = 200
"""Training episodes in the moving average of Fig. 3 and of the paper's training-time metrics (§V-A)."""
CONVERGED_WITHIN = 0.05
"""A run has converged from the first episode after which its moving average stays within this fraction of
its final value."""


def moving_average(curves: pd.DataFrame, column: str = "sum_rate", window: int = MOVING_WINDOW) -> pd.DataFrame:
    """Per method and run, the trailing ``window``-episode mean of ``column`` (shorter at the start).

    Returns columns method, run, episode, value, in episode order.
    """
    ordered = curves.sort_values(["method", "run", "episode"])
    value = ordered.groupby(["method", "run"], sort=False)[column].transform(
        lambda s: s.rolling(window, min_periods=1).mean())
    return ordered[["method", "run", "episode"]].assign(value=value.to_numpy())


def oracle_bound(slots: pd.DataFrame) -> pd.Series:
    """Per scenario_hash, the mean over eval episodes (and runs) of the DPC sum-capacity bound summed over the
    slots of the oracle's trajectory, bps/Hz; the ceiling that no beamformer on that trajectory passes."""
    oracle = slots[(slots["method"] == ORACLE) & slots["bound"].notna()]  # the final-position rows hold no bound
    per_episode = oracle.groupby(["scenario_hash", "run", "episode"])["bound"].sum()
    return per_episode.groupby("scenario_hash").mean()


def versus_table(episodes: pd.DataFrame, slots: pd.DataFrame, field: str | None, boot: Bootstrap,
                 train_s: dict[tuple[str, str], float] | None = None) -> pd.DataFrame:
    """The harness summary (``lscbench.harness.stats.summary_table``) per value of ``field`` and method, with the DPC
    bound on the oracle's trajectory and each method's mean sum_rate as a fraction of the oracle's
    (``of_oracle``), of ``sca-direct``'s (``of_sca_direct``) and of that bound (``of_bound``). ``field`` None:
    one scenario, no leading column. ``train_s`` (per scenario_hash and method, over runs): the training
    seconds column; without it the column is left out."""
    by = [field] if field else []
    order = {m: i for i, m in enumerate(methods_present(episodes))}
    ordered = episodes.sort_values(by + ["method"], key=lambda s: s.map(order) if s.name == "method" else s,
                                   kind="stable")
    table = summary_table(ordered, train_s or {}, by, boot)
    if train_s is None:
        table = table.drop(columns=["train_s"])
    hashes = ordered.drop_duplicates(["scenario_hash", "method"])["scenario_hash"].to_numpy()  # summary_table's order
    bound = oracle_bound(slots)
    table["dpc_bound_oracle"] = [bound.get(h, np.nan) for h in hashes]
    for column, reference in (("of_oracle", f"{ORACLE} (oracle)"), ("of_sca_direct", "sca-direct")):
        level = {h: m for h, label, m in zip(hashes, table["method"], table["sum_rate_mean"]) if label == reference}
        table[column] = [m / level.get(h, np.nan) for h, m in zip(hashes, table["sum_rate_mean"])]
    table["of_bound"] = table["sum_rate_mean"] / table["dpc_bound_oracle"]
    return table


def sensing_table(episodes: pd.DataFrame, curves: pd.DataFrame, snr_min_db: float) -> pd.DataFrame:
    """Table II: per method, the mean eval sensing SNR (dB, over runs × episodes), the learners' mean over
    their last ``MOVING_WINDOW`` training episodes (the paper's metric), Γ_min, and whether the eval mean
    meets Γ_min and in what share of eval episodes each one did."""
    rows = []
    for method in methods_present(episodes):
        group = episodes[(episodes["method"] == method) & (episodes["status"] == "ok")]
        train = curves[curves["method"] == method]
        last = train[train["episode"] >= train["episode"].max() - MOVING_WINDOW + 1] if len(train) else train
        rows.append({
            "method": method,
            "runs": group["run"].nunique(),
            "eval_sensing_snr_db": group["sensing_snr_db"].mean(),
            "train_last_window_snr_db": last["sensing_snr_db"].mean() if len(last) else np.nan,
            "snr_min_db": snr_min_db,
            "eval_mean_meets": bool(group["sensing_snr_db"].mean() >= snr_min_db),
            "sensing_ok_%": 100.0 * group["sensing_ok"].mean(),
        })
    return pd.DataFrame(rows, columns=["method", "runs", "eval_sensing_snr_db", "train_last_window_snr_db",
                                       "snr_min_db", "eval_mean_meets", "sensing_ok_%"])


def convergence_table(curves: pd.DataFrame) -> pd.DataFrame:
    """Per learner, the training episode at which each run converged (``CONVERGED_WITHIN`` of its final moving
    average of sum_rate, for good): mean, min and max over runs, and the number of training episodes."""
    rows = []
    for method in methods_present(curves):
        per_run = []
        for _, run in moving_average(curves[curves["method"] == method]).groupby("run"):
            values = run["value"].to_numpy()
            outside = np.abs(values - values[-1]) > CONVERGED_WITHIN * abs(values[-1])
            last_outside = np.flatnonzero(outside)
            per_run.append(int(run["episode"].iloc[last_outside[-1] + 1]) if last_outside.size else
                           int(run["episode"].iloc[0]))
        rows.append({"method": method, "runs": len(per_run), "converged_episode_mean": float(np.mean(per_run)),
                     "converged_episode_min": min(per_run), "converged_episode_max": max(per_run),
                     "training_episodes": int(curves.loc[curves["method"] == method, "episode"].max() + 1)})
    return pd.DataFrame(rows)


def constraint_table(episodes: pd.DataFrame, field: str) -> pd.DataFrame:
    """Tables III and IV: per constraint (sensing, flight mission), method and value of ``field``, the share
    of eval episodes (over all runs) that met it; a cell is met (✓) when every episode of every run did."""
    rows = []
    for constraint, column in (("sensing", "sensing_ok"), ("mission", "mission_ok")):
        for method in methods_present(episodes):
            group = episodes[episodes["method"] == method]
            for value, cell in group.groupby(field):
                share = 100.0 * cell[column].mean()
                rows.append({"constraint": constraint, "method": method, field: value, "met_%": share,
                             "met": bool(share == 100.0)})
    return pd.DataFrame(rows, columns=["constraint", "method", field, "met_%", "met"])


def constraint_markdown(table: pd.DataFrame, field: str) -> str:
    """The paper's layout of Tables III/IV: one block per constraint, methods down, values of ``field`` across;
    each cell ✓ or ×, with the percentage of eval episodes that met it."""
    lines = []
    for constraint, block in table.groupby("constraint", sort=False):
        wide = block.pivot(index="method", columns=field, values="met_%").reindex(
            list(dict.fromkeys(block["method"])))
        lines += [f"**{constraint} constraint** (✓: met in every eval episode of every run; % of episodes met)", "",
                  "| method | " + " | ".join(f"{field}={v}" for v in wide.columns) + " |",
                  "|---|" + "---|" * len(wide.columns)]
        for method, row in wide.iterrows():
            cells = ["not run" if np.isnan(v) else f"{'✓' if v == 100.0 else '×'} {v:.0f} %" for v in row]
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def sample_efficiency_table(curves: pd.DataFrame) -> pd.DataFrame:
    """Per learner and val checkpoint (harness §6), over runs: the mean, min and max of the noise-free policy's
    mean val sum_rate, its mean share of val episodes meeting sensing, and the mean training episodes (APG:
    model rollouts) and training wall seconds spent before it. Runs without val checkpoints are left out.

    curves: rows of curves.parquet for one scenario.
    """
    columns = ["method", "checkpoint", "runs", "episodes", "train_wall_s", "val_sum_rate_mean", "val_sum_rate_min",
               "val_sum_rate_max", "val_sensing_ok_%"]
    if "val_sum_rate" not in curves:
        return pd.DataFrame(columns=columns)
    scored = curves[curves["val_sum_rate"].notna()].sort_values(["method", "run", "episode"])
    scored = scored.assign(checkpoint=scored.groupby(["method", "run"]).cumcount() + 1)
    rows = []
    for method in methods_present(scored):
        for checkpoint, group in scored[scored["method"] == method].groupby("checkpoint"):
            rows.append({"method": method, "checkpoint": int(checkpoint), "runs": group["run"].nunique(),
                         "episodes": group["val_after_episodes"].mean(), "train_wall_s": group["train_wall_s"].mean(),
                         "val_sum_rate_mean": group["val_sum_rate"].mean(),
                         "val_sum_rate_min": group["val_sum_rate"].min(),
                         "val_sum_rate_max": group["val_sum_rate"].max(),
                         "val_sensing_ok_%": 100.0 * group["val_sensing_ok"].mean()})
    return pd.DataFrame(rows, columns=columns)


PROFILE_TAUS = (0.1, 0.25, 0.5, 0.75, 0.9)
"""The thresholds τ the performance-profile table reports (the figure draws τ ∈ [0, 1])."""


def normalised_scores(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per method, scenario, run and eval episode: (sum_rate − random) / (sca − random), the two references
    taken on the same scenario and episode. Scenarios lacking either reference are left out; a failed episode
    scores −inf (it meets no threshold).

    Returns columns method, scenario_hash, run, episode, score.
    """
    def reference(method: str) -> pd.Series:
        rows = episodes[(episodes["method"] == method) & (episodes["status"] == "ok")]
        return rows.groupby(["scenario_hash", "episode"])["sum_rate"].mean()

    low, high = reference(RANDOM), reference(ORACLE)
    keys = pd.MultiIndex.from_frame(episodes[["scenario_hash", "episode"]])
    floor, ceiling = low.reindex(keys).to_numpy(), high.reindex(keys).to_numpy()
    score = (episodes["sum_rate"].to_numpy() - floor) / (ceiling - floor)
    score = np.where(episodes["status"].to_numpy() == "ok", score, -np.inf)
    frame = episodes[["method", "scenario_hash", "run", "episode"]].assign(score=score)
    return frame[np.isfinite(floor) & np.isfinite(ceiling)].reset_index(drop=True)


def performance_profile(scores: pd.DataFrame, taus: np.ndarray) -> pd.DataFrame:
    """The performance profile (Agarwal et al. 2021, rliable): per method, the share of its (scenario, run,
    episode) scores at least each τ in ``taus``; columns method, tau, share."""
    rows = []
    for method in methods_present(scores):
        values = scores.loc[scores["method"] == method, "score"].to_numpy()
        rows += [{"method": method, "tau": float(tau), "share": float(np.mean(values >= tau))} for tau in taus]
    return pd.DataFrame(rows, columns=["method", "tau", "share"])


def performance_profile_table(scores: pd.DataFrame) -> pd.DataFrame:
    """Per method: scenarios and scores counted, mean normalised score, and the share ≥ each of
    ``PROFILE_TAUS`` (%), most scenarios first, then by mean score."""
    rows = []
    profile = performance_profile(scores, np.array(PROFILE_TAUS))
    for method in methods_present(scores):
        own = scores[scores["method"] == method]
        finite = own["score"].replace(-np.inf, np.nan)
        row = {"method": method, "scenarios": own["scenario_hash"].nunique(), "scores": len(own),
               "score_mean": finite.mean()}
        shares = profile[profile["method"] == method].set_index("tau")["share"]
        row.update({f"share_ge_{tau:g}_%": 100.0 * shares[tau] for tau in PROFILE_TAUS})
        rows.append(row)
    table = pd.DataFrame(rows)
    return table.sort_values(["scenarios", "score_mean"], ascending=False, kind="stable").reset_index(drop=True)


def decision_table(episodes: pd.DataFrame, train_s: dict[tuple[str, str], float]) -> pd.DataFrame:
    """Rate against decision cost on one scenario: per method, mean eval sum_rate, median decide_ms (ms per slot
    decision), the share of episodes meeting sensing, and training seconds per run; fastest decisions first."""
    rows = []
    for method in methods_present(episodes):
        group = episodes[(episodes["method"] == method) & (episodes["status"] == "ok")]
        runs = max(1, group["run"].nunique())
        scenario = group["scenario_hash"].iloc[0] if len(group) else ""
        rows.append({"method": method, "sum_rate_mean": group["sum_rate"].mean(),
                     "decide_ms_median": group["decide_ms"].median(),
                     "sensing_ok_%": 100.0 * group["sensing_ok"].mean(),
                     "train_s_per_run": train_s.get((scenario, method), 0.0) / runs})
    return pd.DataFrame(rows).sort_values("decide_ms_median", kind="stable").reset_index(drop=True)


def learners(curves: pd.DataFrame) -> list[str]:
    """The methods whose beams and headings were learned: those with training curves, less ``HYBRID``."""
    return [m for m in methods_present(curves) if m != HYBRID] if len(curves) else []


def gap_table(episodes: pd.DataFrame, curves: pd.DataFrame) -> pd.DataFrame:
    """The gap decomposition, per scenario (columns n_uavs, n_slots) and pool of learners: the oracle's lead over
    the pool's best learner (highest mean eval sum_rate) split exactly into beams (``sca-direct`` − best
    learner: optimised beams on straight flights against everything the learner learned; negative when learning
    the flights gains more than the beams lose) and trajectories (``sca`` − ``sca-direct``: what knowing the
    target's path adds to the flights), the beams term's share of the lead (when the oracle leads), and the share
    of the trajectory term that ``apg-hybrid``'s learned headings recover under the engine's beams. The pools:
    every learner, and the model-free ones (no model gradients: ``MODEL_GRADIENT`` left out). Rates are mean eval
    sum_rate, bps/Hz."""
    ok = episodes[episodes["status"] == "ok"]
    means = ok.groupby(["n_uavs", "n_slots", "method"])["sum_rate"].mean()
    pools = {"any": learners(curves)}
    pools["model-free"] = [m for m in pools["any"] if m not in MODEL_GRADIENT]
    rows = []
    for (n_uavs, n_slots), levels in means.groupby(level=["n_uavs", "n_slots"]):
        levels = levels.droplevel(["n_uavs", "n_slots"])
        if ORACLE not in levels or "sca-direct" not in levels:
            continue
        oracle, straight, hybrid = levels[ORACLE], levels["sca-direct"], levels.get(HYBRID, np.nan)
        for pool, members in pools.items():
            candidates = levels.reindex([m for m in members if m in levels.index])
            if candidates.empty:
                continue
            best = candidates.idxmax()
            total = oracle - candidates[best]
            rows.append({"n_uavs": int(n_uavs), "n_slots": int(n_slots), "pool": pool, "best_learner": best,
                         "best_learner_rate": candidates[best], "learners_compared": len(candidates),
                         "sca_direct": straight, "apg_hybrid": hybrid, "sca": oracle, "total_gap": total,
                         "beams_gap": straight - candidates[best], "trajectory_gap": oracle - straight,
                         # A share of the lead only when there is one: a learner can pass the oracle, which is
                         # a per-slot optimiser, not an optimum (the DPC bound is the ceiling).
                         "beams_share_%": 100.0 * (straight - candidates[best]) / total if total > 0 else np.nan,
                         "hybrid_recovers_%": 100.0 * (hybrid - straight) / (oracle - straight)})
    return pd.DataFrame(rows, columns=["n_uavs", "n_slots", "pool", "best_learner", "best_learner_rate",
                                       "learners_compared", "sca_direct", "apg_hybrid", "sca", "total_gap",
                                       "beams_gap", "trajectory_gap", "beams_share_%", "hybrid_recovers_%"])


def compute_table(episodes: pd.DataFrame, train_s: dict[tuple[str, str], float],
                  planned: dict[tuple[int, int], tuple[str, ...]]) -> pd.DataFrame:
    """What the results cost to make: per scenario (n_uavs, n_slots) and method, the runs, the training seconds
    and the eval seconds (the episodes' ``wall_s``), summed over runs, as recorded by the machines that ran them;
    and a row with 0 runs for each method that ``planned`` names at a scenario but the results lack."""
    rows, seen = [], set()
    for (scenario, n_uavs, n_slots, method), group in episodes.groupby(
            ["scenario_hash", "n_uavs", "n_slots", "method"], sort=False):
        train, evaluation = train_s.get((scenario, method), 0.0), float(group["wall_s"].sum())
        seen.add((int(n_uavs), int(n_slots), method))
        rows.append({"n_uavs": int(n_uavs), "n_slots": int(n_slots), "method": method, "runs": group["run"].nunique(),
                     "train_s": train, "eval_s": evaluation, "total_s": train + evaluation})
    for (n_uavs, n_slots), methods in planned.items():
        rows += [{"n_uavs": n_uavs, "n_slots": n_slots, "method": m, "runs": 0, "train_s": np.nan, "eval_s": np.nan,
                  "total_s": np.nan} for m in methods if (n_uavs, n_slots, m) not in seen]
    table = pd.DataFrame(rows, columns=["n_uavs", "n_slots", "method", "runs", "train_s", "eval_s", "total_s"])
    return table.sort_values(["n_slots", "n_uavs", "total_s"], ascending=[True, True, False], kind="stable")


QUESTIONS = (  # (A, B, what P(A > B) answers), on the base scenario
    ("deeplsc-tuned", "deeplsc", "what tuning bought"),
    ("deeplsc-tuned", "random", "whether the tuned core learned"),
    ("deeplsc", "sb3-td3", "our DDPG core against SB3's TD3, on the paper's formulation"),
    ("deeplsc-tuned", "sb3-td3-shaped", "the tuned core against TD3 with all three formulation options"),
    ("sb3-td3-shaped", "sb3-td3", "what the formulation options buy TD3"),
    ("apg", "deeplsc-tuned", "model gradients against sampled rewards, same actor"),
    ("apg", "sca-direct", "a learned policy against optimised beams on straight flights"),
    ("apg-hybrid", "sca-direct", "learned headings under the engine's beams against straight flights"),
    ("sca", "apg-hybrid", "the oracle against the best hybrid"),
)


def question_table(episodes: pd.DataFrame, boot: Bootstrap) -> pd.DataFrame:
    """The pairwise questions ``QUESTIONS`` on one scenario's episodes: mean sum_rate of each side, their
    ratio, and P(A > B) with its 95 % interval over eval episodes; pairs with a side not run are left out."""
    rows = []
    present = set(episodes["method"])
    ok = episodes[episodes["status"] == "ok"]
    for a, b, question in QUESTIONS:
        if a not in present or b not in present:
            continue
        rate_a, rate_b = (ok.loc[ok["method"] == m, "sum_rate"].mean() for m in (a, b))
        poi = probability_of_improvement(episodes, a, b, boot=boot)
        rows.append({"a": a, "b": b, "question": question, "sum_rate_a": rate_a, "sum_rate_b": rate_b,
                     "ratio": rate_a / rate_b, "p_a_beats_b": poi.probability, "p_low": poi.low, "p_high": poi.high})
    return pd.DataFrame(rows, columns=["a", "b", "question", "sum_rate_a", "sum_rate_b", "ratio", "p_a_beats_b",
                                       "p_low", "p_high"])
