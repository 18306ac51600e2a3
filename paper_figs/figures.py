"""The paper's figures, drawn with matplotlib from tables of recorded results.

Each method keeps one colour, marker and line style in every figure, so the figures also read in greyscale.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from lscbench.files import atomic_write
from lscbench.harness.stats import HEADLINE, scored_rows
from paper_figs.data import DIRECT, ORACLE, methods_present
from paper_figs.tables import moving_average

LABELS = {"deeplsc": "DeepLSC", "deeplsc-cne": "DeepLSC-CNE", "deeplsc-cer": "DeepLSC-CER",
          "deeplsc-w": "DeepLSC-w", "ac2": "AC2", "sca-direct": "SCA, direct flights", "sca": "SCA oracle",
          "apg": "APG", "apg-hybrid": "APG-hybrid", "deeplsc-tuned": "DeepLSC-tuned", "random": "random"}
# Colour-blind-safe colours (Okabe–Ito), each with its own marker and dash so that greyscale prints separate them.
STYLES = {
    "deeplsc": ("#0072B2", "o", "-"), "deeplsc-cne": ("#E69F00", "s", "--"), "deeplsc-cer": ("#009E73", "^", "-."),
    "deeplsc-w": ("#CC79A7", "v", (0, (1, 1))), "ac2": ("#D55E00", "D", (0, (5, 1, 1, 1))),
    "sca-direct": ("#56B4E9", "P", (0, (3, 1, 1, 1, 1, 1))), "sca": ("#000000", "X", "-"),
    "apg": ("#F0E442", "h", (0, (4, 2))), "apg-hybrid": ("#882255", "*", (0, (2, 1, 2, 3))),
    "deeplsc-tuned": ("#332288", "p", (0, (8, 2))), "random": ("0.55", "x", (0, (1, 3))),
}
for _algorithm, _color in (("td3", "#44AA99"), ("sac", "#999933"), ("ppo", "#AA4499"), ("recurrentppo", "#117733")):
    STYLES[f"sb3-{_algorithm}"] = (_color, "1", (0, (3, 3)))
    STYLES[f"sb3-{_algorithm}-shaped"] = (_color, "4", "-")
    STYLES[f"{_algorithm}-hybrid"] = (_color, "2", (0, (1, 2)))  # only td3 and ppo have one
BOUND_STYLE = {"color": "0.45", "linestyle": (0, (6, 2)), "linewidth": 1.6}
BOUND_LABEL = "DPC bound, oracle's trajectory"
RATE_LABEL = "sum-rate over the episode [bps/Hz]"
SYMLOG_LINEAR = 10.0
"""Below this many bps/Hz the rate axes are linear, so that a feasible sum-rate of 0 is drawn (symlog)."""
ZOOM_TAU = 0.15
"""The right edge of the performance profiles' zoomed panel."""


def style(method: str) -> dict:
    """Plot keywords of ``method``: label, colour, marker and line style (grey solid for unknown methods)."""
    color, marker, dash = STYLES.get(method, ("0.3", ".", "-"))
    return {"label": LABELS.get(method, method), "color": color, "marker": marker, "linestyle": dash}


def save(figure: plt.Figure, stem: Path) -> list[Path]:
    """Write ``figure`` as ``stem``.png and ``stem``.pdf (atomically, without a creation date); returns both."""
    paths = []
    for suffix, keywords in ((".png", {"dpi": 150}), (".pdf", {"metadata": {"CreationDate": None}})):
        path = stem.with_suffix(suffix)
        atomic_write(path, lambda tmp, k=keywords, s=suffix: figure.savefig(tmp, format=s[1:], bbox_inches="tight",
                                                                           **k))
        paths.append(path)
    plt.close(figure)
    return paths


