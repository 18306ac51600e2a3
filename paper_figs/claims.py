"""The quantitative claims of the paper's §V, each set against what the results measure.

The paper claims its sum-rates while its schemes meet the constraints, so every rate claim is judged on the
feasible sum-rate (harness §1: an episode's sum_rate where it keeps every constraint, 0 where it breaks one), and
each claim's ``ours`` also gives the raw sum-rates for context. Rates are eval-episode means (bps/Hz over an
episode) over runs × episodes. A difference counts as
measured when the probability of improvement (``lscbench.harness.stats.probability_of_improvement``) has a 95 %
interval that excludes ½. Verdicts:

- ``reproduced``: the measured difference has the paper's direction, and its size is within a factor of 2 of
  the paper's (for relative claims) or the stated pattern holds at every point (for the others), each of its
  differences clearly measured: a rise pairs eval episode i at one grid value with episode i at the next. A gap's
  growth is the one comparison of means alone, between two ends that must each be clearly ordered;
- ``direction only``: the paper's direction, clearly measured, but a size outside that factor;
- ``not reproduced``: the opposite direction, no clear difference, or the pattern fails;
- ``not yet measured``: the results lack a method or a scenario the claim needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lscbench.harness.stats import HEADLINE, Bootstrap, Improvement, probability_of_improvement, scored_rows

REPRODUCED, DIRECTION, NOT_REPRODUCED, UNMEASURED = "reproduced", "direction only", "not reproduced", \
    "not yet measured"

# The paper's §V numbers (Table II in dB; rate claims relative, or absolute in bps/Hz).
PAPER_SENSING_DB = {"deeplsc": 1.12, "deeplsc-cne": 1.24, "deeplsc-cer": 1.03, "deeplsc-w": 1.12, "ac2": 0.86}
PAPER_RELATIVE = (  # (better, worse, paper's gain of better over worse, a lower bound only?, the paper's wording)
    ("deeplsc-cne", "deeplsc", 0.1114, False, "CNE +11.14 % over DeepLSC"),
    ("deeplsc", "ac2", 1 / (1 - 0.2273) - 1, True, "AC2 −22.73 % against DeepLSC (at least)"),
    ("deeplsc-cer", "ac2", 0.1588, False, "CER +15.88 % over AC2"),
    ("deeplsc", "deeplsc-cer", 0.1168, False, "DeepLSC +11.68 % over CER"),
)
PAPER_W_EXTRA_EPISODES = 1.306
"""DeepLSC-w needs 130.6 % more episodes to converge than DeepLSC, -CNE and -CER."""
PAPER_GAPS = (  # (field, better, worse, {value: paper's gap in bps/Hz})
    ("n_uavs", "deeplsc", "deeplsc-cer", {2: 14.43, 5: 21.42}),
    ("n_slots", "deeplsc", "deeplsc-cer", {40: 18.42, 70: 39.56}),
    ("n_slots", "deeplsc", "ac2", {40: 40.03, 70: 76.63}),
)
CHECK, CROSS = True, False
PAPER_TABLE_III = {  # method: (sensing met at M = 2, 3, 4, 5), (mission met at M = 2 … 5)
    "deeplsc": ((CHECK,) * 4, (CHECK,) * 4),
    "deeplsc-cne": ((CHECK,) * 4, (CROSS,) * 4),
    "deeplsc-cer": ((CHECK, CHECK, CHECK, CROSS), (CHECK,) * 4),
    "deeplsc-w": ((CHECK,) * 4, (CHECK,) * 4),
    "ac2": ((CHECK, CHECK, CROSS, CROSS), (CHECK,) * 4),
}
PAPER_TABLE_IV = {  # method: (sensing met at T = 40, 50, 60, 70), (mission met)
    "deeplsc": ((CHECK,) * 4, (CHECK,) * 4),
    "deeplsc-cne": ((CHECK,) * 4, (CROSS,) * 4),
    "deeplsc-cer": ((CHECK,) * 4, (CHECK,) * 4),
    "deeplsc-w": ((CHECK,) * 4, (CHECK,) * 4),
    "ac2": ((CROSS,) * 4, (CHECK,) * 4),
}
GRIDS = {"n_uavs": (2, 3, 4, 5), "n_slots": (40, 50, 60, 70)}


@dataclass(frozen=True)
class Claim:
    """One row of the claims table."""

    claim: str
    paper: str
    ours: str
    verdict: str


def mean_rate(episodes: pd.DataFrame, method: str, metric: str = HEADLINE) -> float:
    """Mean eval ``metric`` (the feasible sum-rate unless named) of ``method`` over its runs × episodes (NaN if
    it has none): on the headline every episode, a failed one scoring 0; on any other metric the finished ones
    (``scored_rows``)."""
    rows = scored_rows(episodes[episodes["method"] == method], metric)
    return float(rows[metric].mean()) if len(rows) else float("nan")


def relative_gain(better: float, worse: float) -> float:
    """better / worse − 1; where ``worse`` scores 0 (its episodes all broke a constraint), 0 for a tie at 0 and
    +inf for any better score."""
    if worse > 0:
        return better / worse - 1
    return 0.0 if better == 0 else float("inf")


def raw_text(episodes: pd.DataFrame, *names: str) -> str:
    """'raw a vs b bps/Hz': the methods' mean sum_rate whatever constraints they broke, for context."""
    return "raw " + " vs ".join(f"{mean_rate(episodes, m, 'sum_rate'):.2f}" for m in names) + " bps/Hz"


