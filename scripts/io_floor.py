#!/usr/bin/env python3
"""This machine's floor for the companion's live loop: the same wake-ups and system calls, no
work. Prints figures, asserts nothing.

A peer process plays the board as the benchmark's board (the built-in SITL) behaves: a loop of
physics steps every ``STEP`` s that waits on its socket between steps, so that it wakes for
every datagram the loop sends as well as for its steps; at each step it sends what falls due,
back to back: the position and attitude every 1/``telemetry`` s (GLOBAL_POSITION_INT and
ATTITUDE, what the loop runs on), and what the companion asks for besides and acts on, at the
rates it asks for them: the board's HEARTBEAT (1 Hz: its mode, its liveness), WIND (1 Hz),
EKF_STATUS_REPORT and GPS_RAW_INT (2 Hz: its word on its position). Each is a datagram of its
MAVLink 2 size.

The loop does what the companion's process must do on the wall clock and nothing more, in one
thread: it waits on its socket until a tick's position and attitude have both come or its tick
(1/``rate`` s) passes, drains the socket, and sends the RC override (a datagram of its size);
once a second it also sends what the companion must send that often (its HEARTBEAT, and the
ground report's two NAMED_VALUE_FLOATs) and writes its two records (the .tlog and the CSV), one
write each. Its thread's CPU time (user + system) per wall second is the figure: what any
program driving the link this way pays here before it parses a byte or runs the law.

With ``--work`` the loop also does the least a cycle of the companion can do, with the
companion's own functions: the board sends real MAVLink 2 frames of its position and attitude,
and each is unpacked and its CRC checked (``fast_fields``), the position taken to the mission
frame (``LocalFrame.to_local``), the paper slalom's law run on it (``control_step``) and the
override framed (``rc_override_frame``); no vetting, no safety rules, no gates, no records'
contents. What that costs beside the floor is what any cycle in this language pays here on
top of its I/O. Run: ``python scripts/io_floor.py [--seconds 10] [--rate 50] [--telemetry 25]
[--work]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

__all__ = ["Floor", "measure"]

STEP = 0.01  # [s] the SITL's physics step: the board's process wakes this often
# MAVLink 2 sizes [bytes] of what the board sends
POSITION, ATTITUDE, HEARTBEAT, WIND, EKF, GPS = 40, 40, 21, 24, 34, 42
# [s] the streams the companion asks for besides the position and attitude, and their sizes
OTHERS = ((1.0, HEARTBEAT), (1.0, WIND), (0.5, EKF), (0.5, GPS))
OVERRIDE, OUR_HEARTBEAT, NAMED_VALUE = 30, 21, 30  # what the companion sends [bytes]
RECORDS = (2000, 1200)  # [bytes] written per second at 10 Hz: the .tlog and the CSV


@dataclass(frozen=True)
class Floor:
    cpu_pct: float  # of one core
    per_cycle_us: float  # CPU per cycle
    cycles_per_s: float


def _thread_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_THREAD)
    return usage.ru_utime + usage.ru_stime


def _drain(sock: socket.socket) -> None:
    try:
        while True:
            sock.recv(512)
    except BlockingIOError:
        pass


def _telemetry_frames() -> tuple[bytes, bytes]:
    """Real MAVLink 2 frames of GLOBAL_POSITION_INT and ATTITUDE from system 1, a boat near
    the paper slalom's start."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    position = mav.global_position_int_encode(1000, 483904500, -44861000, 0, 0, 200, 150, 0,
                                              9000).pack(mav)
    attitude = mav.attitude_encode(1000, 0.01, 0.02, 1.2, 0.0, 0.0, 0.05).pack(mav)
    return bytes(position), bytes(attitude)


class _Work:
    """The least a cycle of the companion does, with its own functions (``--work``)."""

    def __init__(self) -> None:
        from companion.core.frames import compass_to_heading
        from companion.core.geo import DEFAULT_ORIGIN, LocalFrame
        from companion.core.law import BoatState, control_step
        from companion.link.actuators import PwmMap, rudder_pwm, sail_pwm
        from companion.link.ardupilot import mavlink
        from companion.link.ardupilot_framing import (
            RC_IGNORE,
            fast_fields,
            rc_override_frame,
            whole_frame_id,
        )
        from companion.mission import load_mission

        self.fast_fields, self.whole_frame_id = fast_fields, whole_frame_id
        self.state, self.control_step, self.frame_of = BoatState, control_step, rc_override_frame
        self.heading_of, self.rudder_pwm, self.sail_pwm = compass_to_heading, rudder_pwm, sail_pwm
        mission = load_mission(ROOT / "missions" / "paper-slalom.yaml")
        self.field, self.gains = mission.field, mission.gains
        self.frame, self.pwm, self.ignore = LocalFrame(DEFAULT_ORIGIN), PwmMap(), RC_IGNORE
        self.ids = {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: b"p",
                    mavlink.MAVLINK_MSG_ID_ATTITUDE: b"a"}
        self.position: list = [0, 483904500, -44861000, 0, 0, 0]
        self.attitude: list = [0, 1.2, 0.05]
        self.seq = 0

    def take(self, data: bytes) -> bytes:
        """A datagram's tag (b"p", b"a", or its first byte), its fields kept."""
        msg_id = self.whole_frame_id(data)
        tag = self.ids.get(msg_id) if msg_id is not None else None
        if tag is None:
            return data[:1]
        fields = self.fast_fields(data, msg_id)
        if fields is not None:
            if tag == b"p":
                self.position = fields
            else:
                self.attitude = fields
        return tag

    def command(self) -> bytes:
        """The cycle's law on the newest state, and its override framed."""
        _, lat, lon, vx, vy, _ = self.position
        x1, x2 = self.frame.to_local(lat * 1e-7, lon * 1e-7)
        heading = self.heading_of(self.attitude[1], self.frame.x1_bearing_deg)
        state = self.state(x1=x1, x2=x2, heading=heading, speed=(vx * vx + vy * vy) ** 0.5 / 100)
        cmd = self.control_step(self.field, self.gains, state, 0.5)
        channels = [self.ignore] * 8
        channels[self.pwm.rudder.number - 1] = self.rudder_pwm(float(cmd.rudder), self.pwm)
        channels[self.pwm.sail.number - 1] = self.sail_pwm(float(cmd.sail), self.pwm)
        self.seq = (self.seq + 1) % 256
        return bytes(self.frame_of(channels, (1, 1), self.seq, (255, 191)))


