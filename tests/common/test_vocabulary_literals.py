"""Roles and outcomes are spelled once, in common/wire/vocabulary.py: library code says
``Role.LEARNER`` and ``Outcome.REACHED``, never ``"learner"`` or ``"reached"``.

A string literal compares equal to the enum member (both are ``StrEnum``), so a literal
works until the vocabulary changes, and then silently stops matching. This test reads every
library module's syntax tree and fails on a string constant that is a role's or an
outcome's value outside the vocabulary module. Docstrings are prose and may name them;
a line may carry ``# vocabulary: <why>`` where the same word means something else (the
"actor" network of actor-critic). Metric paths (``"learner/updates"``) are other strings.
"""

from __future__ import annotations

import ast
from pathlib import Path

from scenaug.common.wire.vocabulary import Outcome, Role

ROOT = Path(__file__).resolve().parents[2]
HOME = ROOT / "common" / "wire" / "vocabulary.py"
WORDS = {r.value: "Role" for r in Role} | {o.value: "Outcome" for o in Outcome}


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring constants: a body's first string, and the string after an assignment."""
    found: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            for i, stmt in enumerate(node.body):
                if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str):
                    if i == 0 or isinstance(node.body[i - 1], (ast.Assign, ast.AnnAssign)):
                        found.add(id(stmt.value))
    return found


def vocabulary_literals(path: Path) -> list[str]:
    """``path:line: "word" (use Role.WORD)`` for each role or outcome literal in ``path``."""
    text = path.read_text()
    tree, lines = ast.parse(text), text.splitlines()
    docs = _docstrings(tree)
    out = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in WORDS):
            continue
        if id(node) in docs or "# vocabulary:" in lines[node.lineno - 1]:
            continue
        enum = WORDS[node.value]
        out.append(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name}:{node.lineno}: {node.value!r} (use {enum}.{node.value.upper()})")
    return sorted(out)


def library_modules() -> list[Path]:
    return [p for d in ("common", "actors", "learner", "deploy") for p in sorted((ROOT / d).rglob("*.py")) if p != HOME]


def test_no_role_or_outcome_literal_outside_the_vocabulary() -> None:
    modules = library_modules()
    assert len(modules) > 100
    found = [hit for p in modules for hit in vocabulary_literals(p)]
    assert not found, "spell these through common/wire/vocabulary.py:\n" + "\n".join(found)


def test_the_check_sees_a_literal_and_spares_a_docstring(tmp_path: Path) -> None:
    module = tmp_path / "probe.py"
    module.write_text('"""Reports "reached"."""\n\nDONE = "reached"\nNET = "actor"  # vocabulary: a network\n')
    assert vocabulary_literals(module) == ["probe.py:3: 'reached' (use Outcome.REACHED)"]
