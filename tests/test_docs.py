"""The documentation a clone holds: README.md and docs/ link only to files inside the repository, and the README's
table of methods names every registered method."""

import fnmatch
import re
from pathlib import Path

import pytest

from lscbench import methods

from conftest import ROOT

DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
             ROOT / "examples" / "plugin-method" / "README.md"]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def relative_links(path: Path) -> list[str]:
    """The Markdown link targets of ``path`` that are not URLs or anchors within the page."""
    targets = LINK.findall(path.read_text())
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t) and not t.startswith("#")]


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves_inside_the_repository(document):
    for target in relative_links(document):
        resolved = (document.parent / target.split("#")[0]).resolve()
        assert resolved.is_relative_to(ROOT), f"{document.name}: {target} points outside the repository"
        assert resolved.exists(), f"{document.name}: {target} does not exist"


def test_the_link_check_catches_a_link_outside_or_missing(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("[spec](../shared/spec/harness.md) [web](https://example.org) [here](#top) [gone](nope.md)")
    assert relative_links(page) == ["../shared/spec/harness.md", "nope.md"]


def test_the_readme_table_names_every_registered_method():
    readme = (ROOT / "README.md").read_text()
    table = readme[readme.index("## The methods"):]
    table = table[:table.index("\n## ")]
    cells = [cell for row in re.findall(r"^\| (.+?) \|", table, flags=re.M) for cell in row.split(", ")]
    patterns = [cell.strip("`") for cell in cells if cell.startswith("`")]
    for name in methods.names():
        if name.endswith("-safe"):
            assert "<method>-safe" in patterns
            continue
        assert any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns), f"{name} is not in the README's table"