def _peer(port: int, telemetry_hz: float, seconds: float, real: bool = False) -> None:
    """The board: a step every STEP s, waiting on its socket in between; at each step what is
    due, position and attitude first (tagged b"p" and b"a", or their real frames with
    ``real``); what comes back is read and dropped."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.setblocking(False)
    telemetry = _telemetry_frames() if real else (b"p" * POSITION, b"a" * ATTITUDE)
    streams = [(1.0 / telemetry_hz, telemetry),
               *((every, (b"o" * size,)) for every, size in OTHERS)]
    due = [0.0] * len(streams)
    start, steps = time.monotonic(), 0
    while (t := steps * STEP) < seconds:
        while (wait := start + t - time.monotonic()) > 0:
            if select.select([sock], [], [], wait)[0]:
                _drain(sock)
        for i, (every, frames) in enumerate(streams):
            if t + 1e-9 >= due[i]:
                due[i] += every
                for frame in frames:
                    sock.send(frame)
        steps += 1


def _once_a_second(sock: socket.socket, records: list[int], rate_hz: float) -> None:
    """What the companion sends and writes once a second besides its overrides."""
    sock.send(b"h" * OUR_HEARTBEAT)
    sock.send(b"x" * NAMED_VALUE)
    sock.send(b"g" * NAMED_VALUE)
    for fd, size in zip(records, RECORDS, strict=True):
        os.write(fd, b"r" * round(size * rate_hz / 10.0))


def measure(seconds: float = 10.0, rate_hz: float = 50.0, telemetry_hz: float = 25.0,
            work: bool = False) -> Floor:
    """Run the loop for ``seconds`` (after one second of warm-up) against a peer process;
    with ``work``, the least work of a cycle too (see the module)."""
    cycle = _Work() if work else None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    peer = subprocess.Popen([sys.executable, __file__, "--peer", str(sock.getsockname()[1]),
                             "--telemetry", str(telemetry_hz), "--seconds", str(seconds + 3),
                             *(["--work"] if work else [])])
    folder = tempfile.TemporaryDirectory()
    records = [os.open(os.path.join(folder.name, name), os.O_WRONLY | os.O_CREAT)
               for name in ("run.tlog", "run.csv")]
    try:
        if not select.select([sock], [], [], 10.0)[0]:
            raise RuntimeError("the peer process sent nothing within 10 s")
        sock.connect(sock.recvfrom(512)[1])
        sock.setblocking(False)
        period, fd = 1.0 / rate_hz, sock.fileno()
        cycles, t_next, t0, cpu0 = 0, time.monotonic() + period, 0.0, 0.0
        warm_until = time.monotonic() + 1.0
        end, second = warm_until + seconds, warm_until
        while True:
            now = time.monotonic()
            if t0 == 0.0 and now >= warm_until:
                t0, cpu0, cycles = now, _thread_cpu(), 0
            if now >= end:
                break
            got: set[bytes] = set()
            while len(got) < 2 and (wait := t_next - time.monotonic()) > 0:
                if select.select([fd], [], [], wait)[0]:
                    try:
                        while True:
                            data = sock.recv(512)
                            got.add(data[:1] if cycle is None else cycle.take(data))
                    except BlockingIOError:
                        pass
                    got &= {b"p", b"a"}
            sock.send(b"o" * OVERRIDE if cycle is None else cycle.command())
            cycles += 1
            if now >= second:
                _once_a_second(sock, records, rate_hz)
                second += 1.0
            t_next += period
            if t_next < time.monotonic():  # late: skip, as the companion's loop does
                t_next = time.monotonic() + period
        wall, cpu = time.monotonic() - t0, _thread_cpu() - cpu0
    finally:
        peer.kill()
        peer.wait()
        sock.close()
        for record in records:
            os.close(record)
        folder.cleanup()
    return Floor(cpu / wall * 100, cpu / max(cycles, 1) * 1e6, cycles / wall)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measured run [s]")
    parser.add_argument("--rate", type=float, default=50.0, help="the loop's rate [Hz]")
    parser.add_argument("--telemetry", type=float, default=25.0,
                        help="the board's position and attitude rate [Hz]")
    parser.add_argument("--work", action="store_true",
                        help="also the least work of a cycle: unpack, law, framing")
    parser.add_argument("--peer", type=int, help=argparse.SUPPRESS)  # the board's process
    args = parser.parse_args(argv)
    if args.peer is not None:
        _peer(args.peer, args.telemetry, args.seconds, real=args.work)
        return 0
    floor = measure(args.seconds, args.rate, args.telemetry, work=args.work)
    what = ("the same wake-ups and system calls, and the least work of a cycle" if args.work
            else "the same wake-ups and system calls, no work")
    print(f"{'floor + least work' if args.work else 'I/O floor'} of the loop at {args.rate:g} "
          f"Hz, telemetry at {args.telemetry:g} Hz ({what}): {floor.cpu_pct:.2f}% of a core, "
          f"{floor.per_cycle_us:.0f} us per cycle ({floor.cycles_per_s:.1f} cycles/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
