"""Statistics of a comparison (harness §1): the summary table, IQM intervals and probability of improvement.

Everything statistical comes from scipy: the IQM is ``scipy.stats.trim_mean``, intervals are
``scipy.stats.bootstrap``, and the probability of improvement is the Mann–Whitney U statistic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

HEADLINE = "feasible_sum_rate"
"""The headline figure of every ranking, ratio and statistic (harness §1): sum_rate where the episode is feasible,
0 where it is not."""
MOVING_WINDOW = 200
"""Training episodes in a moving average of the training records (methods.md §6): the progress display's and the
paper's learning-curve metric."""


def finished_rows(episodes: pd.DataFrame) -> pd.DataFrame:
    """The rows of episodes.parquet whose method finished the episode (``status`` "ok"): the only ones with a
    raw sum-rate, an SNR, distances or a decision time."""
    return episodes[episodes["status"] == "ok"]


def scored_rows(episodes: pd.DataFrame, metric: str = HEADLINE) -> pd.DataFrame:
    """The rows of episodes.parquet on which ``metric`` is defined: every row for the headline (a failed episode
    is infeasible and scores 0 there, harness §1, so failing cannot raise a method's mean), the finished ones
    for any other figure, which a failed episode does not have."""
    return episodes if metric == HEADLINE else finished_rows(episodes)


