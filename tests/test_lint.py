"""The code's own checks, so that the test command is the whole gate: ruff's lint rules and its
format (configured in pyproject.toml) over the package, the tests and the benchmarks, and mypy on
the typed public modules (pyproject.toml's ``[tool.mypy] files``). Each runs the tool installed
with the test extra, from the checkout's root; a finding fails with the tool's own report."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TREES = ["geomech", "tests", "bench"]


def _run(*command):
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)


def _ruff():
    found = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if found is None:
        pytest.fail("ruff is not installed: pip install '.[test]' installs it")
    return found


def test_ruff_lint_rules_hold():
    result = _run(_ruff(), "check", "--no-cache", *TREES)
    assert result.returncode == 0, result.stdout + result.stderr


def test_code_is_ruff_formatted():
    result = _run(_ruff(), "format", "--check", "--no-cache", *TREES)
    assert result.returncode == 0, "run `ruff format geomech tests bench`:\n" + result.stdout + result.stderr


def test_public_api_type_checks():
    result = _run(sys.executable, "-m", "mypy", "--no-incremental", "--cache-dir", "/dev/null")
    assert result.returncode == 0, result.stdout + result.stderr
