#!/usr/bin/env python3
"""Keep a runs folder from filling the card: remove the oldest runs beyond a total size.

Run by the systemd unit before each start of the companion (ExecStartPre), so that the runs
already there and the one about to start fit in ``--max-mb``: the oldest runs (each a folder
of RUNS, its age the newest file in it) are removed until the total plus ``--room-mb`` (the
new run's record budget) is at most ``--max-mb``. The newest ``--keep`` runs are never
removed, whatever their size. One line per run removed, for the journal. Standard library
only: it runs with the companion's venv but needs nothing of it.

    prune_runs.py /var/lib/slalom-companion/runs --max-mb 2000 --room-mb 500
"""

from __future__ import annotations

import argparse
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

MB = 1_000_000  # as --max-record-mb counts


@dataclass(frozen=True)
class Run:
    path: Path
    size: int  # [bytes] of its files
    newest: float  # the modification time of its newest file (or of the folder)


def runs_in(folder: Path) -> list[Run]:
    """The runs of ``folder``, oldest first; symbolic links are neither followed nor
    counted."""
    found = []
    for path in folder.iterdir():
        if path.is_symlink() or not path.is_dir():
            continue
        files = [f for f in path.rglob("*") if f.is_file() and not f.is_symlink()]
        stats = [f.stat() for f in files]
        found.append(Run(path, sum(s.st_size for s in stats),
                         max([s.st_mtime for s in stats] + [path.stat().st_mtime])))
    return sorted(found, key=lambda r: (r.newest, r.path.name))


def prune(folder: Path, max_bytes: float, room_bytes: float = 0.0, keep: int = 1) -> list[Run]:
    """Remove the oldest runs until the rest and ``room_bytes`` fit in ``max_bytes``; the
    runs removed."""
    runs = runs_in(folder)
    total = sum(r.size for r in runs)
    removed = []
    for run in runs[:max(0, len(runs) - keep)]:
        if total + room_bytes <= max_bytes:
            break
        shutil.rmtree(run.path, ignore_errors=True)
        if not run.path.exists():
            total -= run.size
            removed.append(run)
    return removed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, help="the runs folder")
    parser.add_argument("--max-mb", type=float, required=True,
                        help="the runs together take at most this [MB]")
    parser.add_argument("--room-mb", type=float, default=0.0,
                        help="leave this much for the run about to start [MB]")
    parser.add_argument("--keep", type=int, default=1,
                        help="never remove the newest KEEP runs (default 1)")
    args = parser.parse_args(argv)
    if not args.runs.is_dir():
        return 0  # nothing recorded yet
    for run in prune(args.runs, args.max_mb * MB, args.room_mb * MB, args.keep):
        print(f"prune_runs: removed {run.path} ({run.size / MB:.1f} MB): the runs folder is "
              f"kept under {args.max_mb:g} MB with {args.room_mb:g} MB for the next run",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