def clearly(episodes: pd.DataFrame, better: str, worse: str, boot: Bootstrap) -> tuple[int, str]:
    """+1 if ``better`` beats ``worse`` clearly, −1 if it clearly loses, 0 if unclear; and P(better > worse)."""
    poi = probability_of_improvement(episodes, better, worse, boot=boot)
    text = f"P({better} > {worse}) = {poi.probability:.2f} [{poi.low:.2f}, {poi.high:.2f}]"
    return improvement_sign(poi), text


def improvement_sign(poi: Improvement) -> int:
    """+1 if the 95 % interval of P(X > Y) lies above ½, −1 if below, 0 if it holds ½ (or is NaN)."""
    return 1 if poi.low > 0.5 else -1 if poi.high < 0.5 else 0


def rise(episodes: pd.DataFrame, field: str, low, high, boot: Bootstrap) -> Improvement:
    """P(feasible sum-rate at ``field`` = ``high`` > at ``low``) over one method's rows, eval episode i of one
    scenario paired with episode i of the other.

    The pairing is sound on both sweeps: over M the pairs share their target path (system-model.md §8); over T
    they are independent draws, which a pairing by index leaves unbiased."""
    points = episodes[episodes[field].isin((low, high))]
    paired = points.assign(method=np.where(points[field] == high, "high", "low"), scenario_hash="",
                           episode_hash=points["episode"].astype(str))
    return probability_of_improvement(paired, "high", "low", boot=boot)


def relative_claims(episodes: pd.DataFrame, runs: str, boot: Bootstrap) -> list[Claim]:
    """The four relative sum-rate claims of §V-B on the base scenario's eval episodes."""
    claims = []
    for better, worse, paper, at_least, wording in PAPER_RELATIVE:
        a, b = mean_rate(episodes, better), mean_rate(episodes, worse)
        if not (np.isfinite(a) and np.isfinite(b)):
            claims.append(Claim(wording, f"{paper:+.2%}", "—", UNMEASURED))
            continue
        gain = relative_gain(a, b)
        direction, text = clearly(episodes, better, worse, boot)
        if direction > 0 and gain > 0:  # the runs' ordering and the means must both agree with the paper
            verdict = REPRODUCED if 0.5 <= gain / paper and (at_least or gain / paper <= 2) else DIRECTION
        else:
            verdict = NOT_REPRODUCED
        claims.append(Claim(wording, f"{better} over {worse}: {paper:+.2%}",
                            f"{gain:+.2%} ({a:.2f} vs {b:.2f} bps/Hz feasible, {raw_text(episodes, better, worse)};"
                            f" {text}; {runs})", verdict))
    return claims


