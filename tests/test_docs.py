"""The documentation: the site builds with --strict, the README stays a short guide, the docs carry
no history, and the names and tables they show are the code's."""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))

HISTORY = re.compile(
    r"\bissue\s+#?\d+"
    r"|\bprevious\s+commit"
    r"|\blast\s+session"
    r"|\b(?:jan|feb|mar|apr|may|jun|jul|aug|sep|oct|nov|dec)[a-z]*\.?\s+(?:\d{1,2},?\s+)?(?:19|20)\d{2}\b"
    r"|\b\d{1,2}\s+(?:jan|feb|mar|apr|may|jun|jul|aug|sep|oct|nov|dec)[a-z]*\s+(?:19|20)\d{2}\b"
    r"|\b(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|\d+(?:st|nd|rd|th))\s+round\b"
    r"|\bround\s+\d+\b",
    re.IGNORECASE)


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks_generated", ROOT / "docs" / "hooks" / "generated.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_site_builds_with_strict_so_a_broken_link_or_missing_page_fails(tmp_path):
    for name in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        pytest.importorskip(name, reason="the docs tools: pip install -e '.[docs]'")
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", "mkdocs.yml", "-d", str(site)],
                          check=False, cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert proc.returncode == 0, proc.stderr[-4000:]
    for page in ("index.html", "scenarios/index.html", "planner/index.html", "cli/index.html",
                 "metrics/index.html", "api/index.html", "development/index.html"):
        assert (site / page).is_file(), page
    cli = (site / "cli" / "index.html").read_text()
    assert "swarm sweep" in cli and "--vary" in cli and "<!-- generated" not in cli


def test_readme_is_a_guide_of_at_most_15_kb():
    assert README.stat().st_size <= 15 * 1024, f"README.md is {README.stat().st_size} bytes"


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_readme_and_docs_hold_no_history(path):
    text = path.read_text(encoding="utf-8")
    found = [m.group(0) for m in HISTORY.finditer(text)]
    assert not found, f"{path.name}: history markers {found}"


def test_the_history_check_catches_what_it_is_for():
    for text in ("as issue 13 found", "the previous commit's renderer", "last session 66x",
                 "Results (December 2026)", "16 December 2026", "the fourth round", "round 3"):
        assert HISTORY.search(text), text
    for text in ("agree to rounding", "round geoms", "the 2026 scenario key", "an issue with the slit"):
        assert not HISTORY.search(text), text


def test_readme_links_point_at_files_that_exist():
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text(encoding="utf-8"))
    local = [link for link in links if "://" not in link]
    assert "renders/demo.gif" in local and "docs/cli.md" in local
    missing = [link for link in local if not (ROOT / link).exists()]
    assert not missing, missing


def test_readme_command_table_has_every_subcommand_and_option():
    import argparse

    from swarm.cli import _parser

    text = README.read_text(encoding="utf-8")
    table = text[text.index("## Commands"):]
    table = table[:table.index("\n## ", 1)]
    subs = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        rows = [line for line in table.splitlines() if line.startswith(f"| `swarm {name}")]
        assert rows, f"swarm {name} missing from the README's command table"
        for action in sub._actions:
            if action.option_strings and not isinstance(action, argparse._HelpAction):
                assert any(opt in rows[0] for opt in action.option_strings), f"swarm {name} {action.option_strings}"


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def test_every_swarm_name_the_docs_give_exists():
    names = set()
    for path in [README, *PAGES]:
        names |= set(re.findall(r"`(swarm(?:\.[A-Za-z_][A-Za-z0-9_]*)+)(?:\(\))?`", path.read_text(encoding="utf-8")))
    assert "swarm.planning.formation.follower_matrix" in names
    missing = sorted(n for n in names if not _resolves(n))
    assert not missing, missing


def test_the_scenario_key_table_renders_the_contract_and_escapes_cells():
    hooks = _hooks()
    entries = [SimpleNamespace(key="world.corridor.wall[i].x", type="float", default="", range="inside the corridor",
                               meaning="m, the wall's plane | along x"),
               SimpleNamespace(key="gains.switching", type="str", default='"implicit"', range="implicit|explicit",
                               meaning="the discretisation of c2 sgn(v)")]
    lines = hooks.scenario_key_table(entries).splitlines()
    assert lines[0] == "| key | type | default | range | meaning |"
    assert len(lines) == 4
    assert all(line.count(" | ") == 4 for i, line in enumerate(lines) if i != 1)   # no cell's pipe splits a row
    assert "<code>world.corridor.wall[i].x</code>" in lines[2] and "&#124; along x" in lines[2]
    with pytest.raises(Exception, match="no keys"):
        hooks.scenario_key_table([])


def test_the_metrics_table_has_each_field_and_refuses_one_without_doc():
    hooks = _hooks()

    @dataclasses.dataclass
    class Metrics:
        success: bool = dataclasses.field(metadata={"doc": "every opening passed, no contact"})
        wall_contacts: int = dataclasses.field(default=0, metadata={"doc": "contacts with walls"})

    lines = hooks.metrics_table(Metrics).splitlines()
    assert lines[2] == "| <code>success</code> | <code>bool</code> | every opening passed, no contact |"
    assert lines[3].startswith("| <code>wall_contacts</code> | <code>int</code>")

    @dataclasses.dataclass
    class Bare:
        x: float = 0.0

    with pytest.raises(Exception, match="Bare.x has no metadata"):
        hooks.metrics_table(Bare)


def test_the_cli_reference_lists_every_subcommand_and_option():
    from swarm.cli import _parser

    text = _hooks().cli_reference(_parser())
    for name in ("scenarios", "check", "run", "design", "scene", "track", "render", "plot", "sweep", "bench"):
        assert f"### `swarm {name}`" in text
    assert "<code>--planner-only</code>" in text and "<code>--vary KEY=V1,V2,...</code>" in text
    assert "<code>{hover,step,circle,figure8}</code>" in text.replace("--trajectory ", "")
