"""The paper's tables, and the numbers behind its figures, from the rows of results directories.

Inputs are rows of ``episodes``, ``slots`` and ``curves`` (harness §1) already narrowed to the scenarios of one
figure by ``paper_figs.data.select``. Rates are bps/Hz summed over an episode's slots (``sum_rate``); SNRs dB.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lscbench.harness.stats import (
    HEADLINE, MOVING_WINDOW, Bootstrap, finished_rows, normalised_score, probability_of_improvement, scored_rows,
    summary_table,
)
from paper_figs.data import DIRECT, ORACLE, RANDOM, SWEEP, methods_present

CONVERGED_WITHIN = 0.05
"""A run has converged from the first episode after which its moving average stays within this fraction of
its final value."""


def moving_average(curves: pd.DataFrame, column: str = "sum_rate", window: int = MOVING_WINDOW) -> pd.DataFrame:
    """Per method and run, the trailing mean of ``column`` over ``window`` training records (shorter at the start):
    training episodes, or for APG gradient steps, each the mean of its batch of simulated episodes.

    Returns columns method, run, episode, value, in episode order (APG: simulated episodes).
    """
    ordered = curves.sort_values(["method", "run", "episode"])
    value = ordered.groupby(["method", "run"], sort=False)[column].transform(
        lambda s: s.rolling(window, min_periods=1).mean())
    return ordered[["method", "run", "episode"]].assign(value=value.to_numpy())


def oracle_bound(slots: pd.DataFrame) -> pd.Series:
    """Per scenario_hash, the mean over eval episodes (and runs) of the DPC sum-capacity bound summed over the
    slots of the oracle's trajectory, bps/Hz: what no beamformer on the oracle's flights passes (it bounds beams
    on that trajectory only, not other methods' flights)."""
    oracle = slots[(slots["method"] == ORACLE) & slots["bound"].notna()]  # the final-position rows hold no bound
    per_episode = oracle.groupby(["scenario_hash", "run", "episode"])["bound"].sum()
    return per_episode.groupby("scenario_hash").mean()


def versus_table(episodes: pd.DataFrame, slots: pd.DataFrame, field: str | None, boot: Bootstrap,
                 train_s: dict[tuple[str, str], float] | None = None) -> pd.DataFrame:
    """The harness summary (``lscbench.harness.stats.summary_table``: feasible %, the feasible sum-rate and the
    raw one, …) per value of ``field`` and method, with each method's mean feasible sum-rate as a share of
    ``sca-direct``'s (``of_sca_direct``) beside the summary's share of the oracle's, and the DPC bound summed over
    the oracle's own trajectory (``dpc_bound_oracle``, a reference level for the oracle's beams, no ceiling for
    other flights: harness §6). ``field`` None: one scenario, no leading column. ``train_s`` (per scenario_hash and
    method, over runs): the training seconds column; without it the column is left out."""
    by = [field] if field else []
    order = {m: i for i, m in enumerate(methods_present(episodes))}
    ordered = episodes.sort_values(by + ["method"], key=lambda s: s.map(order) if s.name == "method" else s,
                                   kind="stable")
    table = summary_table(ordered, train_s or {}, by, boot)
    if train_s is None:
        table = table.drop(columns=["train_s"])
    if field:
        hash_of = dict(zip(ordered[field], ordered["scenario_hash"]))
        hashes = [hash_of[value] for value in table[field]]
    else:
        hashes = [ordered["scenario_hash"].iloc[0]] * len(table)
    bound = oracle_bound(slots)
    table["dpc_bound_oracle"] = [bound.get(h, np.nan) for h in hashes]
    level = {h: m for h, label, m in zip(hashes, table["method"], table["feasible_sum_rate_mean"])
             if label == DIRECT}
    table["of_sca_direct"] = [m / level.get(h, np.nan) for h, m in zip(hashes, table["feasible_sum_rate_mean"])]
    return table


def sensing_table(episodes: pd.DataFrame, curves: pd.DataFrame, snr_min_db: float) -> pd.DataFrame:
    """Table II: per method, the mean eval sensing SNR (dB, over runs × episodes), the learners' mean over
    their last ``MOVING_WINDOW`` training episodes (the paper's metric), Γ_min, and whether the eval mean
    meets Γ_min and in what share of eval episodes each one did."""
    rows = []
    for method in methods_present(episodes):
        group = finished_rows(episodes[episodes["method"] == method])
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
    average of sum_rate, for good): mean, min and max over runs, and the number of training episodes (APG: the
    simulated episodes of its gradient steps)."""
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


CONSTRAINT_COLUMNS = {"sensing": "sensing_ok", "mission": "mission_ok", "collision-free": "n_collisions",
                      "all (feasible)": "feasible"}
"""The constraint blocks of Tables III and IV: the paper's two, then D_min (no violation) and all of them."""


