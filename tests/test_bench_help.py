"""Every benchmark's --help teaches: it opens with the bench's whole docstring (what it
measures, how to run it, what its test is), not a first line cut mid-sentence."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BENCHES = sorted(p for p in (REPO / "bench").glob("*.py") if not p.name.startswith("_"))


def words(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize("bench", BENCHES, ids=lambda p: p.name)
def test_a_benchs_help_is_its_whole_docstring(bench):
    doc = ast.get_docstring(ast.parse(bench.read_text()))
    assert doc, f"{bench.name} has no docstring to teach with"
    done = subprocess.run([sys.executable, str(bench), "--help"], capture_output=True, text=True, cwd=REPO,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    # the last paragraph too, and each paragraph's line breaks kept (argparse rewraps otherwise)
    last = doc.strip().split("\n\n")[-1]
    assert words(last) in words(done.stdout), done.stdout
    lines = doc.strip().splitlines()
    assert len(lines) == 1 or lines[1] in done.stdout.splitlines(), done.stdout
