"""The key reference comes from the loader itself: every key of every built-in scenario is in it,
each with a type and a meaning, and an unknown key is still refused; the TOML writer round-trips."""

import ast
import re
import tomllib
from pathlib import Path

import pytest
import tomli_w

from swarm import scenario
from swarm.scenario import ScenarioError, key_reference, to_toml

SCENARIO_SOURCES = Path(scenario.__file__).parent
_TABLES = ("table", "array of tables")


def _file_keys(table: dict, prefix: str, ref: dict) -> list[str]:
    """The dotted keys of ``table`` as the reference writes them, descending into the tables the
    reference says are tables (agent-index maps like formation.neighbors are one key)."""
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        out.append(key)
        kind = ref[key].type if key in ref else ""
        if kind == "table" and isinstance(v, dict):
            out += _file_keys(v, key + ".", ref)
        elif kind == "array of tables" and isinstance(v, list):
            for item in v:
                out += _file_keys(item, key + "[i].", ref)
    return out


def test_every_key_of_every_built_in_scenario_is_in_the_reference():
    ref = {d.key: d for d in key_reference()}
    for name in scenario.builtin_names():
        keys = _file_keys(tomllib.loads(scenario.resolve(name).read_text()), "", ref)
        missing = [k for k in keys if k not in ref]
        assert not missing, f"{name}: {missing}"
    for key in ("world.corridor.wall[i].opening[i].width", "maneuver.keyframe[i].axis_angle_deg",
                "disturbance.motor_fault[i].fraction", "disturbance.wind.velocity", "dynamics.C", "maneuver.speed"):
        assert key in ref, key


def test_each_entry_has_a_type_and_a_meaning_and_keys_are_unique():
    docs = key_reference()
    assert len({d.key for d in docs}) == len(docs) > 60
    for d in docs:
        assert d.type.strip() and d.meaning.strip() and d.default.strip(), d


def test_ranges_are_the_checks_the_loader_applies():
    ref = {d.key: d for d in key_reference()}
    assert ref["dynamics.order"].range == "1 .. 8"
    assert ref["disturbance.comm.packet_loss"].range == "[0, 1)"
    assert ref["world.corridor.wall[i].opening[i].angle_deg"].range == "[-180, 180] deg"
    assert ref["rates.planner_dt"].range == "> 0; a whole multiple of physics_dt"
    assert ref["world.start"].range == 'one of "hover", "ground"'
    assert ref["world.corridor.width"].default == "required" and ref["rates.physics_dt"].default == "0.002"
    # the range shown is the one refused: a packet loss of 1 is outside [0, 1)
    with pytest.raises(ScenarioError, match=r"disturbance\.comm\.packet_loss: must be within \[0, 1\)$"):
        scenario.load("paper", {"disturbance.comm.packet_loss": 1.0})


def test_every_key_the_loader_names_in_its_source_is_in_the_reference():
    """A read added in a branch no scenario reaches would be missing from the reference: every key
    literal passed to a reader's get/array/indices/sub/tables/raw/auto_or is the last part of an entry."""
    leaves = {re.sub(r"\[i\]$", "", d.key).rsplit(".", 1)[-1] for d in key_reference()}
    named = set()
    for path in SCENARIO_SOURCES.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("get", "array", "indices", "sub", "tables", "raw", "auto_or")
                    and any(kw.arg == "doc" for kw in node.keywords)
                    and node.args and isinstance(node.args[0], ast.Constant)):
                named.add(node.args[0].value)
    assert len(named) > 60 and named <= leaves, sorted(named - leaves)


def test_an_unknown_key_is_still_refused():
    with pytest.raises(ScenarioError, match=r"paper\.toml: world\.corridor\.wall\[0\]\.colour: unknown key$"):
        scenario.load("paper", {"world.corridor.wall[0].colour": "red"})
    with pytest.raises(ScenarioError, match=r"paper\.toml: disturbance\.wind\.gust: unknown key$"):
        scenario.load("paper", {"disturbance.wind.gust": 1.0})


@pytest.mark.parametrize("name", scenario.builtin_names())
def test_the_writer_round_trips_every_built_in_scenario(name):
    tables = tomllib.loads(scenario.resolve(name).read_text())
    assert tomllib.loads(to_toml(tables)) == tables
    notes = {"duration": "s, with a note", "maneuver.keyframe": ["first"], "world.corridor.width": "m"}
    assert tomllib.loads(to_toml(tables, notes, header="# a header\n#")) == tables


def test_the_paper_nominal_takes_one_line_per_agent():
    tables = tomllib.loads(scenario.resolve("paper").read_text())
    text = to_toml(tables, {"formation.nominal": "r, eq. (pao)"}, header="# the paper")
    lines = text.splitlines()
    start = lines.index("nominal = [  # r, eq. (pao)")
    assert lines[start + 1:start + 9] == ["    [6, 0, 0],", "    [0, 0, 6],", "    [0, 6, 0],", "    [0, -6, 0],",
                                          "    [-6, 0, 6],", "    [-6, 6, 0],", "    [-6, -6, 0]", "]"]
    assert lines[0] == "# the paper"
    assert "neighbors = { 4 = [0, 1, 2, 3], 5 = [0, 2, 3], 6 = [2, 3, 5] }" in lines
    # tomli_w writes one number per line: 40 lines for this nominal alone
    assert len(lines) < len(tomli_w.dumps(tables).splitlines()) - 100
