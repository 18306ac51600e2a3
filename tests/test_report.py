"""paper_figs/REPORT.md is rendered from its template and the committed tables, never typed (harness §6)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from paper_figs import report

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "paper_figs" / "out"
COMMITTED = ROOT / "paper_figs" / "REPORT.md"
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?![\w.]*\d)")
TYPED = {"0", "1", "2", "3", "4", "5", "6", "10", "16", "20", "40", "50", "60", "70", "95", "100", "300", "3000", "5000", "30000",
         "300000"}
"""The numbers the template may type itself: grid parameters (N, M, T, D_min), run counts, budgets and the
intervals' confidence level (harness §6).
Section numbers and spec sections are matched with their '§'."""


def rendered() -> str:
    return report.render_report(OUT)


def test_the_committed_report_is_its_template_rendered_from_the_committed_tables():
    assert rendered() == COMMITTED.read_text()


def test_the_template_types_no_measured_number():
    template = report.TEMPLATE.read_text()
    prose = re.sub(r"§\s*[\dIVX.–]+|Fig\. \d|Table[s]? [IVX]+( and [IVX]+)?|\b\d+-episode|eq\. \d+", " ",
                   report.FIELD.sub(" ", template))
    typed = {m.group(0).lstrip("+-") for m in NUMBER.finditer(prose)}
    assert typed <= TYPED, f"the template types numbers that no field renders: {sorted(typed - TYPED)}"
    assert len(report.FIELD.findall(template)) > 60  # the report answers with numbers, all of them fields


def bumped(text: str, start: int, end: int) -> str:
    """``text`` with the number at [start, end) changed by one unit in its last digit."""
    number = text[start:end]
    last = int(number[-1])
    return text[:start] + number[:-1] + str(last - 1 if last == 9 else last + 1) + text[end:]


def test_every_number_changed_by_one_in_its_last_digit_is_caught():
    """Twenty numbers of the committed report, chosen at random, each changed by one unit in its last digit: the
    byte comparison with the re-rendered report must catch every one, at the place it was made."""
    text, fresh = COMMITTED.read_text(), rendered()
    numbers = [m.span() for m in NUMBER.finditer(text)]
    assert len(numbers) > 200
    rng = np.random.default_rng(20261217)
    for index in rng.choice(len(numbers), size=20, replace=False):
        start, end = numbers[index]
        changed = bumped(text, start, end)
        assert changed != fresh
        first = next(i for i, (a, b) in enumerate(zip(changed, fresh)) if a != b)
        assert start <= first < end


def test_a_changed_table_cell_changes_the_report_where_it_is_quoted(tmp_path):
    """A field reads the cell it names: change one cell of a committed table and the rendered report changes,
    and only there."""
    for profile in ("quick", "paper"):
        (tmp_path / profile).mkdir()
        for path in (OUT / profile).glob("*.csv"):
            (tmp_path / profile / path.name).write_bytes(path.read_bytes())
    summary = pd.read_csv(tmp_path / "quick" / "summary_base_scenario.csv")
    row = summary.index[summary["method"] == "sca (oracle)"][0]
    summary.loc[row, "feasible_sum_rate_mean"] = 123456.0
    summary.to_csv(tmp_path / "quick" / "summary_base_scenario.csv", index=False)
    before, after = rendered(), report.render_report(tmp_path)
    assert before != after and "123456.0" in after and "123456.0" not in before


@pytest.mark.parametrize("field, message", [
    ("quick/summary_base_scenario[method=nobody].feasible_%", "select 0 rows"),
    ("quick/summary_base_scenario[].feasible_%", "rows, not one"),
    ("quick/summary_base_scenario[method=apg].no_such_column", "no column 'no_such_column'"),
    ("quick/no_such_table[method=apg].feasible_%", "no_such_table.csv"),
    ("value no_such_quantity", "no such quantity"),
])
def test_a_field_that_names_no_single_cell_is_an_error(field, message):
    with pytest.raises(report.ReportError, match=re.escape(message)):
        report.render("{{ " + field + " | .1f }}", report.Tables(OUT))
