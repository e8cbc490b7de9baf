"""Style check with ament's settings (99 columns; see setup.cfg [flake8])."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.linter
def test_flake8():
    pytest.importorskip('flake8')
    paths = ['gpinet_ros', 'test', 'benchmarks', 'studies', 'launch', 'setup.py']
    out = subprocess.run([sys.executable, '-m', 'flake8', *paths], cwd=REPO,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
