"""Pins the house style: flake8, with setup.cfg's settings, finds nothing in the package,
its tests, tools and benchmarks (ament_python packages' usual test_flake8)."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
CHECKED = ('vsa_arm_bringup', 'vsa_arm_control', 'vsa_arm_hw', 'vsa_arm_sim', 'test', 'tools',
           'benchmarks', 'setup.py')


def test_flake8_finds_nothing():
    found = subprocess.run([sys.executable, '-m', 'flake8', *CHECKED], cwd=ROOT,
                           capture_output=True, text=True, timeout=240)
    assert found.returncode == 0, found.stdout + found.stderr