def convergence_claim(convergence: pd.DataFrame, runs: str) -> Claim:
    """DeepLSC-w's extra episodes to converge, against the mean of DeepLSC, -CNE and -CER."""
    wording = "DeepLSC-w needs 130.6 % more episodes to converge"
    by = convergence.set_index("method")["converged_episode_mean"] if len(convergence) else pd.Series(dtype=float)
    others = [m for m in ("deeplsc", "deeplsc-cne", "deeplsc-cer") if m in by]
    if "deeplsc-w" not in by or not others:
        return Claim(wording, f"{PAPER_W_EXTRA_EPISODES:+.1%}", "—", UNMEASURED)
    reference = float(by[others].mean())
    if reference > 0:
        extra = by["deeplsc-w"] / reference - 1
    else:
        extra = 0.0 if by["deeplsc-w"] == 0 else float("inf")
    if extra > 0:
        verdict = REPRODUCED if 0.5 <= extra / PAPER_W_EXTRA_EPISODES <= 2 else DIRECTION
    else:
        verdict = NOT_REPRODUCED
    return Claim(wording, f"{PAPER_W_EXTRA_EPISODES:+.1%}",
                 f"{extra:+.1%} (episode {by['deeplsc-w']:.0f} against {reference:.0f} for {', '.join(others)};"
                 f" {runs})", verdict)


def sensing_claims(sensing: pd.DataFrame, snr_min_db: float, runs: str) -> list[Claim]:
    """Table II: per scheme, whether the average sensing SNR meets Γ_min as in the paper."""
    claims = []
    by = sensing.set_index("method")
    for method, paper in PAPER_SENSING_DB.items():
        wording = f"Table II {method}: average sensing SNR"
        if method not in by.index:
            claims.append(Claim(wording, f"{paper:.2f} dB", "—", UNMEASURED))
            continue
        ours = by.loc[method, "eval_sensing_snr_db"]
        train = by.loc[method, "train_last_window_snr_db"]
        if not np.isfinite(ours):  # every eval episode of the method failed
            claims.append(Claim(wording, f"{paper:.2f} dB", "—", UNMEASURED))
            continue
        agrees = (ours >= snr_min_db) == (paper >= snr_min_db) and abs(ours - paper) <= 0.5
        claims.append(Claim(wording, f"{paper:.2f} dB (Γ_min {snr_min_db:g} dB)",
                            f"{ours:.2f} dB eval; {train:.2f} dB over the last ≤ 200 training episodes ({runs})",
                            REPRODUCED if agrees else NOT_REPRODUCED))
    return claims


def grid_claims(constraints: pd.DataFrame, field: str, paper: dict, name: str, runs: str) -> list[Claim]:
    """Tables III/IV: per scheme, the ✓/× cells that agree with the paper's, over the values measured."""
    claims = []
    values = GRIDS[field]
    for method, (sensing, mission) in paper.items():
        rows = constraints[constraints["method"] == method]
        agree, measured = 0, 0
        for constraint, expected in (("sensing", sensing), ("mission", mission)):
            cells = rows[rows["constraint"] == constraint].set_index(field)["met"]
            for value, want in zip(values, expected):
                if value in cells.index:
                    measured += 1
                    agree += int(bool(cells[value]) == want)
        wording = f"{name} {method}: sensing and mission ✓/× at {field} = {', '.join(map(str, values))}"
        if measured == 0:
            claims.append(Claim(wording, _cells(sensing, mission), "—", UNMEASURED))
            continue
        ours = rows.pivot(index="constraint", columns=field, values="met")
        text = " / ".join("".join(("✓" if ours.loc[c, v] else "×") if v in ours.columns else "?" for v in values)
                          for c in ("sensing", "mission"))
        verdict = REPRODUCED if agree == measured == 2 * len(values) else \
            UNMEASURED if measured < 2 * len(values) and agree == measured else NOT_REPRODUCED
        claims.append(Claim(wording, _cells(sensing, mission), f"{text}: {agree} of {measured} cells agree ({runs})",
                            verdict))
    return claims


def _cells(sensing, mission) -> str:
    return " / ".join("".join("✓" if v else "×" for v in cells) for cells in (sensing, mission))


