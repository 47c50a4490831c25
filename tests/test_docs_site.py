"""The documentation site's sources (docs/building.md) agree with the package."""

import re
from pathlib import Path

import alignest

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_api_reference_lists_every_curated_name():
    """Every name of ``alignest.__all__`` has an autosummary entry in docs/api/index.md
    (a name added to the curated API without one would be missing from the site)."""
    text = (DOCS / "api" / "index.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^   ([A-Za-z_][A-Za-z0-9_]*)$", text, flags=re.MULTILINE))
    missing = sorted(set(alignest.__all__) - {"__version__"} - listed)
    assert not missing, f"docs/api/index.md does not list {missing}"

