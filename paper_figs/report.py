"""REPORT.md, rendered from a template whose every measured number is a reference to a generated table (harness §6).

The template is Markdown with three kinds of fields, each between double braces:

- ``{{ quick/summary_base_scenario[method=sca (oracle)].feasible_sum_rate_mean | .1f }}``: the one cell of table
  ``paper_figs/out/quick/summary_base_scenario.csv`` in column ``feasible_sum_rate_mean`` of the row whose
  ``method`` is ``sca (oracle)``. Every filter ``column=value`` narrows the rows; a field whose filters leave no
  row, or more than one, is an error, so a number cannot come from a row the template did not name.
- ``{{ value NAME | FORMAT }}``: a quantity of ``QUANTITIES``, computed from the tables (a count of verdicts, a
  share of two cells).
- ``{{ table NAME }}``: a Markdown table of ``TABLES``, whose cells are the tables' cells.

FORMAT is a Python format spec (``.1f``, ``.3g``, ``+.1f``, ``d``), or ``pct.N``: 100 × the value with N
decimals (a share written as a percentage; the template writes the ``%``). Numbers the template types itself are
grid parameters and budgets (M, T, N, episodes), as the spec allows.
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

FIELD = re.compile(r"\{\{\s*(.+?)\s*\}\}")
CELL = re.compile(r"^(?P<profile>\w+)/(?P<table>\w+)\[(?P<filters>[^\]]*)\]\.(?P<column>.+)$")
FILTERS = re.compile(r",\s*(?=[\w%.]+\s*=)")
"""Where the filters of a field part: at a comma before the next ``column=`` (a value may hold commas)."""
TEMPLATE = Path(__file__).with_name("REPORT.template.md")


class Tables:
    """The generated tables of ``root`` (``paper_figs/out``), read on first use: ``tables["quick/claims"]``."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._cache: dict[str, pd.DataFrame] = {}

    def __getitem__(self, name: str) -> pd.DataFrame:
        if name not in self._cache:
            path = self.root / f"{name}.csv"
            if not path.is_file():
                raise ReportError(f"the report needs {path}, which paper_figs has not written")
            self._cache[name] = pd.read_csv(path)
        return self._cache[name]


class ReportError(ValueError):
    """A template field that names no table, no column or not exactly one row."""


def matches(column: pd.Series, value: str) -> pd.Series:
    """Rows whose cell reads as ``value``: numerically for a numeric column, else as text."""
    if pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_bool_dtype(column):
        return np.isclose(column.astype(float), float(value), rtol=0, atol=1e-12)
    return column.astype(str) == value


def cell(tables: Tables, reference: str) -> float | str:
    """The one cell that ``profile/table[col=value, ...].column`` names."""
    name, row, column = locate(tables, reference)
    return tables[name].at[row, column]


def locate(tables: Tables, reference: str) -> tuple[str, int, str]:
    """Where the one cell that ``profile/table[col=value, ...].column`` names is: (table name, row label,
    column); a ``ReportError`` unless the filters select exactly one row."""
    found = CELL.match(reference)
    if not found:
        raise ReportError(f"{{{{ {reference} }}}}: expected profile/table[column=value, ...].column")
    frame = tables[f"{found['profile']}/{found['table']}"]
    keep = pd.Series(True, index=frame.index)
    for item in filter(None, (part.strip() for part in FILTERS.split(found["filters"]))):
        column, _, value = (piece.strip() for piece in item.partition("="))
        if column not in frame:
            raise ReportError(f"{{{{ {reference} }}}}: no column {column!r} to select on")
        keep &= matches(frame[column], value)
    if found["column"] not in frame:
        raise ReportError(f"{{{{ {reference} }}}}: no column {found['column']!r}")
    rows = frame.index[keep]
    if len(rows) != 1:
        raise ReportError(f"{{{{ {reference} }}}}: the filters select {len(rows)} rows, not one")
    return f"{found['profile']}/{found['table']}", rows[0], found["column"]


def formatted(value, spec: str) -> str:
    """``value`` written with ``spec`` (a format spec, or ``pct.N``); NaN is written '—'."""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    if pd.isna(value):
        return "—"
    if spec.startswith("pct."):
        return f"{100.0 * float(value):.{int(spec[4:])}f}"
    if spec.endswith("d"):
        return format(int(round(float(value))), spec)
    return format(float(value), spec) if spec else f"{value}"


def verdicts(tables: Tables, profile: str, verdict: str) -> int:
    """How many claims of ``profile`` have ``verdict``."""
    return int((tables[f"{profile}/claims"]["verdict"] == verdict).sum())


