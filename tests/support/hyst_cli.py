"""Run the ``hyst`` command line in a subprocess from the repository root (for the tests)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

REPO_ROOT = Path(__file__).resolve().parents[2]


def hyst(
    *args: str, env: dict[str, str] | None = None, timeout: float = 240.0
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m hyst_lab.cli ARGS``; return it with stdout and stderr as text."""
    return subprocess.run(
        [sys.executable, '-m', 'hyst_lab.cli', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=REPO_ROOT,
    )
