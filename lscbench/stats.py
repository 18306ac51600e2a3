"""The summary table of harness §1, from the rows of episodes.parquet."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

CONSTRAINTS = ("mission_ok", "power_ok", "speed_ok", "sensing_ok", "feasible")


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % (scipy's 25 % trimmed mean)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(stats.trim_mean(values, 0.25)) if values.size else float("nan")


def summary_table(episodes: pd.DataFrame, train_s: dict[str, float]) -> pd.DataFrame:
    """One row per method, in order of appearance.

    Columns: mean and IQM of sum_rate (over runs × episodes), the normalised score against ``random`` and
    ``sca`` when both ran, mean bf_efficiency, mean sensing_snr_db, the percentage of episodes meeting each constraint (collision-free
    included) and all of them, median decide_ms, total training seconds, and the count of failed episodes.
    """
    rows = []
    for method, group in episodes.groupby("method", sort=False):
        ok = group[group["status"] == "ok"]
        row = {
            "method": method + (" (oracle)" if bool(group["oracle"].iloc[0]) else ""),
            "episodes": len(group),
            "sum_rate_mean": ok["sum_rate"].mean(),
            "sum_rate_iqm": iqm(ok["sum_rate"]),
            "bf_efficiency": ok["bf_efficiency"].mean(),
            "sensing_snr_db": ok["sensing_snr_db"].mean(),
            "collision_free_%": 100.0 * float(np.mean(group["n_collisions"] == 0)),
        }
        for name in CONSTRAINTS:
            row[f"{name}_%"] = 100.0 * float(group[name].mean())
        row["decide_ms_median"] = ok["decide_ms"].median()
        row["train_s"] = train_s.get(method, 0.0)
        row["errors"] = int((group["status"] != "ok").sum())
        rows.append(row)
    table = pd.DataFrame(rows)
    means = dict(zip(episodes["method"].unique(), table["sum_rate_mean"]))
    if "random" in means and "sca" in means and means["sca"] != means["random"]:
        lo, hi = means["random"], means["sca"]
        table.insert(4, "score", (table["sum_rate_mean"] - lo) / (hi - lo))
    return table


def to_markdown(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown, numbers to 4 significant digits."""
    header = "| " + " | ".join(table.columns) + " |"
    rule = "|" + "|".join("---" for _ in table.columns) + "|"
    fmt = lambda v: f"{v:.4g}" if isinstance(v, (float, np.floating)) else str(v)  # noqa: E731
    body = ["| " + " | ".join(fmt(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([header, rule, *body]) + "\n"
