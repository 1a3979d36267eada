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

#: The limits of docs/DESIGN.md ("Sizes"). The length of a function is ruff's rule
#: (PLR0915, ``max-statements`` in pyproject.toml), not a test.
MAX_SCRIPT_LINES = 200
MAX_MODULE_LINES = 900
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


def module_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the modules of ``package`` it imports (anywhere in its body).

    A name imported from a package resolves to its submodule where there is one.
    """
    paths = {}
    for p in sorted((root / package).rglob("*.py")):
        parts = p.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        paths[".".join(parts)] = p

    def resolve(name: str) -> str | None:
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, p in paths.items():
        pkg = mod if p.name == "__init__.py" else mod.rpartition(".")[0]
        found: set[str] = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for n in names:
                target = resolve(n)
                if target and target != mod and not mod.startswith(target + "."):
                    found.add(target)
        graph[mod] = found
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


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
    """The scanners catch a reach-in and a circle in files made to have them."""
    f = tmp_path / "m.py"
    f.write_text("def f(o):\n    return o._secret + self._ok\n")
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        assert private_reach_ins([f]) == ["m.py:2 o._secret"]
    finally:
        ROOT = old
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import x\n")
    (pkg / "b.py").write_text("def x():\n    from pkg import a\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    graph = module_graph(tmp_path, "pkg")
    assert graph["pkg.c"] == {"pkg.a"}
    assert import_circles(graph) == [["pkg.a", "pkg.b"]]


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


def test_modules_are_small() -> None:
    sizes = {
        str(p.relative_to(ROOT)): len(p.read_text().splitlines())
        for p in _sources("baselines")
    }
    fat = {k: v for k, v in sizes.items() if v > MAX_MODULE_LINES}
    assert not fat, f"modules over {MAX_MODULE_LINES} lines: {fat}"


def test_no_module_of_baselines_imports_in_a_circle() -> None:
    """Imports inside functions count: a deferred import is still a dependency."""
    circles = import_circles(module_graph(ROOT, "baselines"))
    assert not circles, circles


#: Subpackage -> the baselines subpackages it must not import (the layers, bottom up:
#: design, estimation -> control -> common -> rl -> benchmark).
FORBIDDEN = {
    "baselines.design": ("control", "common", "rl", "benchmark"),
    "baselines.estimation": ("design", "control", "common", "rl", "benchmark"),
    "baselines.control": ("common", "rl", "benchmark"),
    "baselines.common": ("rl", "benchmark"),
    "baselines.rl": ("benchmark",),
}


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_the_layers(package: str) -> None:
    graph = module_graph(ROOT, "baselines")
    banned = tuple(f"baselines.{b}" for b in FORBIDDEN[package])
    bad = sorted(
        f"{m} imports {t}"
        for m, targets in graph.items()
        if m == package or m.startswith(package + ".")
        for t in targets
        if t.startswith(banned)
    )
    assert not bad, bad


def test_only_the_scripts_and_tests_import_the_speed_harness() -> None:
    bad = [
        f"{p.relative_to(ROOT)} imports {m}"
        for p in _sources("eha_gym", "baselines")
        for m in _imports(p)
        if m.split(".")[0] == "benchmarks"
    ]
    assert not bad, bad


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