def learning_curves(curves: pd.DataFrame, reference: dict[str, float]) -> plt.Figure:
    """Fig. 3: per learner, the moving average of training sum_rate, mean over runs with the range over runs as a
    band; ``reference`` maps labels to eval-mean levels (model-based methods, the bound) drawn as lines.

    curves: rows of curves.parquet for one scenario.
    """
    figure, axes = plt.subplots(figsize=(7.0, 4.4))
    for method in methods_present(curves):
        average = moving_average(curves[curves["method"] == method])
        wide = average.pivot(index="episode", columns="run", values="value")
        kw = style(method)
        axes.plot(wide.index, wide.mean(axis=1), color=kw["color"], linestyle=kw["linestyle"], label=kw["label"],
                  marker=kw["marker"], markevery=max(1, len(wide) // 8), markersize=5)
        axes.fill_between(wide.index, wide.min(axis=1), wide.max(axis=1), color=kw["color"], alpha=0.15,
                          linewidth=0)
    for label, (level, kw) in reference.items():
        axes.axhline(level, label=label, **kw)
    axes.set_xlabel("training episode")
    axes.set_ylabel(f"{RATE_LABEL}\n(200-episode moving average; log scale)")
    axes.set_yscale("log")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8, ncol=2, loc="best")
    return figure


def reference_levels(episodes: pd.DataFrame, bound: float) -> dict[str, tuple[float, dict]]:
    """The model-based methods' mean eval feasible sum-rate and the oracle's DPC bound, as horizontal-line
    specs."""
    levels = {}
    for method in (DIRECT, ORACLE):
        rows = scored_rows(episodes[episodes["method"] == method])
        if len(rows):
            kw = style(method)
            levels[f"{kw['label']} (eval mean, feasible)"] = (rows[HEADLINE].mean(),
                                                    {"color": kw["color"], "linestyle": kw["linestyle"]})
    if np.isfinite(bound):
        levels[f"{BOUND_LABEL} (eval mean)"] = (bound, BOUND_STYLE)
    return levels


def trajectories(slots: pd.DataFrame, uav: int, gbs_xy, start, destination) -> plt.Figure:
    """Fig. 4: UAV ``uav``'s recorded positions under every method on one eval episode, with the GBS, the UAV's
    start and destination and the target's recorded path (x–y plane, m).

    slots: rows of slots.parquet for one scenario, episode and run (one per method and slot).
    """
    figure, axes = plt.subplots(figsize=(6.4, 5.4))
    target = slots[slots["method"] == slots["method"].iloc[0]].sort_values("slot")
    axes.plot(target["target_x"], target["target_y"], color="0.6", linestyle=":", linewidth=2.2,
              label="target path")
    for method in methods_present(slots):
        path = slots[slots["method"] == method].sort_values("slot")
        kw = style(method)
        axes.plot(path[f"u{uav}_x"], path[f"u{uav}_y"], markevery=max(1, len(path) // 10), markersize=5,
                  linewidth=1.4, **kw)
    axes.scatter(*gbs_xy, marker="^", s=140, color="black", label="GBS", zorder=5)
    axes.scatter(*start, marker="o", s=110, facecolors="white", edgecolors="black", label="start", zorder=5)
    axes.scatter(*destination, marker="*", s=220, color="black", label="destination", zorder=5)
    axes.set_xlabel("x [m]")
    axes.set_ylabel("y [m]")
    axes.set_aspect("equal", adjustable="datalim")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8, loc="best")
    return figure


def versus(table: pd.DataFrame, field: str, xlabel: str) -> plt.Figure:
    """Figs. 5 and 6: per method, the IQM of the eval feasible sum-rate against ``field`` with its 95 % bootstrap
    interval, and the DPC bound on the oracle's trajectory.

    table: ``paper_figs.tables.versus_table`` rows.
    """
    figure, axes = plt.subplots(figsize=(6.4, 4.4))
    values = sorted(table[field].unique())
    for label, rows in table.groupby("method", sort=False):
        method = label.removesuffix(" (oracle)")
        rows = rows.set_index(field).reindex(values)  # a value the method lacks breaks its line (NaN)
        # A percentile interval need not contain the IQM itself; matplotlib refuses negative error bars.
        low = (rows["feasible_sum_rate_iqm"] - rows["iqm_ci_low"]).clip(lower=0).fillna(0)
        high = (rows["iqm_ci_high"] - rows["feasible_sum_rate_iqm"]).clip(lower=0).fillna(0)
        axes.errorbar(values, rows["feasible_sum_rate_iqm"], yerr=[low, high], capsize=3, markersize=6, linewidth=1.4,
                      **style(method))
    bound = table.drop_duplicates(field).sort_values(field)
    if bound["dpc_bound_oracle"].notna().any():
        axes.plot(bound[field], bound["dpc_bound_oracle"], label=BOUND_LABEL, marker="_", markersize=12,
                  **BOUND_STYLE)
    axes.set_xticks(values)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(f"feasible {RATE_LABEL}\n(IQM over runs × eval episodes, 95 % interval; symlog)")
    axes.set_yscale("symlog", linthresh=SYMLOG_LINEAR)
    axes.grid(alpha=0.3, which="both")
    axes.legend(fontsize=8, ncol=2, loc="best")
    return figure


def sample_efficiency(table: pd.DataFrame, reference: dict[str, float]) -> plt.Figure:
    """The noise-free policy's mean val sum_rate while it trains, against training episodes (APG: model
    rollouts) and against training wall time; mean over runs, band = range over runs; ``reference`` as in
    ``learning_curves``.

    table: ``paper_figs.tables.sample_efficiency_table`` rows of one scenario.
    """
    figure, axes = plt.subplots(1, 2, figsize=(11.0, 4.4), sharey=True)
    for method in methods_present(table):
        rows = table[table["method"] == method].sort_values("checkpoint")
        kw = style(method)
        for ax, x in zip(axes, ("episodes", "train_wall_s")):
            ax.plot(rows[x], rows["val_sum_rate_mean"], markersize=4, linewidth=1.4, **kw)
            ax.fill_between(rows[x], rows["val_sum_rate_min"], rows["val_sum_rate_max"], color=kw["color"],
                            alpha=0.15, linewidth=0)
    for ax in axes:
        for label, (level, kw) in reference.items():
            ax.axhline(level, label=label, **kw)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_xlabel("training episodes (APG: model rollouts of train episodes)")
    axes[1].set_xlabel("training wall time [s]")
    axes[0].set_ylabel(f"{RATE_LABEL}\n(noise-free policy on the val split; log scale)")
    axes[1].legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.02, 0.5))
    return figure


