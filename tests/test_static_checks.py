"""Static checks as part of the test suite (issue 10 item 4): ``ruff check .`` and ``mypy``,
configured in pyproject.toml ([tool.ruff], [tool.mypy]: the files mypy reads), run from this
interpreter's environment (the project's .venv under ./run-tests; both are pinned test extras in
constraints.txt). Each must exit 0; on failure the test prints every finding.

Marked ``e2e`` (each runs a child process). Locally, on the files you touch:
``.venv/bin/ruff check <files>`` and ``.venv/bin/mypy <files>``.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from harness import ROOT

pytestmark = pytest.mark.e2e

TIMEOUT_S = 600.0     # a cold mypy over the tree takes ~15 s of CPU; bounded for a loaded machine


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=TIMEOUT_S)


def test_ruff_is_clean() -> None:
    out = _run("ruff", "check", ".", "--output-format", "concise", "--no-fix")
    findings = (out.stdout + out.stderr).strip()
    print(findings)
    assert out.returncode == 0, f"ruff check . found (exit {out.returncode}):\n{findings}"


def test_mypy_is_clean() -> None:
    out = _run("mypy")
    findings = (out.stdout + out.stderr).strip()
    print(findings)
    assert out.returncode == 0, f"mypy found (exit {out.returncode}):\n{findings}"
