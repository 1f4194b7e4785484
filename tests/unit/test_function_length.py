"""No function or method of firmware_py, sim_bridge or gcs_scripts is longer than MAX_LINES.

A function is counted from its `def` (decorators excluded) to its last line, docstring,
comments and blank lines included; a nested function counts in its own right and in the
function around it. A long function is split into named steps, a long closure-laden
coroutine into a class with a method per task (firmware_py/autopilot.py).
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("firmware_py", "sim_bridge", "gcs_scripts")
MAX_LINES = 80


def long_functions(root: Path = ROOT, limit: int = MAX_LINES) -> list[tuple[int, str]]:
    """(lines, 'path:line name') of every function longer than limit, longest first."""
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > limit:
                        found.append((lines, f"{path.relative_to(root)}:{node.lineno} {node.name}"))
    return sorted(found, reverse=True)


def test_no_function_is_longer_than_the_limit():
    too_long = long_functions()
    assert not too_long, f"functions over {MAX_LINES} lines:\n" + "\n".join(
        f"  {lines} lines  {where}" for lines, where in too_long)


def test_the_count_sees_functions_methods_and_coroutines():
    counted = {where.split()[-1] for _, where in long_functions(limit=0)}
    assert {"main", "__init__", "datagram_received", "_serve"} <= counted     # _serve: async def
