"""paper_figs/REPORT.md quotes only numbers that the committed outputs under paper_figs/out/ hold (issue 15)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "paper_figs" / "out"
# A number with a decimal point: counts, grid values (M = 4, T = 40) and budgets (300 episodes) are left alone.
DECIMAL = re.compile(r"(?<![\w.])[-−+]?(\d+\.\d+)(?![\w.]*\d)")


def spellings(value: float) -> set[str]:
    """How a table value may be quoted: rounded to 0–4 decimals, as itself or as a percentage of a share."""
    found = set()
    for scaled in (value, 100.0 * value):
        for decimals in range(5):
            found.add(f"{abs(round(scaled, decimals)):.{decimals}f}")
    return found


def quotable() -> set[str]:
    """Every spelling of every number in the committed tables, and every number written in their Markdown."""
    found: set[str] = set()
    for path in OUT.glob("*/*.csv"):
        for value in pd.read_csv(path).select_dtypes("number").to_numpy().ravel():
            if np.isfinite(value):
                found |= spellings(float(value))
    for path in OUT.glob("*/*.md"):
        found |= {m.group(1) for m in DECIMAL.finditer(path.read_text())}
    return found


def test_every_decimal_number_in_the_report_comes_from_a_committed_output():
    report = (ROOT / "paper_figs" / "REPORT.md").read_text()
    numbers = [m.group(1) for m in DECIMAL.finditer(report)]
    assert len(numbers) > 20  # the report answers with numbers
    missing = sorted(set(numbers) - quotable())
    assert not missing, f"REPORT.md quotes numbers no table under paper_figs/out holds: {missing}"


def test_the_number_check_catches_a_stale_number():
    assert "752.6" in spellings(752.64) and "75.3" in spellings(0.7531) and "752.7" not in spellings(752.64)
    assert [m.group(1) for m in DECIMAL.finditer("sca 752.6 bps/Hz, 5.1 %, M = 4, v1.2.3, −3.95 dB")] == \
        ["752.6", "5.1", "3.95"]