def constraint_table(episodes: pd.DataFrame, field: str) -> pd.DataFrame:
    """Tables III and IV: per constraint (sensing and flight mission as in the paper, then collision-free and all
    of them), method and value of ``field``, the share of eval episodes (over all runs) that met it; a cell is met
    (✓) when every episode of every run did."""
    rows = []
    for constraint, column in CONSTRAINT_COLUMNS.items():
        for method in methods_present(episodes):
            group = episodes[episodes["method"] == method]
            for value, cell in group.groupby(field):
                share = 100.0 * (cell["n_collisions"] == 0).mean() if column == "n_collisions" else \
                    100.0 * cell[column].mean()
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
    """Per method, scenario, run and eval episode: (F − F_random) / (F_sca − F_random) of the feasible sum-rate F,
    the two references taken on the same scenario and episode. Scenarios lacking either reference, and episodes
    where the two tie (the oracle kept no constraint either), are left out; a failed episode's feasible sum-rate
    is 0, as any infeasible episode's (harness §1).

    Returns columns method, scenario_hash, run, episode, score.
    """
    def reference(method: str) -> pd.Series:
        rows = scored_rows(episodes[episodes["method"] == method])
        return rows.groupby(["scenario_hash", "episode"])[HEADLINE].mean()

    low, high = reference(RANDOM), reference(ORACLE)
    keys = pd.MultiIndex.from_frame(episodes[["scenario_hash", "episode"]])
    floor, ceiling = low.reindex(keys).to_numpy(), high.reindex(keys).to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        score = normalised_score(episodes[HEADLINE].to_numpy(), floor, ceiling)
    frame = episodes[["method", "scenario_hash", "run", "episode"]].assign(score=score)
    return frame[np.isfinite(floor) & np.isfinite(ceiling) & (ceiling != floor)].reset_index(drop=True)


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
    """Rate against decision cost on one scenario: per method, the mean feasible sum-rate and the raw mean, the
    share of feasible episodes, median decide_ms (ms per slot decision) and training seconds per run; fastest
    decisions first."""
    rows = []
    for method in methods_present(episodes):
        group = episodes[episodes["method"] == method]
        finished = finished_rows(group)
        runs = max(1, group["run"].nunique())
        scenario = group["scenario_hash"].iloc[0] if len(group) else ""
        rows.append({"method": method, "feasible_sum_rate_mean": group[HEADLINE].mean(),
                     "sum_rate_mean": finished["sum_rate"].mean(), "feasible_%": 100.0 * group["feasible"].mean(),
                     "decide_ms_median": finished["decide_ms"].median(),
                     "train_s_per_run": train_s.get((scenario, method), 0.0) / runs})
    return pd.DataFrame(rows).sort_values("decide_ms_median", kind="stable").reset_index(drop=True)


def episode_bounds(slots: pd.DataFrame) -> pd.Series:
    """B(X): per scenario_hash, method, run and episode, the DPC bound summed over the slots of X's own
    trajectory, bps/Hz."""
    rows = slots[slots["bound"].notna()]  # the final-position rows hold no bound
    return rows.groupby(["scenario_hash", "method", "run", "episode"])["bound"].sum()


def gap_terms(episodes: pd.DataFrame, slots: pd.DataFrame) -> pd.DataFrame:
    """The gap decomposition of harness §6, per episode that a method and the oracle both played feasibly: the
    oracle's lead R_oracle − R_X = flights [B(oracle) − B(X)] + beams [(B(X) − R_X) − (B(oracle) − R_oracle)],
    with B the DPC bound summed over each one's own trajectory (``episode_bounds``) and R the sum-rate.

    Returns one row per (scenario_hash, method, run, episode) of every method but the oracle, with n_uavs,
    n_slots, ``paired`` (both feasible; the terms are NaN elsewhere), ``feasible`` and ``oracle_feasible``, the
    rates, the bounds and the three terms (bps/Hz)."""
    ok = finished_rows(episodes)
    bounds = episode_bounds(slots)
    oracle = ok[ok["method"] == ORACLE].set_index(["scenario_hash", "episode"])
    rows = ok[ok["method"] != ORACLE]
    keys = pd.MultiIndex.from_frame(rows[["scenario_hash", "episode"]])
    own = bounds.reindex(pd.MultiIndex.from_frame(rows[["scenario_hash", "method", "run", "episode"]])).to_numpy()
    oracle_rows = oracle.reindex(keys)
    oracle_keys = pd.MultiIndex.from_arrays([keys.get_level_values(0), [ORACLE] * len(keys),
                                             oracle_rows["run"].fillna(0).astype(int), keys.get_level_values(1)])
    oracle_bounds = bounds.reindex(oracle_keys).to_numpy()
    frame = rows[["scenario_hash", "n_uavs", "n_slots", "method", "run", "episode"]].reset_index(drop=True)
    frame["feasible"] = rows["feasible"].astype(bool).to_numpy()
    frame["oracle_feasible"] = oracle_rows["feasible"].fillna(False).astype(bool).to_numpy()
    frame["paired"] = frame["feasible"] & frame["oracle_feasible"]
    paired = frame["paired"].to_numpy()
    rate, oracle_rate = rows["sum_rate"].to_numpy(), oracle_rows["sum_rate"].to_numpy()
    frame["rate"], frame["oracle_rate"] = rate, oracle_rate
    frame["bound"], frame["oracle_bound"] = own, oracle_bounds
    frame["lead"] = np.where(paired, oracle_rate - rate, np.nan)
    frame["flights"] = np.where(paired, oracle_bounds - own, np.nan)
    frame["beams"] = np.where(paired, (own - rate) - (oracle_bounds - oracle_rate), np.nan)
    return frame


