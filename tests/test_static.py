"""The linter, the formatter and the type checker, as pyproject.toml configures them, find nothing in the package.

Both run from the repository root, the way a developer runs ``ruff check swarm`` and ``mypy``;
a failure shows their report. mypy takes about 7 s on a cold cache, well under a second warm.
"""

import subprocess
import sys
from pathlib import Path

import swarm

REPO = Path(swarm.__file__).parent.parent


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True, timeout=600)


def test_ruff_finds_nothing_in_the_package():
    done = _run("ruff", "check", "swarm")
    assert done.returncode == 0, done.stdout + done.stderr


def test_mypy_finds_no_type_error_in_the_package():
    done = _run("mypy")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Success: no issues found" in done.stdout


def test_the_package_is_formatted_as_ruff_format_writes_it():
    done = _run("ruff", "format", "--check", "swarm")
    assert done.returncode == 0, done.stdout + done.stderr