def sweep_best(tables: Tables, learners: tuple[str, ...], ratio: str) -> float:
    """The best mean feasible sum-rate of ``learners`` at any budget of the experience sweep (``ratio``
    "_of_sca_direct": as a share of ``sca-direct``'s)."""
    frame = tables["quick/experience_sweep"]
    column = "of_sca-direct" if ratio else "feasible_sum_rate_mean"
    return float(frame.loc[frame["method"].isin(learners), column].max())


QUANTITIES: dict[str, Callable[[Tables], float]] = {
    **{f"{profile}_{key}": (lambda t, p=profile, v=verdict: verdicts(t, p, v))
       for profile in ("quick", "paper")
       for key, verdict in (("reproduced", "reproduced"), ("direction_only", "direction only"),
                            ("not_reproduced", "not reproduced"), ("not_measured", "not yet measured"))},
    **{f"{profile}_claims": (lambda t, p=profile: len(t[f"{p}/claims"])) for profile in ("quick", "paper")},
    "quick_grid_beaten": lambda t: int((t["quick/gap_decomposition"]["beats_oracle"]).sum()),
    "quick_grid_paired": lambda t: int((t["quick/gap_decomposition"]["paired"]).sum()),
    **{f"sweep_{group}_best{ratio}": (lambda t, g=members, r=ratio: sweep_best(t, g, r))
       for group, members in (("model_free", ("deeplsc-tuned", "sb3-ppo-shaped", "sb3-sac-shaped")),
                              ("hybrid", ("ppo-hybrid", "td3-hybrid")))
       for ratio in ("", "_of_sca_direct")},
}
"""Named quantities the template may quote, each computed from table cells."""


