"""MkDocs hook: reference tables built from the code that defines them.

A page asks for a table with a marker on a line of its own, ``<!-- generated: NAME -->``:

- ``cli``: every subcommand of ``swarm`` and its arguments, walked from ``swarm.cli._parser()``;
- ``scenario-keys``: every scenario key, from ``swarm.scenario.key_reference()``;
- ``metrics``: the keys of ``metrics.json``, from the fields of ``swarm.FlightMetrics``.

A marker whose source is missing fails the build with a message naming it.
"""

from __future__ import annotations

import argparse
import dataclasses
import html
import re
import typing
from collections.abc import Callable, Iterable

from mkdocs.exceptions import PluginError

MARKER = re.compile(r"^<!--\s*generated:\s*([a-z-]+)\s*-->\s*$", re.MULTILINE)


def cell(text: object) -> str:
    """One table cell: HTML-escaped, on one line, with the table's pipe escaped."""
    s = " ".join(str(text).split())
    return html.escape(s, quote=False).replace("|", "&#124;")


def code(text: object) -> str:
    """A cell in code type (backticks cannot hold a pipe inside a table, so use <code>)."""
    s = " ".join(str(text).split())
    return "<code>" + cell(s) + "</code>" if s else ""


def table(header: Iterable[str], rows: Iterable[Iterable[str]]) -> str:
    """A Markdown table from a header and rows of already formatted cells."""
    head = list(header)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


# -- the command line ------------------------------------------------------------------

def _argument(action: argparse.Action) -> str:
    if action.option_strings:
        name = ", ".join(action.option_strings)
        if action.nargs != 0:
            meta = action.metavar or (("{" + ",".join(map(str, action.choices)) + "}") if action.choices
                                      else action.dest.upper())
            name += f" {meta}"
        return name
    if action.choices:
        return "{" + ",".join(map(str, action.choices)) + "}"
    return action.metavar or action.dest.upper()


def _default(action: argparse.Action) -> str:
    d = action.default
    if d is None or d is False or d == argparse.SUPPRESS or action.nargs == 0:
        return ""
    return str(d)


def cli_reference(parser: argparse.ArgumentParser) -> str:
    """One section per subcommand: its help line and a table of its arguments."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        raise PluginError("generated: cli: swarm.cli._parser() has no subcommands")
    out = []
    top = [a for a in parser._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]
    if top:
        out.append("### `swarm`\n\n" + cell(parser.description or "") + "\n")
        out.append(table(["option", "default", "what"],
                         ([code(_argument(a)), code(_default(a)), cell(a.help or "")] for a in top)))
    helps = {c.dest: c.help or "" for c in subs[0]._choices_actions}
    for name, sub in subs[0].choices.items():
        args = [a for a in sub._actions if not isinstance(a, argparse._HelpAction)]
        out.append(f"### `swarm {name}`\n\n{cell(helps.get(name, ''))}\n")
        if args:
            out.append(table(["argument", "default", "what"],
                             ([code(_argument(a)), code(_default(a)), cell(a.help or "")] for a in args)))
        else:
            out.append("No arguments.")
    return "\n\n".join(out)


def _cli() -> str:
    from swarm.cli import _parser
    return cli_reference(_parser())


# -- the scenario keys -----------------------------------------------------------------

def scenario_key_table(entries: Iterable[object]) -> str:
    """A table of scenario keys from objects with ``key, type, default, range, meaning``."""
    rows = []
    for e in entries:
        rows.append([code(e.key), cell(e.type), code(e.default), cell(e.range), cell(e.meaning)])
    if not rows:
        raise PluginError("generated: scenario-keys: swarm.scenario.key_reference() returned no keys")
    return table(["key", "type", "default", "range", "meaning"], rows)


def _scenario_keys() -> str:
    from swarm import scenario
    ref = getattr(scenario, "key_reference", None)
    if ref is None:
        raise PluginError("generated: scenario-keys: swarm.scenario.key_reference() does not exist; "
                          "the scenario-file page needs it for its key table")
    return scenario_key_table(ref())


# -- the metrics -----------------------------------------------------------------------

def _type_name(tp: object) -> str:
    """``tuple[swarm.world.records.Contact, ...]`` as ``tuple[Contact, ...]``."""
    if isinstance(tp, type):
        return tp.__name__
    return re.sub(r"\b(?:[A-Za-z_]\w*\.)+([A-Za-z_]\w*)", r"\1", str(tp))


def metrics_table(cls: type) -> str:
    """A table of a dataclass's fields: name, type and ``metadata["doc"]``."""
    if not dataclasses.is_dataclass(cls):
        raise PluginError(f"generated: metrics: {cls!r} is not a dataclass")
    try:
        hints = typing.get_type_hints(cls)
    except (NameError, TypeError):   # a forward reference that does not resolve: keep the annotation's text
        hints = {}
    rows = []
    for f in dataclasses.fields(cls):
        doc = f.metadata.get("doc")
        if not doc:
            raise PluginError(f"generated: metrics: field {cls.__name__}.{f.name} has no metadata['doc']")
        rows.append([code(f.name), code(_type_name(hints.get(f.name, f.type))), cell(doc)])
    return table(["key", "type", "meaning"], rows)


def _metrics() -> str:
    import swarm
    cls = getattr(swarm, "FlightMetrics", None)
    if cls is None:
        raise PluginError("generated: metrics: swarm.FlightMetrics does not exist; "
                          "the metrics page needs it for its key table")
    return metrics_table(cls)


GENERATORS: dict[str, Callable[[], str]] = {"cli": _cli, "scenario-keys": _scenario_keys, "metrics": _metrics}


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Replace each ``<!-- generated: NAME -->`` line with its table."""
    def sub(m: re.Match) -> str:
        name = m.group(1)
        if name not in GENERATORS:
            raise PluginError(f"{page.file.src_path}: unknown generated table {name!r} "
                              f"(known: {', '.join(GENERATORS)})")
        return GENERATORS[name]()
    return MARKER.sub(sub, markdown)