def gap_table(episodes: pd.DataFrame, slots: pd.DataFrame) -> pd.DataFrame:
    """Per scenario (n_uavs, n_slots) and method, the means of ``gap_terms`` over the paired feasible episodes
    (runs × episodes), with the counts apart: the episodes paired, those the method broke a constraint in, and
    those the oracle did; and the flights term's share of the lead where the oracle leads. A negative lead is a
    method that beats the oracle on the episodes both kept the constraints (methods.md §3: a finding)."""
    columns = ["n_uavs", "n_slots", "method", "episodes", "paired", "method_infeasible", "oracle_infeasible",
               "rate", "oracle_rate", "bound", "oracle_bound", "lead", "flights", "beams", "flights_share_%",
               "beats_oracle"]
    terms = gap_terms(episodes, slots)
    order = {m: i for i, m in enumerate(methods_present(terms))}
    rows = []
    for (n_uavs, n_slots, method), group in terms.groupby(["n_uavs", "n_slots", "method"], sort=False):
        paired = group[group["paired"]]
        lead = paired["lead"].mean()
        rows.append({"n_uavs": int(n_uavs), "n_slots": int(n_slots), "method": method, "episodes": len(group),
                     "paired": len(paired), "method_infeasible": int((~group["feasible"]).sum()),
                     "oracle_infeasible": int((~group["oracle_feasible"]).sum()),
                     **{name: paired[name].mean() for name in ("rate", "oracle_rate", "bound", "oracle_bound")},
                     "lead": lead, "flights": paired["flights"].mean(), "beams": paired["beams"].mean(),
                     "flights_share_%": 100.0 * paired["flights"].mean() / lead if lead > 0 else np.nan,
                     "beats_oracle": int((paired["lead"] < 0).sum())})
    table = pd.DataFrame(rows, columns=columns)
    return table.sort_values(["n_slots", "n_uavs", "method"], key=lambda s: s.map(order) if s.name == "method"
                             else s, kind="stable").reset_index(drop=True)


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


SATURATED_AT = 0.9
"""A learner of the experience sweep has saturated at the least budget that reaches this share of its best."""


def experience_table(sweep: pd.DataFrame, levels: dict[str, dict[str, float]]) -> pd.DataFrame:
    """Per learner and budget of the experience sweep: the runs, what they used (simulated episodes, gradient
    steps, training seconds per run), the feasible and collision-free shares of their eval episodes, the mean
    feasible sum-rate with the range of its per-run means, the mean raw sum-rate, the feasible and raw means as
    shares of ``levels`` (method, e.g. ``sca-direct`` → {"feasible": its mean feasible sum-rate, "raw": its mean
    sum-rate} on the same eval episodes), and the feasible mean as a share of ``apg``'s at the same budget.

    sweep: ``paper_figs.data.load_sweep`` rows.
    """
    columns = ["method", "budget", "runs", "simulated_episodes", "gradient_steps", "train_s_per_run", "feasible_%",
               "collision_free_%", "feasible_sum_rate_mean", "feasible_sum_rate_run_min",
               "feasible_sum_rate_run_max", "raw_sum_rate_mean", *(f"of_{m}" for m in levels), *(f"raw_of_{m}" for m in levels),
               "of_apg"]
    # methods.md §9 plots the sweep's val feasible sum-rate, but only the core's learners score val checkpoints
    # (not the SB3 learners nor the hybrids); every learner is scored here on the eval split, on which no budget
    # was chosen, as every published score is.
    rows = []
    present = methods_present(sweep)
    for method in [m for m in SWEEP if m in present] + [m for m in present if m not in SWEEP]:
        for budget, group in sweep[sweep["method"] == method].groupby("budget"):
            raw = finished_rows(group)["sum_rate"].mean()
            per_run = group.groupby("run")[HEADLINE].mean()
            mean = group[HEADLINE].mean()
            rows.append({"method": method, "budget": int(budget), "runs": len(per_run),
                         "simulated_episodes": group["simulated_episodes"].mean(),
                         "gradient_steps": group["gradient_steps"].mean(),
                         "train_s_per_run": group.groupby("run")["train_s"].first().mean(),
                         "feasible_%": 100.0 * group["feasible"].mean(),
                         "collision_free_%": 100.0 * (group["n_collisions"] == 0).mean(),
                         "feasible_sum_rate_mean": mean, "feasible_sum_rate_run_min": per_run.min(),
                         "feasible_sum_rate_run_max": per_run.max(), "raw_sum_rate_mean": raw,
                         **{f"of_{m}": mean / level["feasible"] for m, level in levels.items()},
                         **{f"raw_of_{m}": raw / level["raw"] for m, level in levels.items()}})
    table = pd.DataFrame(rows, columns=columns)
    apg = table[table["method"] == "apg"].set_index("budget")["feasible_sum_rate_mean"]
    table["of_apg"] = table["feasible_sum_rate_mean"] / table["budget"].map(apg)
    return table


