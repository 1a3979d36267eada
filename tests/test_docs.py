"""The documentation site: it builds without a warning, and its pages cannot rot.

- ``sphinx-build -W --keep-going`` on ``docs/site`` (what the index page tells users
  to run) exits 0 with no warning and produces every page and figure.
- Every ```` ```python ```` block of every page runs, in page order, in one namespace
  per page (the tutorials, the env pages' examples, the index's first episode).
- Every env page's Specification table matches the registered env it names, and every
  id of ``eha_gym.ENV_IDS`` has a page.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import eha_gym

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "docs" / "site"
PAGES = sorted(SITE.rglob("*.md"))
TUTORIALS = sorted((SITE / "tutorials").glob("*.md"))
ENV_PAGES = sorted(p for p in (SITE / "envs").glob("eha-*.md"))
BUILD_COMMAND = "sphinx-build -W --keep-going -b html docs/site docs/_build/html"

_FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def python_blocks(path: Path) -> list[tuple[int, str]]:
    """``(line of the fence, code)`` of every ```` ```python ```` block of a page."""
    text = path.read_text()
    return [
        (text.count("\n", 0, m.start()) + 1, m.group(1)) for m in _FENCE.finditer(text)
    ]


def run_page(path: Path) -> dict[str, object]:
    """Run the page's Python blocks in order in one namespace; return it."""
    namespace: dict[str, object] = {"__name__": f"docs_page_{path.stem}"}
    for line, code in python_blocks(path):
        # Pad so that a traceback points at the page's own line numbers.
        exec(compile("\n" * line + code, str(path), "exec"), namespace)  # noqa: S102
    return namespace


def _rel(path: Path) -> str:
    return str(path.relative_to(SITE))


# ---------------------------------------------------------------- code blocks


def test_python_blocks_parser_finds_blocks_and_lines(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "# T\n\n```python\nx = 1\n```\n\ntext\n\n```bash\nls\n```\n\n"
        "```python\ny = x + 1\n```\n"
    )
    assert python_blocks(page) == [(3, "x = 1\n"), (13, "y = x + 1\n")]
    assert run_page(page)["y"] == 2
    bad = tmp_path / "bad.md"
    bad.write_text("```python\nx = 1\n\nraise RuntimeError('line 4')\n```\n")
    with pytest.raises(RuntimeError) as info:
        run_page(bad)
    assert info.traceback[-1].lineno + 1 == 4  # pytest's lineno is 0-based


@pytest.mark.parametrize("page", TUTORIALS, ids=_rel)
def test_tutorial_has_code(page):
    # A page whose fences are mistyped (```Python, ```py) would run nothing.
    if page.name == "index.md":
        return
    blocks = python_blocks(page)
    assert len(blocks) >= 2, f"{page} has {len(blocks)} python blocks"
    for _, code in blocks:
        ast.parse(code)


@pytest.mark.parametrize("page", [p for p in PAGES if python_blocks(p)], ids=_rel)
def test_page_code_runs(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # any file a page writes lands here
    run_page(page)


def test_every_tutorial_is_run():
    names = {p.stem for p in TUTORIALS}
    assert {"evaluate", "train", "scenario", "cluster"} <= names
    ran = {p.stem for p in PAGES if p.parent.name == "tutorials" and python_blocks(p)}
    assert ran == names - {"index"}


# ---------------------------------------------------------------- env pages


def spec_table(path: Path) -> dict[str, str]:
    """Rows of the page's ``## Specification`` table, code spans unwrapped."""
    text = path.read_text()
    start = text.index("## Specification")
    rows: dict[str, str] = {}
    for line in text[start:].splitlines()[1:]:
        if line.startswith("## "):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or set(cells[0]) <= {"-", ""}:
            continue
        value = cells[1]
        m = re.fullmatch(r"`([^`]*)`(.*)", value)
        rows[cells[0]] = m.group(1) if m else value
    return rows


def test_every_env_id_has_a_page():
    pages = {p.stem for p in ENV_PAGES}
    missing = sorted(i for i in eha_gym.ENV_IDS if i.lower() not in pages)
    assert not missing, (
        f"no page for {missing}: add docs/site/envs/<id in lower case>.md "
        "(copy eha-physical-v1.md and keep its Specification table)"
    )
    for page in ENV_PAGES:
        assert spec_table(page)["Id"] in eha_gym.ENV_IDS, page


@pytest.mark.parametrize("page", ENV_PAGES, ids=_rel)
def test_env_page_matches_registry(page):
    rows = spec_table(page)
    env_id = rows["Id"]
    assert page.stem == env_id.lower()
    spec = gym.spec(env_id)
    assert rows["Entry point"] == spec.entry_point
    vector = rows["Vector entry point"]
    if spec.vector_entry_point is None:
        assert vector.startswith("none"), vector
    else:
        assert vector == spec.vector_entry_point
    # Parsed as Python literals, so quoting and spacing do not matter.
    assert ast.literal_eval(rows["Registered kwargs"]) == spec.kwargs
    env = gym.make(env_id)
    try:
        assert rows["Action space"] == str(env.action_space)
        assert rows["Observation space"] == str(env.observation_space)
        assert int(rows["Max episode steps"].split()[0]) == env.unwrapped.max_steps
        assert float(rows["Sampling time"].split()[0]) == env.unwrapped.dt
        assert f'gym.make("{env_id}")' in rows["Import"]
    finally:
        env.close()
    text = page.read_text()
    assert f"/_generated/{env_id}.png" in text, "the page shows its built figure"
    assert "## Version history" in text


def test_spec_table_parser_reads_code_spans(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "## Specification\n\n| | |\n|---|---|\n| Id | `X-v0` |\n"
        "| Max episode steps | 10 (note) |\n\n## Next\n| Id | `Y` |\n"
    )
    assert spec_table(page) == {"Id": "X-v0", "Max episode steps": "10 (note)"}


# ---------------------------------------------------------------- the build


def _conf():
    spec = importlib.util.spec_from_file_location("docs_site_conf", SITE / "conf.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_verbatim_docstrings_name_real_objects():
    # Each entry is a docstring the lead still has to fix; a stale entry (the object
    # moved or was renamed) would silently stop applying, so it must resolve.
    conf = _conf()
    for name in conf.VERBATIM_DOCSTRINGS:
        try:
            obj: object = importlib.import_module(name)
        except ImportError:
            obj = _object(name)
        assert conf.qualified_name(obj) == name


def test_verbatim_docstrings_still_warn(tmp_path):
    # The converse: once a listed docstring is fixed, its entry must go (or it would
    # stay verbatim for good). Build each listed object alone, without the verbatim
    # hook, with the site's docstring extensions; each must still warn.
    conf = _conf()
    names = sorted(conf.VERBATIM_DOCSTRINGS)
    (tmp_path / "conf.py").write_text(
        'extensions = ["numpydoc", "sphinx.ext.autodoc", "sphinx.ext.mathjax"]\n'
        f"numpydoc_show_class_members = {conf.numpydoc_show_class_members!r}\n"
        f"numpydoc_xref_param_type = {conf.numpydoc_xref_param_type!r}\n"
    )
    pages = []
    for i, name in enumerate(names):
        try:
            importlib.import_module(name)
            directive = f".. automodule:: {name}\n   :no-members:"
        except ImportError:
            directive = f".. autoclass:: {name}\n   :no-members:"
            if not isinstance(_object(name), type):
                directive = f".. autofunction:: {name}"
        (tmp_path / f"p{i}.rst").write_text(f"P{i}\n==\n\n{directive}\n")
        pages.append(f"p{i}")
    toc = "\n".join(f"   {p}" for p in pages)
    (tmp_path / "index.rst").write_text(f"X\n=\n\n.. toctree::\n\n{toc}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-b", "html", "-q"]
        + [str(tmp_path), str(tmp_path / "_build")],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "WARNING" in ln or "ERROR" in ln]
    fixed = [
        name
        for i, name in enumerate(names)
        if not any(f"docstring of {name}:" in ln or f"p{i}.rst:" in ln for ln in lines)
    ]
    assert not fixed, f"parse cleanly now, remove from VERBATIM_DOCSTRINGS: {fixed}"


def _object(name: str) -> object:
    module_name, _, attr = name.rpartition(".")
    return getattr(importlib.import_module(module_name), attr)


@pytest.fixture(scope="module")
def built_site(tmp_path_factory):
    out = tmp_path_factory.mktemp("html")
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q"]
        + ["docs/site", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    return out, proc


def test_site_builds_without_warnings(built_site):
    out, proc = built_site
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert "WARNING" not in log and "ERROR" not in log, log
    for page in PAGES + sorted(SITE.rglob("*.rst")):
        html = out / page.relative_to(SITE).with_suffix(".html")
        assert html.is_file(), html


def test_equations_render_offline(built_site):
    out, _ = built_site
    page = (out / "envs" / "eha-v0.html").read_text()
    scripts = re.findall(r'<script[^>]*src="([^"]*mathjax[^"]*)"', page, re.I)
    assert scripts, "the page loads no MathJax"
    assert not any(src.startswith(("http:", "https:", "//")) for src in scripts), (
        scripts
    )
    for src in scripts:
        assert (out / "envs" / src.split("?")[0]).resolve().is_file(), src


def test_site_has_figures_and_api(built_site):
    out, proc = built_site
    assert proc.returncode == 0
    for env_id in eha_gym.ENV_IDS:
        png = out / "_images" / f"{env_id}.png"
        assert png.is_file(), png
        assert 5_000 < png.stat().st_size < 100_000, png
    for name in ("tracking.png", "estimates.png", "cost_ratio.png"):
        assert (out / "_images" / name).is_file()
    api = {p.stem: p.read_text() for p in (out / "api").glob("*.html")}
    # autodoc found the objects (an import failure would leave the pages empty).
    for page, obj in [
        ("eha_gym", "eha_gym.EHAEnv"),
        ("eha_gym", "eha_gym.vector_env.EHAVectorEnv"),
        ("controllers", "baselines.control.self_tuning.SelfTuningController"),
        ("estimation", "baselines.estimation.rls.RecursiveLeastSquares"),
        ("evaluation", "baselines.evaluation.rollout"),
        ("optimal", "baselines.optimal.clairvoyant_optimum"),
        ("identification", "baselines.identification.fit_arx"),
        ("rl", "baselines.rl.load_agent"),
    ]:
        assert f'id="{obj}"' in api[page], (page, obj)


def test_index_gives_the_commands():
    index = (SITE / "index.md").read_text()
    assert 'pip install -e ".[docs]"' in index
    assert BUILD_COMMAND in index
    assert "docs/_build/" in (ROOT / ".gitignore").read_text().splitlines()


def test_pages_stay_inside_the_repository():
    for page in PAGES + sorted(SITE.rglob("*.rst")) + sorted(SITE.glob("*.py")):
        text = page.read_text()
        assert "shared/" not in text and "/work/" not in text, page
        # Relative links and images resolve to files of this checkout.
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
            if target.startswith(("http:", "https:", "/_generated/")):
                continue
            resolved = (page.parent / target).resolve()
            assert resolved.is_file(), (page, target)
            assert ROOT in resolved.parents, (page, target)
