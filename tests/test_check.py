"""`swarm check` validates everything `swarm run` validates before it reports: the same refusal,
word for word, for a file that cannot fly."""

import pytest

from swarm.cli import main

CANNOT_FLY = [
    ("rates.planner_dt=0.1", r"rates\.planner_dt: dt = 0\.1 s is too long for this closed loop"),  # RK4's reach
    ("world.altitude=-5", r"agent \d's target is -?\d+\.\d+ m high .* below the floor"),           # pre-flight
    ('world.drone="/etc/passwd"', r"/etc/passwd: MuJoCo cannot compile it"),                       # the drone model
    ("world.length_scale=0.012", r"world\.length_scale: drones \d and \d start 0\.\d+ m apart"),   # no room
]


@pytest.mark.parametrize("override, reason", CANNOT_FLY)
def test_check_refuses_what_run_refuses_with_the_same_line(override, reason, capsys, tmp_path):
    import re
    assert main(["check", "paper", "--set", override]) == 2
    checked = capsys.readouterr().err.strip()
    assert main(["run", "paper", "--set", override, "--quiet", "--out", str(tmp_path / "run")]) == 2
    ran = capsys.readouterr().err.strip()
    assert checked.startswith("swarm check: error:") and "\n" not in checked and re.search(reason, checked)
    assert checked.removeprefix("swarm check: ") == ran.removeprefix("swarm run: ")
    assert not (tmp_path / "run").exists()


def test_check_of_a_file_that_flies_reports_the_gains(capsys):
    assert main(["check", "paper"]) == 0
    out = capsys.readouterr().out
    assert "localizable: True" in out and "LMI" in out and "c2 = " in out
    assert "graph: 3 followers, 3.3 neighbours each on average (min 3, max 4)" in out  # eq. (pao)
