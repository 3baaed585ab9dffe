"""The field tables of the docs (``| `name` | default | meaning |``), for tests that keep the
documented defaults equal to the schema's."""

from __future__ import annotations

import json
import re
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs"
_ROW = re.compile(r"^\| `(\w+)` \| `?([^|`]+?)`? \|", flags=re.M)


def documented_defaults(doc: str) -> dict[str, object]:
    """{field: default} of every table row of ``docs/DOC`` whose default cell is a JSON value
    (a described default, e.g. "1..replicates" or "(required)", is left out). A field in two
    tables keeps its last row."""
    out = {}
    for name, cell in _ROW.findall((DOCS / doc).read_text()):
        try:
            out[name] = json.loads(cell.strip())
        except json.JSONDecodeError:
            out.pop(name, None)
    return out
