"""Sphinx configuration of the bench's documentation site (MyST Markdown, numpydoc).

Build it with ``bash scripts/docs.sh`` (warnings are errors; the doctests run too).
"""

from __future__ import annotations

import pkgutil
import sys
import types
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

project = "PMSM HIL bench over CAN"
author = "the pmsm-hil-bench authors"
copyright = "2026, the pmsm-hil-bench authors"  # noqa: A001 (Sphinx's name)

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.doctest",
]
# no sphinx.ext.viewcode: a highlighted copy of every module's source cost ~15 % of the build
# (the source is in the repository, and each object's module is named on its page)
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "figures/comparison.md", "dashboard.txt"]

myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

autosummary_generate = True


def _packages(*names: str) -> list[str]:
    """Every package (not plain module) under ``names``: the API template gives each a page."""
    found = list(names)
    for name in names:
        module = __import__(name)
        found += [m.name for m in pkgutil.walk_packages(module.__path__, name + ".") if m.ispkg]
    return found


autosummary_context = {"packages": _packages("hil", "firmware_model")}
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"
autodoc_mock_imports: list[str] = []
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

# the pages' {doctest} blocks run in the docs build; the docstrings' examples need their
# module's names and run under pytest --doctest-modules (scripts/docs.sh runs both)
doctest_test_doctest_blocks = ""
doctest_global_setup = f"import os\nos.chdir({str(ROOT)!r})"

html_theme = "furo"
html_title = project
html_static_path: list[str] = []
templates_path = ["_templates"]


def _skip_generic_aliases(*event: object) -> bool | None:
    """Skip ``tuple[...]`` type aliases: autodoc takes them for classes and fails on them."""
    _app, _what, _name, obj, _skip, _options = event
    if isinstance(obj, types.GenericAlias):
        return True
    return None


def setup(app: Any) -> None:
    """Register the hooks above."""
    app.connect("autodoc-skip-member", _skip_generic_aliases)
