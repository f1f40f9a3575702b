"""ruff over every Python source of the project."""

import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent


def test_ruff_clean():
    ruff = shutil.which('ruff')
    assert ruff, 'ruff is part of requirements/lock.txt; run ./apds setup'
    result = subprocess.run([ruff, 'check', str(ROOT)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