def experience_sweep(table: pd.DataFrame, levels: dict[str, dict[str, float]]) -> plt.Figure:
    """The experience sweep: each learner's mean eval feasible sum-rate (top) and raw sum-rate (bottom), against
    the budget of simulated episodes (left) and its training wall time per run (right), both on log axes; the
    band is the range of the per-run feasible means. ``levels``: method (``sca-direct``, ``sca``) → {"feasible":
    its mean feasible sum-rate, "raw": its mean sum-rate}, drawn as horizontal lines.

    table: ``paper_figs.tables.experience_table`` rows.
    """
    figure, axes = plt.subplots(2, 2, figsize=(11.0, 8.0), sharey="row")
    for method in methods_present(table):
        rows = table[table["method"] == method].sort_values("budget")
        kw = style(method)
        for column, x in enumerate(("budget", "train_s_per_run")):
            axes[0, column].plot(rows[x], rows["feasible_sum_rate_mean"], markersize=5, linewidth=1.4, **kw)
            axes[0, column].fill_between(rows[x], rows["feasible_sum_rate_run_min"],
                                         rows["feasible_sum_rate_run_max"], color=kw["color"], alpha=0.15,
                                         linewidth=0)
            axes[1, column].plot(rows[x], rows["raw_sum_rate_mean"], markersize=5, linewidth=1.4, **kw)
    for method, level in levels.items():
        kw = style(method)
        for row, score in enumerate(("feasible", "raw")):
            for ax in axes[row]:
                ax.axhline(level[score], color=kw["color"], linestyle=kw["linestyle"], label=f"{kw['label']} (eval mean)")
    for ax in axes.flat:
        ax.set_xscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[1, 0].set_xlabel("simulated episodes in training (over the 300 quick train episodes)")
    axes[1, 1].set_xlabel("training wall time per run [s]")
    axes[0, 0].set_ylabel(f"feasible {RATE_LABEL}\n(eval episodes, mean)")
    axes[1, 0].set_ylabel(f"raw {RATE_LABEL}\n(eval episodes, mean)")
    axes[0, 1].legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.02, 0.0))
    return figure


