"""Sphinx configuration of the sb3-psgail documentation (``python -m sphinx -W -b html docs docs/_build/html``)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent))  # the package of this checkout, also where it is not installed

project = "sb3-psgail"
author = "sb3-psgail developers"
copyright = "sb3-psgail developers"
release = (HERE.parent / "sb3_psgail" / "version.txt").read_text().strip()
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "cli_options",
]

html_theme = "furo"
html_title = f"sb3-psgail {release}"
exclude_patterns = ["_build"]

autodoc_member_order = "bysource"
autodoc_typehints = "description"  # the types beside each :param:, not in a long signature
autodoc_default_options = {"members": True, "show-inheritance": True}
