"""Sphinx configuration of the eha-gym documentation site.

Build from the repository root::

    sphinx-build -W --keep-going -b html docs/site docs/_build/html

The env figures are drawn at build time (``make_figures.py``, on ``builder-inited``)
into ``docs/site/_generated/`` (ignored by git), so no figure is committed.
"""

from __future__ import annotations

import importlib.util
import inspect
import sys
from pathlib import Path

SITE = Path(__file__).resolve().parent
ROOT = SITE.parents[1]
# The packages of this checkout, not another install of them.
sys.path.insert(0, str(ROOT))

project = "eha-gym"
author = "eha-gym contributors"
copyright = "2026, eha-gym contributors"  # noqa: A001 (Sphinx's name)
try:
    import eha_gym

    release = eha_gym.__version__
except ImportError:  # pragma: no cover - the build needs the package
    release = "0.1.0"
version = release

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax from the package: equations render offline
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_generated/*.txt", "Thumbs.db", ".DS_Store"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

# API pages: members in source order, type hints in the signature only.
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "show-inheritance": True}
autosummary_generate = False
# numpydoc's class member tables would list every inherited Gymnasium method.
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# Unresolved cross-references (numpy, gymnasium, SB3 types in signatures) are not
# errors: the site has no intersphinx inventory (it builds offline).
nitpicky = False

html_theme = "furo" if importlib.util.find_spec("furo") else "alabaster"
html_title = f"eha-gym {release}"
html_static_path: list[str] = []

#: Docstrings that docutils cannot parse as they stand (each makes the build warn).
#: They are shown verbatim, under a note, instead of being parsed; nothing else is
#: excluded or suppressed. ``tests/test_docs.py`` checks that every entry still names
#: a documented object; remove an entry once its docstring is fixed.
VERBATIM_DOCSTRINGS: dict[str, str] = {
    "baselines.design.pole_placement": (
        "a References section that the text never cites: ``Citation [R...] is not "
        "referenced``, three times"
    ),
    "baselines.identification": (
        "a References section that the text never cites: ``Citation [R...] is not "
        "referenced``, three times"
    ),
}


def qualified_name(obj: object) -> str:
    """Where ``obj`` is defined: ``module.qualname`` (a module: its name)."""
    if inspect.ismodule(obj):
        return obj.__name__
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None)
    return f"{module}.{qualname}" if module and qualname else ""


def _draw_figures(app: object) -> None:
    path = SITE / "make_figures.py"
    spec = importlib.util.spec_from_file_location("make_figures", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(SITE / "_generated")


def _verbatim(
    app: object, what: str, name: str, obj: object, options: object, lines: list[str]
) -> None:
    """Show a docstring of :data:`VERBATIM_DOCSTRINGS` as a literal block."""
    # By the object's own name, whatever name the page documents it under.
    key = qualified_name(obj)
    if key not in VERBATIM_DOCSTRINGS:
        return
    doc = inspect.getdoc(obj) or ""
    lines[:] = [
        ".. note::",
        "",
        "   This docstring is shown verbatim: it does not parse as reStructuredText",
        f"   yet ({VERBATIM_DOCSTRINGS[key]}).",
        "",
        "::",
        "",
        *("    " + line for line in doc.splitlines()),
        "",
    ]


def setup(app: object) -> dict[str, bool]:
    """Draw the figures before reading; show the listed docstrings verbatim."""
    app.connect("builder-inited", _draw_figures)  # type: ignore[attr-defined]
    # After numpydoc (priority 500): replaces its output for the listed objects.
    app.connect("autodoc-process-docstring", _verbatim, priority=900)  # type: ignore[attr-defined]
    return {"parallel_read_safe": True}