def performance_profiles(profile: pd.DataFrame, scenarios: dict[str, int]) -> plt.Figure:
    """Performance profiles: per method, the share of its (scenario, run, episode) normalised scores
    (F − F_random) / (F_sca − F_random) of the feasible sum-rate F at least τ; ``scenarios`` gives each method's
    scenario count.

    profile: ``paper_figs.tables.performance_profile`` rows.
    """
    figure, axes = plt.subplots(1, 2, figsize=(11.0, 4.4), sharey=True)
    for method in methods_present(profile):
        rows = profile[profile["method"] == method]
        kw = style(method)
        kw["label"] = f"{kw['label']} ({scenarios[method]} scen.)"
        for ax in axes:
            ax.plot(rows["tau"], rows["share"], markevery=max(1, len(rows) // 6), markersize=5, linewidth=1.4,
                    drawstyle="steps-post", **kw)
    # The right panel zooms into small τ, where the model-free learners' profiles fall.
    for ax, right in zip(axes, (1.0, ZOOM_TAU)):
        ax.set_xlim(0.0, right)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("τ, normalised score (F − F_random) / (F_sca − F_random), F: feasible sum-rate")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("share of (scenario, run, episode) with score ≥ τ")
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    return figure


def rate_against_decision_time(table: pd.DataFrame) -> plt.Figure:
    """Mean eval feasible sum-rate against median decide_ms, one point per method (log x, symlog y).

    table: ``paper_figs.tables.decision_table`` rows of one scenario.
    """
    figure, axes = plt.subplots(figsize=(6.8, 4.6))
    for _, row in table.iterrows():
        kw = style(row["method"])
        kw["label"] = f"{kw['label']} ({row['feasible_%']:.0f} % feasible)"
        axes.plot([row["decide_ms_median"]], [row["feasible_sum_rate_mean"]], linestyle="none", markersize=8,
                  **{k: v for k, v in kw.items() if k != "linestyle"})
    axes.set_xscale("log")
    axes.set_yscale("symlog", linthresh=SYMLOG_LINEAR)
    axes.set_xlabel("median decision time per slot [ms] (log scale)")
    axes.set_ylabel(f"feasible {RATE_LABEL}\n(eval mean; symlog)")
    axes.grid(alpha=0.3, which="both")
    axes.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    return figure


def gap_decomposition(table: pd.DataFrame) -> plt.Figure:
    """Per method of one scenario, the oracle's mean lead on the episodes both played feasibly, split into its
    flights term (what the method's own trajectory gives up in DPC capacity) and its beams term (how far its beams
    fall below that capacity, against the oracle's); each bar names its paired episodes.

    table: ``paper_figs.tables.gap_table`` rows of one scenario.
    """
    rows = table[table["paired"] > 0].reset_index(drop=True)
    figure, axes = plt.subplots(figsize=(7.4, 0.45 * max(len(rows), 1) + 1.8))
    labels = [f"{LABELS.get(r.method, r.method)} ({r.paired} of {r.episodes})" for r in rows.itertuples()]
    y = np.arange(len(rows))
    axes.barh(y, rows["flights"], color="0.75", hatch="..", edgecolor="black", linewidth=0.6,
              label="flights: B(oracle) − B(method)")
    axes.barh(y, rows["beams"], left=rows["flights"], color="#56B4E9", hatch="//", edgecolor="black",
              linewidth=0.6, label="beams: (B − R)(method) − (B − R)(oracle)")
    axes.plot(rows["lead"], y, linestyle="none", marker="|", markersize=16, color="black",
              label="the oracle's lead R(oracle) − R(method)")
    axes.axvline(0.0, color="black", linewidth=0.8)
    axes.set_yticks(y, labels, fontsize=8)
    axes.invert_yaxis()
    axes.set_xlabel("mean over paired feasible episodes [bps/Hz] (B: DPC bound on one's own flights)")
    axes.grid(alpha=0.3, axis="x")
    axes.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2)
    return figure
