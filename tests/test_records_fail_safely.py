"""Records that fail safely (issue 15): a record that cannot be written (a full disk, a card
gone) or the record budget reached never stops the flight. It is said at once and once (what,
where, the mission time), the file ends at its last whole batch, the summary is printed on
the terminal and says the records are incomplete, and the run exits with its flight's code.

The full disk is a real one: a tmpfs of 200 kB where this runs as root, else the same
failure from the kernel through a file-size limit (RLIMIT_FSIZE: a write past it fails,
EFBIG, as ENOSPC does on a full card)."""

from __future__ import annotations

import contextlib
import errno
import os
import re
import resource
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from companion.app.records import RecordWriter, read_record
from companion.link import writer
from companion.link.tlog import TlogWriter
from companion.link.writer import QueuedFile, RecordPolicy, recording
from tests.sitl_process import ROOT


class Said:
    """A policy's reports, as (file name, error) and budgets."""

    def __init__(self) -> None:
        self.failed: list[tuple[str, str]] = []
        self.budgets: list[float] = []

    def policy(self, max_bytes: float = float("inf")) -> RecordPolicy:
        return RecordPolicy(lambda path, exc: self.failed.append((path.name, str(exc))),
                            max_bytes, self.budgets.append)


@contextlib.contextmanager
def _failing_writes(after: int) -> Iterator[None]:
    """os.write as the writer sees it on a card that fills after ``after`` bytes: a short
    write, then ENOSPC (the kernel's own behaviour, played by a stand-in)."""
    real, left = os.write, [after]

    def write(fd: int, data) -> int:
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = real(fd, bytes(data[:left[0]]))
        left[0] -= n
        return n

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(writer.os, "write", write)
        yield


def _lines(n: int, start: int = 0) -> list[bytes]:
    return [b"line %04d\n" % i for i in range(start, start + n)]


def test_a_failed_write_is_reported_once_and_the_file_ends_at_its_last_whole_batch(tmp_path):
    said = Said()
    path = tmp_path / "run.csv"
    out = QueuedFile(path, b"".join, header=b"H\n", policy=said.policy())
    for line in _lines(10):
        out.put(line)
    out.flush()  # a whole batch
    with _failing_writes(after=25):  # the next batch: half of it, then the card is full
        for line in _lines(10, 10):
            out.put(line)
        out.flush()
        out.put(b"later\n")
        out.flush()
    out.close()  # nothing raised: the policy was told
    assert said.failed == [("run.csv", "[Errno 28] No space left on device")]
    assert path.read_bytes() == b"H\n" + b"".join(_lines(10))  # no half line
    assert out.error is not None and out.stopped


def test_without_a_policy_a_failed_write_is_still_raised_by_close(tmp_path):
    out = QueuedFile(tmp_path / "out.bin", b"".join)
    with _failing_writes(after=0):
        out.put(b"x")
        out.flush()
    with pytest.raises(OSError, match="No space"):
        out.close()


def test_a_file_that_cannot_be_opened_under_a_policy_is_said_not_raised(tmp_path):
    said = Said()
    with recording(said.policy()):  # how the links' .tlog gets the run's policy
        tlog = TlogWriter(tmp_path / "no-such-folder" / "run.tlog")
    tlog.write(b"\xfd" + bytes(11))
    tlog.close()
    assert [name for name, _ in said.failed] == ["run.tlog"]
    assert "No such file" in said.failed[0][1]


def test_the_budget_stops_every_file_of_the_policy_and_is_said_once(tmp_path):
    said = Said()
    policy = said.policy(max_bytes=1000)
    with recording(policy):
        record = RecordWriter(tmp_path / "run.csv", "m.yaml")
        tlog = TlogWriter(tmp_path / "run.tlog")
    batches = 0
    while not policy.exhausted and batches < 100:
        for i in range(5):
            record.write({"t_s": batches + i / 10, "x1_m": float(i), "x2_m": 0.0})
            tlog.write(bytes(30))
        record._out.flush()
        tlog._file.flush()
        batches += 1
    record.close()
    tlog.close()
    assert policy.exhausted and said.budgets == [1000] and not said.failed
    written = (tmp_path / "run.csv").stat().st_size + (tmp_path / "run.tlog").stat().st_size
    assert 800 < written <= 1000  # up to the budget, not a byte past it
    rows = read_record(tmp_path / "run.csv").columns["t_s"]
    assert len(rows) % 5 == 0  # whole batches only


# --- a real run on a full disk ---------------------------------------------------------------

