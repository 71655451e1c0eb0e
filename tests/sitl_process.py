"""Helpers for tests that need a running SITL: start ``python -m sitl`` in a subprocess on
free loopback ports, learn the ports it bound, stop it cleanly; and MAVProxy (the package,
headless) as a ground station on it.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from companion.link.urls import free_udp_port

__all__ = ["MAVPROXY", "SitlProcess", "free_udp_port", "mavproxy", "start_mavproxy",
           "stop_process"]

ROOT = Path(__file__).resolve().parents[1]
MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
_BOUND = re.compile(r"SITL: listening on (\w+):([\d.]+):(\d+)")


class SitlProcess:
    """``with SitlProcess(["--speedup", "5"]) as sitl: sitl.tcp`` -> ``tcp:127.0.0.1:PORT``.

    Unless ``links`` are given, the SITL serves one TCP server on a free port. Its output is
    kept in ``lines``.
    """

    def __init__(
        self,
        args: Sequence[str] = (),
        links: Sequence[str] = ("tcpin:127.0.0.1:0",),
        start_timeout: float = 20.0,
    ) -> None:
        self.args = [a for link in links for a in ("--link", link)] + list(args)
        self.start_timeout = start_timeout
        self.lines: list[str] = []
        self.ports: dict[str, int] = {}
        self.proc: subprocess.Popen[str] | None = None
        self._bound = threading.Event()
        self._expected = sum(1 for link in links if link.split(":")[0] in ("tcpin", "udpin", "udp"))

    @property
    def tcp(self) -> str:
        return f"tcp:127.0.0.1:{self.ports['tcpin']}"

    def start(self) -> SitlProcess:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", "--exit-with-parent", *self.args],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        threading.Thread(target=self._read, daemon=True).start()
        if not self._bound.wait(self.start_timeout):
            self.stop()
            raise RuntimeError("SITL did not start:\n" + "\n".join(self.lines))
        return self

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            m = _BOUND.search(line)
            if m:
                self.ports[m.group(1)] = int(m.group(3))
            if len(self.ports) >= self._expected and "SITL:" in line:
                self._bound.set()
        self._bound.set()

    def stop(self, timeout: float = 10.0) -> int | None:
        if self.proc is None:
            return None
        stop_process(self.proc, timeout)
        time.sleep(0.05)  # let the reader thread take the last lines
        return self.proc.returncode

    def __enter__(self) -> SitlProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """Terminate ``proc`` and wait for it; killed if it is still there after ``timeout``."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def start_mavproxy(master: str, state: Path, modules: str, commands: str,
                   *options: str) -> subprocess.Popen[str]:
    """MAVProxy headless on ``master`` with ``modules`` loaded, running ``commands``; its
    state (parameters, tlog) in ``state``, its output on ``stdout``, line by line."""
    return subprocess.Popen(
        [sys.executable, MAVPROXY, "--master", master, "--non-interactive",
         "--state-basedir", str(state), "--default-modules", modules, *options,
         "--cmd", commands],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=state,
        env=dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1"),
    )  # fmt: skip


@contextlib.contextmanager
def mavproxy(master: str, state: Path, modules: str, commands: str, *options: str):
    """:func:`start_mavproxy`, stopped (killed if it must) after."""
    proc = start_mavproxy(master, state, modules, commands, *options)
    try:
        yield proc
    finally:
        stop_process(proc)
