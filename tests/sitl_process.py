"""Helpers for tests that need a running SITL: start ``python -m sitl`` in a subprocess on
free loopback ports, learn the ports it bound, stop it cleanly.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from companion.link.urls import free_udp_port

__all__ = ["SitlProcess", "free_udp_port"]

ROOT = Path(__file__).resolve().parents[1]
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
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        time.sleep(0.05)  # let the reader thread take the last lines
        return self.proc.returncode

    def __enter__(self) -> SitlProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