@dataclass(frozen=True)
class Bootstrap:
    """How intervals are resampled; recorded in meta.json and under the summary table."""

    reps: int = 2000
    """Bootstrap resamples per interval."""
    random_state: int = 0
    """Seed of the resampling generator, so a table is reproducible."""
    confidence: float = 0.95
    """Confidence level of the percentile intervals."""

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.random_state)

    def describe(self) -> str:
        return (f"{100 * self.confidence:g} % percentile bootstrap intervals ({self.reps} resamples, random_state "
                f"{self.random_state}): the IQM's resamples runs and eval episodes independently (the episodes are "
                "shared by all runs, so a resampled episode counts for every resampled run); the probability of "
                "improvement's resamples eval episodes")


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % (scipy's 25 % trimmed mean); NaNs are dropped."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(stats.trim_mean(values, 0.25)) if values.size else float("nan")


def iqm_interval(scores: np.ndarray, boot: Bootstrap = Bootstrap()) -> tuple[float, float]:
    """Bootstrap interval of the IQM of a runs × episodes score matrix.

    scores: (R, E); row r holds run r's scores on the E eval episodes, which every run shares. Runs and episodes
    are resampled independently (a crossed bootstrap through ``scipy.stats.bootstrap``, whose samples here are the
    run and episode indices), so the interval carries both the training-seed and the episode variation; with one
    run only the episodes are resampled. harness §1 names a stratified bootstrap, rliable's, which redraws runs
    within each task and keeps the tasks; here the tasks would be the eval episodes, a random sample of the
    episode distribution rather than a fixed set of games, so they are resampled too (with one run a stratified
    interval would have zero width). Episodes with a NaN score in some run are left out. Returns (low, high):
    NaN where fewer than two episodes remain, and (v, v) where every score is v.
    """
    scores = np.asarray(scores, dtype=float)
    scores = scores[:, np.all(np.isfinite(scores), axis=0)]
    n_runs, n_episodes = scores.shape
    if n_episodes < 2:
        return float("nan"), float("nan")
    if np.all(scores == scores.flat[0]):
        return float(scores.flat[0]), float(scores.flat[0])

    def resampled_iqm(*indices: np.ndarray, axis: int = -1) -> np.ndarray:
        runs = indices[0].astype(int) if n_runs > 1 else np.zeros(indices[-1].shape[:-1] + (1,), int)
        episodes = indices[-1].astype(int)
        picked = scores[runs[..., :, None], episodes[..., None, :]]  # (..., R, E)
        return stats.trim_mean(picked.reshape(*picked.shape[:-2], -1), 0.25, axis=-1)

    samples = (np.arange(n_runs), np.arange(n_episodes)) if n_runs > 1 else (np.arange(n_episodes),)
    result = stats.bootstrap(samples, resampled_iqm, n_resamples=boot.reps, vectorized=True, method="percentile",
                             confidence_level=boot.confidence, rng=boot.rng(), batch=200)
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


@dataclass(frozen=True)
class Improvement:
    """P(X > Y): the probability that a run of method X scores higher than a run of Y on a random eval episode,
    with its interval and the number of eval episodes it averages over."""

    x: str
    y: str
    probability: float
    low: float
    high: float
    episodes: int


def probability_of_improvement(
    episodes: pd.DataFrame, x: str, y: str, metric: str = HEADLINE, boot: Bootstrap = Bootstrap()
) -> Improvement:
    """P(X > Y) as rliable defines it: per eval episode, the Mann–Whitney U of X's runs against Y's runs
    divided by n_x·n_y (ties count one half), averaged over the eval episodes both methods have rows on
    (``scored_rows``: on the headline every row, a failed episode scoring 0; on any other metric the finished ones).

    episodes: rows of episodes.parquet; the episodes of different scenarios are told apart by scenario_hash, so
    a sweep's probability averages over all its scenarios' episodes (select one scenario's rows for one). The
    interval resamples the eval episodes (percentile bootstrap); NaN where fewer than two episodes are shared.
    """
    per_episode = []
    for _, group in scored_rows(episodes, metric).groupby(["scenario_hash", "episode_hash"], sort=True):
        a = group.loc[group["method"] == x, metric].to_numpy(float)
        b = group.loc[group["method"] == y, metric].to_numpy(float)
        if a.size and b.size:
            u = stats.mannwhitneyu(a, b, alternative="two-sided").statistic
            per_episode.append(u / (a.size * b.size))
    values = np.asarray(per_episode)
    if values.size == 0:
        return Improvement(x, y, float("nan"), float("nan"), float("nan"), 0)
    low = high = float("nan")
    if values.size >= 2 and not np.all(values == values[0]):
        result = stats.bootstrap((values,), np.mean, n_resamples=boot.reps, method="percentile",
                                 confidence_level=boot.confidence, rng=boot.rng())
        low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    elif values.size >= 2:
        low = high = float(values[0])
    return Improvement(x, y, float(values.mean()), low, high, int(values.size))


TRAINING_USED = ("train_episodes", "simulated_episodes", "gradient_steps")
"""What a learner's training used (``Method.training_used``), columns of its episode rows and of the summary."""


def normalised_score(value, floor, ceiling):
    """(F − F_random) / (F_oracle − F_random): 0 at the random reference, 1 at the oracle; scalars or arrays."""
    return (value - floor) / (ceiling - floor)


def summary_table(
    episodes: pd.DataFrame,
    train_s: dict[tuple[str, str], float],
    by: list[str] = (),
    boot: Bootstrap = Bootstrap(),
) -> pd.DataFrame:
    """harness §1's summary: one row per scenario × method, the scenarios in order of appearance and, within each,
    the methods by mean feasible sum-rate, highest first, the methods run through the safety layer (``-safe``)
    after the others and ranked apart (methods.md §9), so that a reader sees what the layer buys.

    episodes: rows of episodes.parquet. train_s: total training seconds per (scenario_hash, method). by: the
    scenario columns that tell the swept scenarios apart; they lead the table.
    Columns: the share of episodes feasible and meeting each constraint (collision-free included); the mean and
    IQM of the feasible sum-rate over runs × episodes, a failed episode's 0 included (``scored_rows``), with the
    IQM's bootstrap interval (``iqm_interval``); the mean sum_rate over the finished episodes and over the
    feasible ones; the normalised score (F − F_random) /
    (F_oracle − F_random) of the mean feasible sum-rate F, and F as a share of the oracle's (``of_oracle``), where
    the scenario has both (NaN without an oracle); mean bf_efficiency and sensing_snr_db; the worst UAV–UAV and
    UAV–target distances (m) and the mean number of violations per episode; median decide_ms; total training
    seconds and, for a learner, what its training used (methods.md §9: distinct ``train_episodes``,
    ``simulated_episodes`` and ``gradient_steps``, the mean over its runs; NaN for older units, which lack them);
    the counts of failed episodes and of slots whose solver reported a warning.
    """
    rows = []
    for (scenario_hash, method), group in episodes.groupby(["scenario_hash", "method"], sort=False):
        ok = finished_rows(group)
        feasible = ok[ok["feasible"].astype(bool)]
        low, high = iqm_interval(group.pivot(index="run", columns="episode", values=HEADLINE).to_numpy(), boot)
        row = {name: group[name].iloc[0] for name in by}
        row.update({
            "method": method + (" (oracle)" if bool(group["oracle"].iloc[0]) else ""),
            "episodes": len(group),
            "runs": group["run"].nunique(),
            "feasible_%": 100.0 * float(group["feasible"].mean()),
            "mission_ok_%": 100.0 * float(group["mission_ok"].mean()),
            "sensing_ok_%": 100.0 * float(group["sensing_ok"].mean()),
            "collision_free_%": 100.0 * float(np.mean(group["n_collisions"] == 0)),
            "power_ok_%": 100.0 * float(group["power_ok"].mean()),
            "speed_ok_%": 100.0 * float(group["speed_ok"].mean()),
            "feasible_sum_rate_mean": group[HEADLINE].mean(),
            "feasible_sum_rate_iqm": iqm(group[HEADLINE]),
            "iqm_ci_low": low,
            "iqm_ci_high": high,
            "sum_rate_mean": ok["sum_rate"].mean(),
            "sum_rate_feasible_mean": feasible["sum_rate"].mean(),
            "score": float("nan"),
            "of_oracle": float("nan"),
            "bf_efficiency": ok["bf_efficiency"].mean(),
            "sensing_snr_db": ok["sensing_snr_db"].mean(),
            "min_uav_distance_m": ok["min_uav_distance_m"].min(),
            "min_target_distance_m": ok["min_target_distance_m"].min(),
            "violations_mean": ok["n_collisions"].mean(),
            "decide_ms_median": ok["decide_ms"].median(),
            "train_s": train_s.get((scenario_hash, method), 0.0),
            **{name: group[name].mean() if name in group else float("nan") for name in TRAINING_USED},
        })
        row["errors"] = int((group["status"] != "ok").sum())
        if "solver_warnings" in group:  # slots whose solver said "inaccurate" or failed (older results lack it)
            row["solver_warnings"] = int(group["solver_warnings"].sum())
        row["_scenario"], row["_method"] = scenario_hash, method
        row["_guarded"] = bool(group["safety"].eq(True).any()) if "safety" in group else False  # older units lack it
        rows.append(row)
    table = pd.DataFrame(rows)
    for _, index in table.groupby("_scenario", sort=False).groups.items():
        means = dict(zip(table.loc[index, "_method"], table.loc[index, "feasible_sum_rate_mean"]))
        oracle = [m for m, label in zip(table.loc[index, "_method"], table.loc[index, "method"])
                  if label.endswith(" (oracle)")]
        if oracle:
            table.loc[index, "of_oracle"] = table.loc[index, "feasible_sum_rate_mean"] / means[oracle[0]]
            if "random" in means and means[oracle[0]] != means["random"]:
                table.loc[index, "score"] = normalised_score(table.loc[index, "feasible_sum_rate_mean"],
                                                             means["random"], means[oracle[0]])
    if table["score"].isna().all():
        table = table.drop(columns="score")
    order = {h: i for i, h in enumerate(dict.fromkeys(table["_scenario"]))}
    table = table.assign(_order=table["_scenario"].map(order)).sort_values(
        ["_order", "_guarded", "feasible_sum_rate_mean"], ascending=[True, True, False], kind="stable",
        na_position="last")
    return table.drop(columns=["_scenario", "_method", "_order", "_guarded"]).reset_index(drop=True)


def terminal_table(table: pd.DataFrame, by: list[str] = ()) -> str:
    """The summary's headline columns as fixed-width text for a terminal of 120 columns: the scenario columns
    ``by``, method, feasible %, the mean feasible sum-rate with its IQM and interval, the raw mean, the share of
    the oracle's, median decide_ms, training seconds and a learner's simulated episodes; ``summary.md`` and
    ``summary.csv`` hold every column."""
    def number(value, digits: int = 1) -> str:
        return "—" if pd.isna(value) else f"{value:.{digits}f}"

    header = [*by, "method", "feas %", "feasible rate", "IQM [95 % CI]", "raw", "of oracle", "ms/slot", "train s",
              "sim ep"]
    lines = []
    for row in table.to_dict("records"):
        of = row.get("of_oracle", float("nan"))
        lines.append([*(str(row[name]) for name in by), row["method"], number(row["feasible_%"], 0),
                      number(row["feasible_sum_rate_mean"]),
                      f"{number(row['feasible_sum_rate_iqm'])} [{number(row['iqm_ci_low'])}, "
                      f"{number(row['iqm_ci_high'])}]",
                      number(row["sum_rate_mean"]), "—" if pd.isna(of) else f"{100 * of:.1f} %",
                      number(row["decide_ms_median"], 2), number(row["train_s"], 0),
                      number(row.get("simulated_episodes", float("nan")), 0)])
    widths = [max(len(cells[i]) for cells in [header, *lines]) for i in range(len(header))]
    text_columns = len(by) + 1  # scenario values and the method name read left-aligned

    def render(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if i < text_columns else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()
    return "\n".join([render(header), *map(render, lines)]) + "\n"


def to_markdown(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown, numbers to 4 significant digits."""
    header = "| " + " | ".join(table.columns) + " |"
    rule = "|" + "|".join("---" for _ in table.columns) + "|"
    fmt = lambda v: f"{v:.4g}" if isinstance(v, (float, np.floating)) else str(v)  # noqa: E731
    body = ["| " + " | ".join(fmt(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([header, rule, *body]) + "\n"
