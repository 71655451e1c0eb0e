"""The Raspberry Pi unit keeps the runs folder from filling the card: its ExecStartPre removes
the oldest runs beyond RUNS_MAX_MB (scripts/pi/prune_runs.py), and its ExecStart passes the
record budget; both run here as the unit writes them, with the shipped settings."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.sitl_process import ROOT

PI = ROOT / "scripts" / "pi"
MB = 1_000_000


def _settings() -> dict[str, str]:
    """The shipped /etc/default/slalom-companion, read as systemd reads an EnvironmentFile."""
    found = {}
    for line in (PI / "slalom-companion.default").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, _, value = line.partition("=")
            found[key] = value
    return found


def _unit_command(key: str, settings: dict[str, str]) -> list[str]:
    """The unit's ``key=`` command line, its ${VAR} and $VAR expanded as systemd does (an
    empty $VAR gives no word), without a leading '-'."""
    (line,) = [line for line in (PI / "slalom-companion.service").read_text().splitlines()
               if line.startswith(f"{key}=")]
    words = []
    for word in shlex.split(line.partition("=")[2].lstrip("-")):
        if re.fullmatch(r"\$[A-Z_]+", word):
            words += settings[word[1:]].split()
        else:
            words.append(re.sub(r"\$\{([A-Z_]+)\}", lambda m: settings[m.group(1)], word))
    return words


def _run(folder: Path, name: str, mb: float, age_s: float) -> Path:
    """A run folder of ``mb`` megabytes whose files were last written ``age_s`` ago."""
    run = folder / name
    run.mkdir(parents=True)
    (run / "run.tlog").write_bytes(bytes(int(mb * MB)))
    (run / "summary.txt").write_text("x\n")
    when = 1_700_000_000 - age_s
    for path in (run / "run.tlog", run / "summary.txt", run):
        os.utime(path, (when, when))
    return run


def _prune(runs: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(PI / "prune_runs.py"), str(runs), *args],
                          capture_output=True, text=True, timeout=60)


def test_the_oldest_runs_go_until_the_rest_and_the_next_run_fit(tmp_path):
    runs = tmp_path / "runs"
    old, mid, new = (_run(runs, n, 3.0, age) for n, age in (("b-old", 300), ("a-mid", 200),
                                                              ("c-new", 100)))
    done = _prune(runs, "--max-mb", "8.5", "--room-mb", "2")  # 9 MB + 2 for the next: over
    assert done.returncode == 0, done.stderr
    assert not old.exists() and mid.exists() and new.exists()  # by age, not by name
    assert done.stdout.splitlines() == [
        f"prune_runs: removed {old} (3.0 MB): the runs folder is kept under 8.5 MB with 2 MB "
        "for the next run"]
    again = _prune(runs, "--max-mb", "8.5", "--room-mb", "2")  # 6 + 2 fit: nothing more goes
    assert again.returncode == 0 and again.stdout == "" and mid.exists()


def test_the_newest_run_is_kept_whatever_its_size(tmp_path):
    runs = tmp_path / "runs"
    old = _run(runs, "old", 1.0, 200)
    new = _run(runs, "new", 5.0, 100)
    (runs / "stray.txt").write_bytes(bytes(3 * MB))  # not a run: neither counted nor removed
    assert _prune(runs, "--max-mb", "2").returncode == 0
    assert not old.exists() and new.exists() and (runs / "stray.txt").exists()


def test_no_runs_folder_yet_is_nothing_to_do(tmp_path):
    done = _prune(tmp_path / "none", "--max-mb", "1")
    assert done.returncode == 0 and done.stdout == ""


def test_the_units_prune_step_runs_with_the_shipped_settings(tmp_path):
    settings = _settings()
    assert float(settings["RUNS_MAX_MB"]) > 2 * float(settings["MAX_RECORD_MB"]) > 0
    argv = _unit_command("ExecStartPre", settings)
    assert argv[:3] == ["/opt/slalom-companion/bin/python", "/opt/slalom-companion/prune_runs.py",
                        "/var/lib/slalom-companion/runs"]
    runs = tmp_path / "runs"  # scaled down a thousandfold: MB in the settings, kB here
    max_mb, room_mb = float(settings["RUNS_MAX_MB"]), float(settings["MAX_RECORD_MB"])
    size_mb = max_mb / 1000 / 4.4
    olds = [_run(runs, f"r{i}", size_mb, 1000 - i) for i in range(6)]
    fit = int((max_mb - room_mb) / 1000 / (size_mb + 2 / MB))  # the newest runs that fit
    scaled = [*argv[3:]]
    scaled[scaled.index("--max-mb") + 1] = f"{max_mb / 1000:g}"
    scaled[scaled.index("--room-mb") + 1] = f"{room_mb / 1000:g}"
    done = _prune(runs, *scaled)
    assert done.returncode == 0, done.stderr
    left = sum(f.stat().st_size for f in runs.rglob("*") if f.is_file())
    assert left + room_mb / 1000 * MB <= max_mb / 1000 * MB
    assert 0 < fit < 6
    assert [r.exists() for r in olds] == [False] * (6 - fit) + [True] * fit  # the oldest went


def test_the_units_run_passes_the_record_budget():
    from companion.app.cli import build_parser

    settings = {**_settings(), "EXTRA_ARGS": "--arm --gcs-sysid 255"}
    argv = _unit_command("ExecStart", settings)
    assert argv[0] == "/opt/slalom-companion/bin/slalom"
    args = build_parser().parse_args(argv[1:])
    assert args.command == "run" and args.mode_policy == "wait" and args.arm
    assert args.max_record_mb == float(settings["MAX_RECORD_MB"])


@pytest.mark.parametrize("name", ["prune_runs.py", "slalom-companion.default"])
def test_install_puts_the_pi_files_in_place(name):
    assert name in (PI / "install.sh").read_text()
