"""Statistics of a comparison (harness §1): the summary table, IQM intervals and probability of improvement.

Everything statistical comes from scipy: the IQM is ``scipy.stats.trim_mean``, intervals are
``scipy.stats.bootstrap``, and the probability of improvement is the Mann–Whitney U statistic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

CONSTRAINTS = ("mission_ok", "power_ok", "speed_ok", "sensing_ok", "feasible")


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
    run only the episodes are resampled. Episodes that some run failed (NaN) are left out. Returns (low, high):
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
    episodes: pd.DataFrame, x: str, y: str, metric: str = "sum_rate", boot: Bootstrap = Bootstrap()
) -> Improvement:
    """P(X > Y) as rliable defines it: per eval episode, the Mann–Whitney U of X's runs against Y's runs
    divided by n_x·n_y (ties count one half), averaged over the episodes both methods finished.

    episodes: rows of episodes.parquet; the episodes of different scenarios are told apart by scenario_hash, so
    a sweep's probability averages over all its scenarios' episodes (select one scenario's rows for one). The
    interval resamples the eval episodes (percentile bootstrap); NaN where fewer than two episodes are shared.
    """
    ok = episodes[episodes["status"] == "ok"]
    per_episode = []
    for _, group in ok.groupby(["scenario_hash", "episode_hash"], sort=True):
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


def summary_table(
    episodes: pd.DataFrame,
    train_s: dict[tuple[str, str], float],
    by: list[str] = (),
    boot: Bootstrap = Bootstrap(),
) -> pd.DataFrame:
    """One row per scenario × method, in order of appearance.

    episodes: rows of episodes.parquet. train_s: total training seconds per (scenario_hash, method). by: the
    scenario columns that tell the swept scenarios apart; they lead the table.
    Columns: mean and IQM of sum_rate over runs × episodes with the IQM's bootstrap interval
    (``iqm_interval``), the normalised score (sum_rate − random) / (sca − random) of the scenario when both ran,
    mean bf_efficiency and sensing_snr_db, the percentage of episodes meeting each constraint (collision-free
    included) and all of them, median decide_ms, total training seconds, the count of failed episodes, and of
    slots whose solver reported a warning (``solver_warnings``).
    """
    rows = []
    for (scenario_hash, method), group in episodes.groupby(["scenario_hash", "method"], sort=False):
        ok = group[group["status"] == "ok"]
        low, high = iqm_interval(group.pivot(index="run", columns="episode", values="sum_rate").to_numpy(), boot)
        row = {name: group[name].iloc[0] for name in by}
        row.update({
            "method": method + (" (oracle)" if bool(group["oracle"].iloc[0]) else ""),
            "episodes": len(group),
            "sum_rate_mean": ok["sum_rate"].mean(),
            "sum_rate_iqm": iqm(ok["sum_rate"]),
            "iqm_ci_low": low,
            "iqm_ci_high": high,
            "score": float("nan"),
            "bf_efficiency": ok["bf_efficiency"].mean(),
            "sensing_snr_db": ok["sensing_snr_db"].mean(),
            "collision_free_%": 100.0 * float(np.mean(group["n_collisions"] == 0)),
        })
        for name in CONSTRAINTS:
            row[f"{name}_%"] = 100.0 * float(group[name].mean())
        row["decide_ms_median"] = ok["decide_ms"].median()
        row["train_s"] = train_s.get((scenario_hash, method), 0.0)
        row["errors"] = int((group["status"] != "ok").sum())
        if "solver_warnings" in group:  # slots whose solver said "inaccurate" or failed (older results lack it)
            row["solver_warnings"] = int(group["solver_warnings"].sum())
        row["_scenario"], row["_method"] = scenario_hash, method
        rows.append(row)
    table = pd.DataFrame(rows)
    for _, index in table.groupby("_scenario", sort=False).groups.items():
        means = dict(zip(table.loc[index, "_method"], table.loc[index, "sum_rate_mean"]))
        if "random" in means and "sca" in means and means["sca"] != means["random"]:
            table.loc[index, "score"] = (table.loc[index, "sum_rate_mean"] - means["random"]) / (
                means["sca"] - means["random"])
    if table["score"].isna().all():
        table = table.drop(columns="score")
    return table.drop(columns=["_scenario", "_method"])


def to_markdown(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown, numbers to 4 significant digits."""
    header = "| " + " | ".join(table.columns) + " |"
    rule = "|" + "|".join("---" for _ in table.columns) + "|"
    fmt = lambda v: f"{v:.4g}" if isinstance(v, (float, np.floating)) else str(v)  # noqa: E731
    body = ["| " + " | ".join(fmt(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([header, rule, *body]) + "\n"
