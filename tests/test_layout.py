"""The layout's rules, checked on the tree (docs/DESIGN.md states them).

Each test reads the source as text or as an AST, so a change that breaks a rule fails
here with the offending file and line, not in a later review.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("eha_gym", "baselines", "scripts", "benchmarks")

#: The limits of docs/DESIGN.md ("Sizes").
MAX_LONG_FUNCTIONS = 5
LONG_FUNCTION_LINES = 80
MAX_SCRIPT_LINES = 200
MAX_PRIVATE_REACH_INS = 10


def _sources(*dirs: str) -> list[Path]:
    return sorted(p for d in dirs for p in (ROOT / d).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
    return out


def long_functions(paths: list[Path]) -> list[str]:
    """Functions (and methods) longer than LONG_FUNCTION_LINES, as 'file:line name (n)'."""
    out = []
    for p in paths:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > LONG_FUNCTION_LINES:
                    rel = p.relative_to(ROOT)
                    out.append(f"{rel}:{node.lineno} {node.name} ({n} lines)")
    return out


def private_reach_ins(paths: list[Path]) -> list[str]:
    """Reads ``obj._name`` where obj is not self, cls or super()."""
    out = []
    for p in paths:
        for node in ast.walk(ast.parse(p.read_text())):
            if not isinstance(node, ast.Attribute):
                continue
            name = node.attr
            if not name.startswith("_") or name.startswith("__"):
                continue
            v = node.value
            if isinstance(v, ast.Name) and v.id in ("self", "cls"):
                continue
            if isinstance(v, ast.Call) and getattr(v.func, "id", None) == "super":
                continue
            out.append(f"{p.relative_to(ROOT)}:{node.lineno} {ast.unparse(node)}")
    return out


def test_the_helpers_see_what_they_claim(tmp_path: Path) -> None:
    """The two scanners catch a long function and a reach-in in a file made to have them."""
    f = tmp_path / "m.py"
    body = "\n".join(f"    x{i} = {i}" for i in range(LONG_FUNCTION_LINES))
    f.write_text(f"def f(o):\n{body}\n    return o._secret + self._ok\n")
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        assert long_functions([f]) == [f"m.py:1 f ({LONG_FUNCTION_LINES + 2} lines)"]
        assert private_reach_ins([f]) == ["m.py:82 o._secret"]
    finally:
        ROOT = old


def test_core_imports_neither_gymnasium_nor_baselines() -> None:
    bad = [
        f"{p.relative_to(ROOT)} imports {m}"
        for p in _sources("eha_gym/core")
        for m in _imports(p)
        if m.split(".")[0] in ("gymnasium", "gym", "baselines", "torch")
    ]
    assert not bad, bad


def test_eha_gym_never_imports_baselines() -> None:
    bad = [
        f"{p.relative_to(ROOT)} imports {m}"
        for p in _sources("eha_gym")
        for m in _imports(p)
        if m.split(".")[0] == "baselines"
    ]
    assert not bad, bad


def test_the_core_packages_import_without_torch() -> None:
    code = (
        "import sys, eha_gym, baselines, baselines.optimal, baselines.identification, "
        "baselines.benchmark.jobs; "
        "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


def test_scripts_are_thin() -> None:
    sizes = {
        p.name: len(p.read_text().splitlines()) for p in (ROOT / "scripts").glob("*.py")
    }
    fat = {k: v for k, v in sizes.items() if v > MAX_SCRIPT_LINES}
    assert not fat, f"scripts over {MAX_SCRIPT_LINES} lines: {fat}"


def test_few_long_functions() -> None:
    found = long_functions(_sources(*PACKAGES))
    assert len(found) <= MAX_LONG_FUNCTIONS, "\n".join(found)


def test_few_private_reach_ins() -> None:
    found = private_reach_ins(_sources(*PACKAGES))
    assert len(found) <= MAX_PRIVATE_REACH_INS, "\n".join(found)


@pytest.mark.parametrize("doc", ["README.md", "docs/DESIGN.md"])
def test_docs_name_modules_that_exist(doc: str) -> None:
    """Every ``eha_gym/...py`` or ``baselines/...py`` path a doc names is in the tree."""
    text = (ROOT / doc).read_text()
    paths = set(re.findall(r"\b((?:eha_gym|baselines|scripts)/[\w/]+\.py)\b", text))
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"{doc} names files that do not exist: {missing}"


def test_nothing_refers_outside_the_repository() -> None:
    pattern = re.compile(r"\.\./shared|/work/shared|SEED_NOTES|ROBUST_ADAPTIVE_NOTES")
    files = [
        p
        for p in ROOT.rglob("*")
        if p.is_file()
        and p.suffix in (".py", ".md", ".toml", ".txt", ".yml", ".yaml", ".cfg")
        and not any(part.startswith(".") for part in p.relative_to(ROOT).parts)
        and "CHANGELOG" not in p.name
        and p.name != "test_layout.py"
    ]
    bad = [str(p.relative_to(ROOT)) for p in files if pattern.search(p.read_text())]
    assert not bad, f"files that refer outside the repository: {bad}"
