"""The paper's tables, and the numbers behind its figures, from the rows of results directories.

Inputs are rows of ``episodes``, ``slots`` and ``curves`` (harness §1) already narrowed to the scenarios of one
figure by ``paper_figs.data.select``. Rates are bps/Hz summed over an episode's slots (``sum_rate``); SNRs dB.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lscbench.harness.stats import Bootstrap, summary_table
from paper_figs.data import ORACLE, methods_present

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


def versus_table(episodes: pd.DataFrame, slots: pd.DataFrame, field: str | None, boot: Bootstrap) -> pd.DataFrame:
    """The harness summary (``lscbench.harness.stats.summary_table``) per value of ``field`` and method, with the DPC
    bound on the oracle's trajectory and each method's mean sum_rate as a fraction of the oracle's
    (``of_oracle``) and of that bound (``of_bound``). ``field`` None: one scenario, no leading column."""
    by = [field] if field else []
    order = {m: i for i, m in enumerate(methods_present(episodes))}
    ordered = episodes.sort_values(by + ["method"], key=lambda s: s.map(order) if s.name == "method" else s,
                                   kind="stable")
    table = summary_table(ordered, {}, by, boot).drop(columns=["train_s"])
    hashes = ordered.drop_duplicates(["scenario_hash", "method"])["scenario_hash"].to_numpy()  # summary_table's order
    bound = oracle_bound(slots)
    table["dpc_bound_oracle"] = [bound.get(h, np.nan) for h in hashes]
    oracle_label = f"{ORACLE} (oracle)"
    oracle_mean = {h: m for h, label, m in zip(hashes, table["method"], table["sum_rate_mean"])
                   if label == oracle_label}
    table["of_oracle"] = [m / oracle_mean.get(h, np.nan) for h, m in zip(hashes, table["sum_rate_mean"])]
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

