"""The package installs like one: ``pip install <checkout>`` (not editable) into a new venv,
then, from an empty folder, ``slalom missions`` lists the shipped missions and ``slalom demo
--lockstep`` flies the paper's slalom through all its gates against the SITL it carries."""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from companion.mission.shipped import shipped_missions

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The ``bin`` folder of a new venv with the checkout installed from its source."""
    env_dir = tmp_path_factory.mktemp("venv")
    venv.create(env_dir, with_pip=True)
    bin_dir = env_dir / "bin"
    build = subprocess.run(
        [str(bin_dir / "python"), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
         str(ROOT)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-2000:]
    return bin_dir


def _run(bin_dir: Path, cwd: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run([str(bin_dir / "slalom"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_the_installed_package_is_not_the_checkout(installed: Path, tmp_path: Path):
    where = subprocess.run([str(installed / "python"), "-c",
                            "import companion, sitl; print(companion.__file__, sitl.__file__)"],
                           cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    assert str(ROOT) not in where and "site-packages" in where
    assert sys.prefix not in where


def test_missions_are_listed_from_an_empty_folder(installed: Path, tmp_path: Path):
    listing = _run(installed, tmp_path, "missions")
    assert listing.returncode == 0, listing.stderr
    names = [line.split()[0] for line in listing.stdout.splitlines() if line.strip()]
    assert names == list(shipped_missions()) and "paper-slalom" in names
    check = _run(installed, tmp_path, "check", "realistic-slalom")
    assert check.returncode == 0 and "ok: sine path, 6 gates" in check.stdout
    unknown = _run(installed, tmp_path, "check", "no-such-course")
    assert unknown.returncode == 2 and len(unknown.stderr.strip().splitlines()) == 1
    assert "slalom missions" in unknown.stderr


def test_demo_flies_all_gates_from_an_empty_folder(installed: Path, tmp_path: Path):
    demo = _run(installed, tmp_path, "demo", "--lockstep")
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    assert "gates passed      8/8" in demo.stdout
    (run,) = (tmp_path / "runs").iterdir()
    assert {"run.csv", "run.tlog", "summary.txt", "run.png"} <= {p.name for p in run.iterdir()}
