"""The SITL's time: the physics at a fixed step and the loop that serves the links.

In real time, simulated time follows the wall clock times ``speedup`` (behind by more than
:data:`MAX_LAG_S` the loop drops time instead of bursting), heartbeats on simulated time. In
lockstep it advances one ``lockstep_period`` per control message served
(:meth:`TimeLoop.lockstep_advance`) and heartbeats follow the wall clock, once a second, so
that links stay up. Telemetry and PX4's offboard-loss failsafe run on simulated time in both.
TIMESYNC is answered with the simulated time.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.signing import Verdict
from sitl.net.host import Handlers
from sitl.net.links import Message, Peer

if TYPE_CHECKING:  # the server makes its loop
    from sitl.net.server import SitlServer

__all__ = ["MAX_LAG_S", "TimeLoop"]

MAX_LAG_S = 0.25  # [s wall] behind this, the real-time loop drops time instead of catching up
PARENT_CHECK_S = 1.0  # [s wall] how often --exit-with-parent looks for its parent


class TimeLoop:
    """Runs the server: :meth:`run` until :meth:`stop` or the configured duration."""

    def __init__(self, server: SitlServer) -> None:
        self.server = server
        self.world = server.world
        self.cfg = server.cfg
        self._stop = False
        self._lockstep_target = 0.0
        self._next_heartbeat = 0.0  # [s sim], real time
        self._next_heartbeat_wall = 0.0  # [s wall], lockstep
        self._next_parent_check = 0.0
        self._wall0 = self._sim0 = 0.0  # real time: the wall and sim times paced from

    def handlers(self) -> Handlers:
        return {mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync}

    def stop(self) -> None:
        self._stop = True

    # ---- physics
    def step(self) -> None:
        """One physics step, then what the board does as time passes and the telemetry that
        fell due."""
        s = self.server
        _, u1, u2 = s.vehicle.model_inputs(self.world.t)
        self.world.step(u1, u2)
        s.board_tick()
        if not s.silenced():
            s.telemetry_out.emit_due(self.world.t, s.links.peers, s.view)

    def advance_to(self, t_target: float, max_steps: int | None = None) -> int:
        steps = 0
        dt = self.world.dt
        while self.world.t + 0.5 * dt <= t_target and (max_steps is None or steps < max_steps):
            self.step()
            steps += 1
        return steps

    def lockstep_advance(self) -> None:
        self._lockstep_target = max(self._lockstep_target, self.world.t) + self.cfg.lockstep_period
        self.advance_to(self._lockstep_target)

    # ---- the loop
    def run(self) -> int:
        """Serve until :meth:`stop` or the configured duration; returns the exit status."""
        now = self.server.clock()
        self._wall0, self._sim0 = now, self.world.t
        self._next_heartbeat = 0.0
        self._next_heartbeat_wall = self._next_parent_check = now
        try:
            while not self._stop and self._turn():
                pass
        finally:
            self.server.log(self.summary())
        return 0

    def _turn(self) -> bool:
        """One turn of the loop: time, the queued output, then the sockets. False: stop."""
        s = self.server
        now = s.clock()
        if s.links.connecting:
            s.links.connect_out(now)
        if self._orphaned(now):
            return False
        timeout = self._lockstep_time(now) if self.cfg.lockstep else self._real_time(now)
        s.param_protocol.send_batches(s.links.peers)
        s.faults.flush(s.clock())
        due = s.faults.next_due()
        if due is not None:
            timeout = min(timeout, due - s.clock())
        if any(p.param_queue for p in s.links.peers):
            timeout = 0.0
        if self.cfg.duration is not None and self.world.t >= self.cfg.duration - 1e-9:
            return False
        s.links.poll(timeout)
        return True

    def _orphaned(self, now: float) -> bool:
        """--exit-with-parent: whether the process that started the SITL is gone."""
        parent = self.cfg.parent_pid
        if parent is None or now < self._next_parent_check:
            return False
        self._next_parent_check = now + PARENT_CHECK_S
        if os.getppid() == parent:
            return False
        self.server.log(f"SITL: the process that started it ({parent}) is gone: stopping")
        return True  # orphaned: nobody will stop it

    def _lockstep_time(self, now: float) -> float:
        """Lockstep: only the heartbeat is the loop's (once a second of wall time)."""
        if now >= self._next_heartbeat_wall:
            self.server.heartbeat()
            self._next_heartbeat_wall = now + 1.0
        return min(self._next_heartbeat_wall - now, 0.05)

    def _real_time(self, now: float) -> float:
        """Real time: the physics steps up to now; returns the wall time to the next one."""
        dt, speedup = self.world.dt, self.cfg.speedup
        target = self._sim0 + (now - self._wall0) * speedup
        if target - self.world.t > MAX_LAG_S * speedup:
            self._sim0, self._wall0 = self.world.t, now  # too slow: drop time, do not burst
            target = self.world.t + dt
        while self.world.t + 0.5 * dt <= target:
            if self.world.t + 1e-9 >= self._next_heartbeat:
                self.server.heartbeat()
                self._next_heartbeat += 1.0
            self.step()
        next_step_wall = self._wall0 + (self.world.t + dt - self._sim0) / speedup
        return next_step_wall - self.server.clock()

    def summary(self) -> str:
        """The stop line: what was received, ignored, sent and forwarded."""
        s = self.server
        signing = ""
        if s.verifier is not None or any(s.rx_ignored.values()):
            signing = (f", {s.rx_ignored[Verdict.UNSIGNED]} unsigned and "
                       f"{s.rx_ignored[Verdict.BAD]} badly signed ignored")
        forwarded = f", forwarded {s.forwarded}" if s.forwarded else ""
        return (f"SITL: stopped at t={self.world.t:.2f} s; received {s.rx_messages} messages, "
                f"{s.rx_bad} corrupt frames ignored{signing}; sent {s.tx_messages}{forwarded}")

    def _on_timesync(self, peer: Peer, msg: Message) -> None:
        if msg.tc1 == 0:
            self.server.send(peer, mavlink.MAVLink_timesync_message(
                int(self.world.t * 1e9) + 1, msg.ts1))