def gap_claims(episodes: pd.DataFrame, field: str, runs: str, boot: Bootstrap) -> list[Claim]:
    """The sum-rate gaps of §V-C/D: the gap (bps/Hz of feasible sum-rate) between two schemes at the grid's ends,
    and that it grows."""
    claims = []
    for gap_field, better, worse, paper in PAPER_GAPS:
        if gap_field != field:
            continue
        wording = f"gap {better} − {worse} grows with {field}"
        paper_text = ", ".join(f"{v} bps/Hz at {field}={k}" for k, v in paper.items())
        measured = {}
        for value in paper:
            rows = episodes[episodes[field] == value]
            a, b = mean_rate(rows, better), mean_rate(rows, worse)
            if np.isfinite(a) and np.isfinite(b):
                measured[value] = (a - b, clearly(rows, better, worse, boot)[0])
        if len(measured) < len(paper):
            # A measured end where the worse scheme is clearly ahead already contradicts the paper's gap.
            wrong_way = any(direction < 0 for _, direction in measured.values())
            claims.append(Claim(wording, paper_text, "; ".join(f"{g:.2f} at {field}={k}" for k, (g, _) in
                                                               measured.items()) or "—",
                                NOT_REPRODUCED if wrong_way else UNMEASURED))
            continue
        (low_value, (low_gap, low_dir)), (high_value, (high_gap, high_dir)) = sorted(measured.items())
        holds = low_dir > 0 and high_dir > 0 and high_gap > low_gap
        claims.append(Claim(wording, paper_text, f"{low_gap:.2f} bps/Hz at {field}={low_value}, {high_gap:.2f} at "
                                                 f"{field}={high_value} ({runs})", REPRODUCED if holds else
                            NOT_REPRODUCED))
    return claims


def every_point_claim(episodes: pd.DataFrame, runs: str, boot: Bootstrap) -> list[Claim]:
    """§V-D: DeepLSC beats DeepLSC-CER, clearly and by more than 11.68 %, at every T of the grid."""
    wording, paper = "DeepLSC > CER by more than 11.68 % at every T", 0.1168
    gains, clear = {}, {}
    for value in GRIDS["n_slots"]:
        rows = episodes[episodes["n_slots"] == value]
        a, b = mean_rate(rows, "deeplsc"), mean_rate(rows, "deeplsc-cer")
        if np.isfinite(a) and np.isfinite(b):
            gains[value] = relative_gain(a, b)
            clear[value] = clearly(rows, "deeplsc", "deeplsc-cer", boot)[0] > 0
    text = ", ".join(f"{g:+.1%}{'' if clear[v] else ' (unclear)'} at T={v}" for v, g in gains.items()) or "—"
    if any(g <= paper or not clear[v] for v, g in gains.items()):
        verdict = NOT_REPRODUCED
    else:
        verdict = REPRODUCED if len(gains) == len(GRIDS["n_slots"]) else UNMEASURED
    return [Claim(wording, f"> {paper:+.2%} at T = 40 … 70", f"{text} ({runs})" if gains else text, verdict)]


def monotone_claims(episodes: pd.DataFrame, field: str, runs: str, boot: Bootstrap) -> list[Claim]:
    """§V-C/D: every scheme's sum-rate rises with ``field`` over the paper's grid: each step between measured
    values must be a clear rise (``rise``), as the module's rule asks of every difference."""
    claims = []
    for method in PAPER_SENSING_DB:
        rows = scored_rows(episodes[episodes["method"] == method])
        means = rows.groupby(field)[HEADLINE].mean().reindex(GRIDS[field])
        wording = f"{method}: sum-rate rises with {field}"
        text = ", ".join("—" if np.isnan(v) else f"{v:.1f}" for v in means) + f" at {field} = " + \
            ", ".join(map(str, GRIDS[field]))
        measured = [value for value in GRIDS[field] if np.isfinite(means[value])]  # in grid order
        steps = [rise(rows, field, low, high, boot) for low, high in zip(measured, measured[1:])]
        if steps:
            text += "; P(rise) per step " + ", ".join(f"{p.probability:.2f} [{p.low:.2f}, {p.high:.2f}]"
                                                      for p in steps)
        if any(improvement_sign(p) <= 0 for p in steps):  # a fall, or a step the runs cannot tell from none
            verdict = NOT_REPRODUCED
        else:
            verdict = UNMEASURED if means.isna().any() else REPRODUCED
        claims.append(Claim(wording, "rises", f"{text} ({runs})" if measured else text, verdict))
    return claims


def claims_table(claims: list[Claim]) -> pd.DataFrame:
    """The claims as a table (one row each)."""
    return pd.DataFrame([vars(c) for c in claims], columns=["claim", "paper", "ours", "verdict"])
