"""Linters as tests: ruff (pyflakes, pycodestyle, isort, bugbear) over the repo."""
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_ruff_clean():
    if shutil.which('ruff') is None:
        pytest.fail('ruff is not installed: run make setup')
    result = subprocess.run([sys.executable, '-m', 'ruff', 'check', '--no-cache', str(ROOT)],
                            capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
