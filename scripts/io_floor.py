#!/usr/bin/env python3
"""This machine's floor for the companion's live loop: the same wake-ups and system calls, no
work. Prints figures, asserts nothing.

A peer process plays the board: every 1/``telemetry`` s it sends two 40-byte datagrams (the
size of a MAVLink 2 GLOBAL_POSITION_INT and ATTITUDE), back to back. The loop does what the
companion's loop does on the wall clock and nothing more: it waits on its socket until both
have come or its tick (1/``rate`` s) passes, drains the socket, and sends one 40-byte datagram
back (an RC_CHANNELS_OVERRIDE's size). Its thread's CPU time (user + system) per wall second is
the figure: what any program driving the link this way pays here before it parses a byte or
runs the law. Run: ``python scripts/io_floor.py [--seconds 10] [--rate 50] [--telemetry 25]``.
"""

from __future__ import annotations

import argparse
import resource
import select
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

__all__ = ["Floor", "measure"]

FRAME = 40  # bytes of each datagram, either way


@dataclass(frozen=True)
class Floor:
    cpu_pct: float  # of one core
    per_cycle_us: float  # CPU per cycle
    cycles_per_s: float


def _thread_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_THREAD)
    return usage.ru_utime + usage.ru_stime


def _peer(port: int, telemetry_hz: float, seconds: float) -> None:
    """The board: two datagrams every 1/telemetry_hz s; what comes back is read and dropped."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.setblocking(False)
    start, k = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        k += 1
        time.sleep(max(0.0, start + k / telemetry_hz - time.monotonic()))
        sock.send(b"p" * FRAME)
        sock.send(b"a" * FRAME)
        try:
            while True:
                sock.recv(512)
        except BlockingIOError:
            pass


def measure(seconds: float = 10.0, rate_hz: float = 50.0, telemetry_hz: float = 25.0) -> Floor:
    """Run the loop for ``seconds`` (after one second of warm-up) against a peer process."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    peer = subprocess.Popen([sys.executable, __file__, "--peer", str(sock.getsockname()[1]),
                             "--telemetry", str(telemetry_hz), "--seconds", str(seconds + 3)])
    try:
        if not select.select([sock], [], [], 10.0)[0]:
            raise RuntimeError("the peer process sent nothing within 10 s")
        sock.connect(sock.recvfrom(512)[1])
        sock.setblocking(False)
        period, fd = 1.0 / rate_hz, sock.fileno()
        cycles, t_next, t0, cpu0 = 0, time.monotonic() + period, 0.0, 0.0
        warm_until = time.monotonic() + 1.0
        end = warm_until + seconds
        while True:
            now = time.monotonic()
            if t0 == 0.0 and now >= warm_until:
                t0, cpu0, cycles = now, _thread_cpu(), 0
            if now >= end:
                break
            got = 0
            while got < 2 and (wait := t_next - time.monotonic()) > 0:
                if select.select([fd], [], [], wait)[0]:
                    try:
                        while True:
                            sock.recv(512)
                            got += 1
                    except BlockingIOError:
                        pass
            sock.send(b"o" * FRAME)
            cycles += 1
            t_next += period
            if t_next < time.monotonic():  # late: skip, as the companion's loop does
                t_next = time.monotonic() + period
        wall, cpu = time.monotonic() - t0, _thread_cpu() - cpu0
    finally:
        peer.kill()
        peer.wait()
        sock.close()
    return Floor(cpu / wall * 100, cpu / max(cycles, 1) * 1e6, cycles / wall)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measured run [s]")
    parser.add_argument("--rate", type=float, default=50.0, help="the loop's rate [Hz]")
    parser.add_argument("--telemetry", type=float, default=25.0,
                        help="the board's position and attitude rate [Hz]")
    parser.add_argument("--peer", type=int, help=argparse.SUPPRESS)  # the board's process
    args = parser.parse_args(argv)
    if args.peer is not None:
        _peer(args.peer, args.telemetry, args.seconds)
        return 0
    floor = measure(args.seconds, args.rate, args.telemetry)
    print(f"I/O floor of the loop at {args.rate:g} Hz, telemetry at {args.telemetry:g} Hz "
          f"(the same wake-ups and system calls, no work): {floor.cpu_pct:.2f}% of a core, "
          f"{floor.per_cycle_us:.0f} us per cycle ({floor.cycles_per_s:.1f} cycles/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