def saturation_table(experience: pd.DataFrame) -> pd.DataFrame:
    """Per learner of ``experience_table``: its budgets, its best mean feasible sum-rate and the budget of it,
    the least budget reaching ``SATURATED_AT`` of that best (NaN where the best is 0: nothing to saturate), and
    the same for the raw sum-rate."""
    rows = []
    for method, group in experience.groupby("method", sort=False):
        group = group.sort_values("budget")
        row = {"method": method, "budgets": ", ".join(str(b) for b in group["budget"]),
               "top_budget": int(group["budget"].max())}
        for score, name in (("feasible_sum_rate_mean", "feasible"), ("raw_sum_rate_mean", "raw")):
            best = group.loc[group[score].idxmax()]
            reached = group[group[score] >= SATURATED_AT * best[score]]["budget"]
            row.update({f"best_{name}": best[score], f"best_{name}_budget": int(best["budget"]),
                        f"{name}_90%_budget": int(reached.min()) if best[score] > 0 else np.nan})
        rows.append(row)
    return pd.DataFrame(rows)


QUESTIONS = (  # (A, B, what P(A > B) answers), on the base scenario
    ("deeplsc-tuned", "deeplsc", "what tuning bought"),
    ("deeplsc-tuned", "random", "whether the tuned core learned"),
    ("deeplsc", "sb3-td3", "our DDPG core against SB3's TD3, on the paper's formulation"),
    ("deeplsc-tuned", "sb3-td3-shaped", "the tuned core against TD3 with all three formulation options"),
    ("sb3-td3-shaped", "sb3-td3", "what the formulation options buy TD3"),
    ("apg", "deeplsc-tuned", "model gradients against sampled rewards, same actor"),
    ("apg", DIRECT, "a learned policy against optimised beams on direct flights"),
    ("apg-hybrid", DIRECT, "learned headings under the engine's beams against direct flights"),
    (DIRECT, "zf-direct", "optimised beams against zero-forcing, on the same direct flights"),
    ("sca", "apg-hybrid", "the oracle against the best hybrid"),
)


def question_table(episodes: pd.DataFrame, boot: Bootstrap) -> pd.DataFrame:
    """The pairwise questions ``QUESTIONS`` on one scenario's episodes: each side's feasible % and mean feasible
    sum-rate, their ratio, and P(A > B) in feasible sum-rate with its 95 % interval over eval episodes; pairs with
    a side not run are left out."""
    columns = ["a", "b", "question", "feasible_%_a", "feasible_%_b", "feasible_sum_rate_a", "feasible_sum_rate_b",
               "ratio", "p_a_beats_b", "p_low", "p_high"]
    rows = []
    present = set(episodes["method"])
    for a, b, question in QUESTIONS:
        if a not in present or b not in present:
            continue
        side = {m: episodes[episodes["method"] == m] for m in (a, b)}
        rate_a, rate_b = (side[m][HEADLINE].mean() for m in (a, b))
        poi = probability_of_improvement(episodes, a, b, boot=boot)
        rows.append({"a": a, "b": b, "question": question, "feasible_%_a": 100.0 * side[a]["feasible"].mean(),
                     "feasible_%_b": 100.0 * side[b]["feasible"].mean(), "feasible_sum_rate_a": rate_a,
                     "feasible_sum_rate_b": rate_b, "ratio": rate_a / rate_b if rate_b else np.nan,
                     "p_a_beats_b": poi.probability, "p_low": poi.low, "p_high": poi.high})
    return pd.DataFrame(rows, columns=columns)