def markdown_table(frame: pd.DataFrame, columns: dict[str, tuple[str, str]]) -> str:
    """Rows of ``frame`` as Markdown: ``columns`` maps a heading to (source column, format)."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in frame.to_dict("records"):
        lines.append("| " + " | ".join(formatted(row[source], spec) for source, spec in columns.values()) + " |")
    return "\n".join(lines)


BASE_COLUMNS = {
    "method": ("method", ""), "feasible %": ("feasible_%", ".1f"), "collision-free %": ("collision_free_%", ".1f"),
    "sensing met %": ("sensing_ok_%", ".1f"), "mean feasible sum-rate": ("feasible_sum_rate_mean", ".1f"),
    "IQM [95 % CI]": ("iqm_text", ""), "raw mean sum-rate": ("sum_rate_mean", ".1f"),
    "of `sca`": ("of_oracle", "pct.1"), "of `sca-direct`": ("of_sca_direct", "pct.1"),
    "worst UAV–UAV distance [m]": ("min_uav_distance_m", ".2f"), "median decision [ms]": ("decide_ms_median", ".3g"),
    "training per run [s]": ("train_s_per_run", ".4g"),
}


def base_table(tables: Tables, profile: str) -> str:
    """The base scenario's summary at ``profile``, one row per method in the summary's order."""
    frame = tables[f"{profile}/summary_base_scenario"].copy()
    frame["iqm_text"] = [f"{formatted(m, '.1f')} [{formatted(lo, '.1f')}, {formatted(hi, '.1f')}]"
                         for m, lo, hi in zip(frame["feasible_sum_rate_iqm"], frame["iqm_ci_low"],
                                              frame["iqm_ci_high"])]
    frame["train_s_per_run"] = frame["train_s"] / frame["runs"]
    return markdown_table(frame, BASE_COLUMNS)


GRID_CELL = (("feasible_%", ".0f"), ("collision_free_%", ".0f"), ("feasible_sum_rate_mean", ".1f"))
"""A cell of the grid tables: feasible %, collision-free %, mean feasible sum-rate."""


def grid_table(tables: Tables, figure: str, field: str) -> str:
    """Per method, at each value of ``field`` (Fig. 5 or 6's table): feasible %, collision-free % and the mean
    feasible sum-rate."""
    frame = tables[f"quick/{figure}"]
    values = sorted(frame[field].unique())
    methods = list(dict.fromkeys(frame["method"]))
    lines = ["| method | " + " | ".join(f"{field} = {v}" for v in values) + " |", "|---|" + "---|" * len(values)]
    for method in methods:
        rows = frame[frame["method"] == method].set_index(field)
        cells = [" / ".join(formatted(rows.loc[v, column], spec) for column, spec in GRID_CELL) if v in rows.index
                 else "not run" for v in values]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


GAP_COLUMNS = {
    "M": ("n_uavs", "d"), "T": ("n_slots", "d"), "method": ("method", ""), "paired": ("paired", "d"),
    "method infeasible": ("method_infeasible", "d"), "oracle infeasible": ("oracle_infeasible", "d"),
    "lead": ("lead", ".1f"), "flights": ("flights", ".1f"), "beams": ("beams", ".1f"),
    "flights share %": ("flights_share_%", ".1f"), "episodes beating the oracle": ("beats_oracle", "d"),
}


def gap_rows(tables: Tables) -> str:
    """The gap decomposition over the grid, for the methods with paired feasible episodes."""
    frame = tables["quick/gap_decomposition"]
    return markdown_table(frame[frame["paired"] > 0], GAP_COLUMNS)


EXPERIENCE_COLUMNS = {
    "learner": ("method", ""), "simulated episodes": ("budget", "d"), "runs": ("runs", "d"),
    "gradient steps": ("gradient_steps", ".3g"), "training per run [s]": ("train_s_per_run", ".3g"),
    "feasible %": ("feasible_%", ".1f"), "collision-free %": ("collision_free_%", ".1f"),
    "mean feasible sum-rate": ("feasible_sum_rate_mean", ".1f"), "of `sca-direct` %": ("of_sca-direct", "pct.1"),
    "of `apg` at that budget %": ("of_apg", "pct.0"), "raw mean sum-rate": ("raw_sum_rate_mean", ".1f"),
}


def claims_rows(tables: Tables, profile: str) -> str:
    """Every claim of ``profile`` with the paper's number beside ours and the verdict."""
    frame = tables[f"{profile}/claims"]
    columns = {"claim": ("claim", ""), "paper": ("paper", ""), "ours": ("ours", ""), "verdict": ("verdict", "")}
    return markdown_table(frame.assign(ours=frame["ours"].str.replace("|", "/", regex=False)), columns)


TABLES: dict[str, Callable[[Tables], str]] = {
    "quick_base": lambda t: base_table(t, "quick"),
    "paper_base": lambda t: base_table(t, "paper"),
    "vs_n_uavs": lambda t: grid_table(t, "fig5_sum_rate_vs_n_uavs", "n_uavs"),
    "vs_n_slots": lambda t: grid_table(t, "fig6_sum_rate_vs_n_slots", "n_slots"),
    "gaps": gap_rows,
    "experience": lambda t: markdown_table(t["quick/experience_sweep"], EXPERIENCE_COLUMNS),
    "quick_claims": lambda t: claims_rows(t, "quick"),
    "paper_claims": lambda t: claims_rows(t, "paper"),
}
"""Named Markdown tables the template may embed."""


def render(template: str, tables: Tables) -> str:
    """The template with every field replaced (module docstring)."""
    def field(match: re.Match) -> str:
        text, _, spec = (part.strip() for part in match.group(1).partition("|"))
        kind, _, name = text.partition(" ")
        if kind == "table":
            if name not in TABLES:
                raise ReportError(f"{{{{ table {name} }}}}: no such table; known: {', '.join(TABLES)}")
            try:
                return TABLES[name](tables)
            except KeyError as exc:  # a table written before the column existed
                raise ReportError(f"{{{{ table {name} }}}}: its source lacks column {exc}") from None
        if kind == "value":
            if name not in QUANTITIES:
                raise ReportError(f"{{{{ value {name} }}}}: no such quantity; known: {', '.join(QUANTITIES)}")
            return formatted(QUANTITIES[name](tables), spec)
        return formatted(cell(tables, text), spec)

    return FIELD.sub(field, template)


WIDTH = 116
"""Prose lines of the rendered report are filled to this width (fields render shorter or longer than they read)."""


def reflow(text: str, width: int = WIDTH) -> str:
    """Refill the prose of Markdown ``text``: each paragraph, and each item of a bullet list, becomes lines of at
    most ``width`` characters; headings, tables and blank lines are kept as they are."""
    blocks, out = text.split("\n\n"), []
    for block in blocks:
        lines = block.split("\n")
        if not block.strip() or any(line.startswith(("#", "|", "    ", "```")) for line in lines):
            out.append(block)
            continue
        items: list[list[str]] = []
        for line in lines:
            if line.startswith("- ") or not items:
                items.append([line])
            else:
                items[-1].append(line.strip())
        filled = []
        for item in items:
            words = " ".join(part.strip() for part in item)
            bullet = item[0].startswith("- ")
            filled.append(textwrap.fill(words[2:] if bullet else words, width, break_long_words=False,
                                        break_on_hyphens=False, initial_indent="- " if bullet else "",
                                        subsequent_indent="  " if bullet else ""))
        out.append("\n".join(filled))
    return "\n\n".join(out)


def render_report(root: Path, template: Path = TEMPLATE) -> str:
    """REPORT.md from ``template`` and the tables under ``root`` (``paper_figs/out``), its prose refilled."""
    return reflow(render(Path(template).read_text(), Tables(root)))
