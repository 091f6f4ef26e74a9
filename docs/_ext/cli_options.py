"""The ``cli-options`` directive: the option table of one ``sb3-psgail`` command, from the CLI's own parser.

The rows come from :func:`sb3_psgail.cli.main.build_parser` (the flags, aliases and ``--no-`` forms ``--help`` shows)
and the command's dataclass in ``COMMANDS`` (each field's ``metadata["help"]``, default, choices and checks), so the
pages cannot drift from the command line. :func:`options_rst` is plain Python, used by ``tests/test_docs.py`` too.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any


def _subparser(command: str) -> argparse.ArgumentParser:
    from sb3_psgail.cli.main import build_parser

    parser = build_parser()
    for action in parser._actions:  # argparse keeps its sub-parsers only here
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    raise KeyError(command)


def _constraints(meta: Any) -> str:
    """The field's checks as text: choices, bounds, even."""
    parts = []
    if "choices" in meta:
        parts.append("one of " + ", ".join(f"``{c}``" for c in meta["choices"]))
    if "min" in meta:
        parts.append(f"{'>' if meta.get('min_open') else '≥'} {meta['min']}")
    if "max" in meta:
        parts.append(f"≤ {meta['max']}")
    if meta.get("even"):
        parts.append("even")
    return "; ".join(parts)


def _cell(text: str) -> str:
    # a list-table cell is one reST paragraph: no newlines, and a lone ``*`` or ``|`` would start markup
    return " ".join(str(text).split()).replace("*", r"\*").replace("|", r"\|")


def option_rows(command: str) -> list[tuple[str, str, str]]:
    """(flags, default, description) of every option of ``sb3-psgail COMMAND``, in ``--help`` order.

    :param command: a key of ``sb3_psgail.cli.main.COMMANDS``
    """
    from sb3_psgail.cli.main import COMMANDS

    fields = {f.name: f for f in dataclasses.fields(COMMANDS[command])}
    rows = []
    for action in _subparser(command)._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        flags = ", ".join(f"``{s}``" for s in action.option_strings) or f"``{action.dest.upper()}`` (positional)"
        field = fields.get(action.dest)
        if field is None:  # --config, --debug: added by the parser, not a dataclass field
            rows.append((flags, "", _cell(action.help or "")))
            continue
        default = "required" if field.default is dataclasses.MISSING else f"``{field.default!r}``"
        text = field.metadata["help"]
        checks = _constraints(field.metadata)
        rows.append((flags, default, _cell(f"{text}{f' ({checks})' if checks else ''}")))
    return rows


def options_rst(command: str) -> str:
    """The option table of ``sb3-psgail COMMAND`` as reST (a ``list-table``).

    :param command: a key of ``sb3_psgail.cli.main.COMMANDS``
    """
    lines = [
        f".. list-table:: ``sb3-psgail {command}`` options",
        "   :header-rows: 1",
        "   :widths: 25 15 60",
        "",
        "   * - option",
        "     - default",
        "     - meaning",
    ]
    for flags, default, text in option_rows(command):
        lines += [f"   * - {flags}", f"     - {default}", f"     - {text}"]
    return "\n".join(lines) + "\n"


def setup(app: Any) -> dict[str, Any]:
    from docutils import nodes
    from docutils.statemachine import StringList
    from sphinx.util.docutils import SphinxDirective

    class CliOptions(SphinxDirective):
        """``.. cli-options:: train``: the option table of that command."""

        required_arguments = 1

        def run(self) -> list[nodes.Node]:
            container = nodes.container()
            source = StringList(options_rst(self.arguments[0]).splitlines(), source=f"cli-options {self.arguments[0]}")
            self.state.nested_parse(source, self.content_offset, container)
            return [*container.children]

    app.add_directive("cli-options", CliOptions)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
