"""The simulator's truth is read in one place of the tools: ``tools.scoring``."""

from __future__ import annotations

import ast
from pathlib import Path

TOOLS = Path(__file__).resolve().parents[2] / "tools"


def truth_readers(root: Path = TOOLS) -> list[str]:
    """``file:line`` of every ``.ground_truth`` attribute read outside ``tools/scoring.py``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        if path == root / "scoring.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Attribute) and node.attr == "ground_truth":
                found.append(f"{path.relative_to(root.parent)}:{node.lineno}")
    return found


def test_the_finder_sees_a_reader(tmp_path: Path):
    (tmp_path / "scoring.py").write_text("x = host.ground_truth\n")
    (tmp_path / "cli.py").write_text("def f(wc):\n    return wc.host.ground_truth.instance\n")
    assert truth_readers(tmp_path) == [f"{tmp_path.name}/cli.py:2"]


def test_only_scoring_reads_the_simulated_truth():
    assert truth_readers() == []