def _tmpfs(where: Path, kb: int) -> Path | None:
    where.mkdir()
    if os.geteuid() != 0:
        return None
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kb}k", "tmpfs", str(where)],
                          capture_output=True)
    return where if done.returncode == 0 else None


@pytest.fixture(params=["tmpfs", "file-size-limit"])
def small_disk(request, tmp_path) -> Iterator[tuple[Path, Callable[[], None] | None]]:
    """A records folder that fills after about 200 kB: (folder, preexec for the run)."""
    kb = 200  # the records of this 110 s flight take ~300 kB: the disk fills mid-flight
    if request.param == "tmpfs":
        mounted = _tmpfs(tmp_path / "fs", kb)
        if mounted is None:
            pytest.skip("no tmpfs here (not root, or mount refused): the file-size limit "
                        "case stands in")
        try:
            yield mounted, None
        finally:
            subprocess.run(["umount", str(mounted)], check=False)
        return

    def limit() -> None:  # per file; Python ignores SIGXFSZ, so a write past it is EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (kb * 512, kb * 512))

    folder = tmp_path / "runs"
    folder.mkdir()
    yield folder, limit


def _demo(out: Path, *more: str, preexec: Callable[[], None] | None = None
          ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.app.cli", "demo", "--lockstep",
                           "realistic-slalom", "--out", str(out), *more],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          preexec_fn=preexec)


@pytest.mark.e2e
def test_a_full_disk_is_said_at_once_and_the_flight_goes_on(small_disk):
    folder, preexec = small_disk
    run = _demo(folder / "run", preexec=preexec)
    out, err = run.stdout, run.stderr
    assert run.returncode == 0, out[-3000:] + err[-2000:]  # the flight's own: all gates
    assert "Traceback" not in err and "slalom demo:" not in err
    lines = out.splitlines()
    warned = [i for i, line in enumerate(lines) if line.startswith("[companion] records: cannot "
                                                                    "write run.")]
    assert warned, out
    first = lines[warned[0]]
    assert re.search(r"cannot write run\.(csv|tlog) in \S+/run at t = \d+\.\d s \((No space "
                     r"left on device|File too large)\); the flight goes on", first), first
    for name in ("run.csv", "run.tlog"):  # once each at most
        assert sum(f"cannot write {name} " in line for line in lines) <= 1
    end = next(i for i, line in enumerate(lines) if "gates passed: overrides released" in line)
    assert warned[0] < end  # at the moment of failure, during the flight, not at the end
    assert "  gates passed      6/6" in lines  # the summary, printed
    assert any(line.startswith("  records incomplete: run.") for line in lines)
    assert read_record(folder / "run" / "run.csv").columns["t_s"].size > 100  # whole rows
    assert not (folder / "run" / "run.png").exists() or \
        (folder / "run" / "run.png").stat().st_size > 0  # never a half-drawn picture


@pytest.mark.e2e
def test_the_record_budget_stops_the_records_and_the_flight_goes_on(tmp_path):
    run = _demo(tmp_path / "run", "--max-record-mb", "0.1")
    out = run.stdout
    assert run.returncode == 0, out[-3000:] + run.stderr[-2000:]
    said = [line for line in out.splitlines() if "record budget of 0.1 MB is reached at t = "
            in line]
    assert len(said) == 1 and "recording stops, the flight goes on" in said[0]
    assert "  gates passed      6/6" in out.splitlines()
    assert "  records incomplete: the record budget of 0.1 MB reached at t = " in out
    sizes = sum((tmp_path / "run" / name).stat().st_size for name in ("run.csv", "run.tlog"))
    # never over the budget; a batch that would cross it is refused whole, and a lockstep run
    # under load writes its rows in larger batches: the records stop short of it by up to one
    assert 0 < sizes <= 100_000
    png = tmp_path / "run" / "run.png"
    try:  # the plot is drawn from what was recorded: nothing, if the budget went to the .tlog
        recorded = read_record(tmp_path / "run" / "run.csv").columns["t_s"].size
    except ValueError:  # (lockstep under load: the writer's first batch of rows came late)
        recorded = 0
    assert png.exists() == (recorded > 0), out[-2000:]
    assert not recorded or png.stat().st_size > 0
    log = (tmp_path / "run" / "sitl.log").read_text().splitlines()  # what the board received
    ground = "".join(line.split("SRC=1/191:", 1)[1] for line in log if "SRC=1/191:" in line)
    assert "slalom: records: the record budget of 0.1 MB is reached at t = " in ground  # chunks
