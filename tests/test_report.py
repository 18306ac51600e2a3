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


def paragraphs(text: str) -> list[str]:
    """``text``'s blocks between blank lines (a rendered table is one block, as its field is)."""
    return re.split(r"\n\s*\n", text.strip())


def cell_fields(template: str) -> list[str]:
    """The distinct cell references of ``template``'s fields, in order."""
    references = (m.group(1).partition("|")[0].strip() for m in report.FIELD.finditer(template))
    return list(dict.fromkeys(r for r in references if report.CELL.match(r)))


def test_a_changed_cell_changes_the_paragraphs_that_quote_it_and_no_other():
    """Twelve cell fields of the template, chosen at random: set the cell each names to a value no table holds, and
    the re-rendered report changes in every paragraph whose template quotes that reference, and elsewhere only
    where a table or a computed value may read the same cell."""
    template = report.TEMPLATE.read_text()
    blocks = paragraphs(template)
    before = paragraphs(rendered())
    assert len(before) == len(blocks)  # rendering and refilling keep the paragraphs, so they pair up
    derived = {i for i, block in enumerate(blocks) if re.search(r"\{\{\s*(table|value) ", block)}
    fields = cell_fields(template)
    assert len(fields) > 60
    for reference in np.random.default_rng(20261221).choice(fields, size=12, replace=False):
        tables = report.Tables(OUT)
        name, row, column = report.locate(tables, reference)
        frame = tables[name].astype({column: object})
        frame.at[row, column] = 987654.25 if pd.api.types.is_numeric_dtype(tables[name][column]) else "CHANGED"
        tables._cache[name] = frame
        after = paragraphs(report.reflow(report.render(template, tables)))
        changed = {i for i, (a, b) in enumerate(zip(before, after)) if a != b}
        quoting = {i for i, block in enumerate(blocks) if reference in block}
        assert quoting <= changed <= quoting | derived, reference


def test_a_changed_table_cell_changes_the_report_where_it_is_quoted(tmp_path):
    """A field reads the cell it names from the CSV files: change one cell of a committed table and the rendered
    report changes in the paragraphs that quote it, and only there."""
    for profile in ("quick", "paper"):
        (tmp_path / profile).mkdir()
        for path in (OUT / profile).glob("*.csv"):
            (tmp_path / profile / path.name).write_bytes(path.read_bytes())
    summary = pd.read_csv(tmp_path / "quick" / "summary_base_scenario.csv")
    row = summary.index[summary["method"] == "sca (oracle)"][0]
    summary.loc[row, "feasible_sum_rate_mean"] = 123456.0
    summary.to_csv(tmp_path / "quick" / "summary_base_scenario.csv", index=False)
    before, after = paragraphs(rendered()), paragraphs(report.render_report(tmp_path))
    changed = [b for a, b in zip(before, after) if a != b]
    assert changed and all("123456.0" in block for block in changed)
    assert not any("123456.0" in block for block in before)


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
