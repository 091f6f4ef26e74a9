"""The Sphinx pages keep up with the code: a page per CLI command whose table lists every option, and every top-level
export on the API page. Reads the reST sources only (the build itself runs in CI, ``sphinx-build -W``)."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import re
import sys
from pathlib import Path

import pytest

from sb3_psgail import __all__ as TOP_LEVEL
from sb3_psgail.cli.main import COMMANDS, build_parser

DOCS = Path(__file__).resolve().parents[1] / "docs"
pytestmark = pytest.mark.skipif(not (DOCS / "conf.py").is_file(), reason="docs/ is not part of this installed copy")


@pytest.fixture(scope="module")
def cli_options():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        yield importlib.import_module("cli_options")
    finally:
        sys.path.remove(str(DOCS / "_ext"))


def _flags(command: str) -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    return [s for a in sub._actions if not isinstance(a, argparse._HelpAction) for s in a.option_strings]


def test_every_command_has_a_page_in_the_cli_toctree():
    index = (DOCS / "cli" / "index.rst").read_text()
    listed = re.findall(r"^   (\w+)$", index, re.M)
    assert sorted(listed) == sorted(COMMANDS), f"docs/cli/index.rst lists {listed}, the CLI has {sorted(COMMANDS)}"
    for command in COMMANDS:
        page = DOCS / "cli" / f"{command}.rst"
        assert page.is_file(), f"no docs page {page} for 'sb3-psgail {command}'"
        assert f".. cli-options:: {command}\n" in page.read_text(), f"{page} has no '.. cli-options:: {command}' table"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_option_table_lists_every_flag_with_its_help(cli_options, command):
    table = cli_options.options_rst(command)
    for flag in _flags(command):
        assert f"``{flag}``" in table, f"the docs table of {command} misses {flag}"
    for f in dataclasses.fields(COMMANDS[command]):
        text = " ".join(f.metadata.get("help", "").split())
        assert text, f"{COMMANDS[command].__name__}.{f.name} has no help text to document"
        assert text.replace("*", r"\*").replace("|", r"\|") in table, f"the docs table of {command} misses {f.name}'s help"


def test_api_page_names_every_top_level_export():
    page = (DOCS / "api" / "sb3_psgail.rst").read_text()
    missing = [name for name in TOP_LEVEL if name not in page]
    assert not missing, f"docs/api/sb3_psgail.rst does not mention {missing}"
