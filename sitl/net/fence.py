"""The board's geofence at work (:mod:`sitl.vehicle.fence`): its FENCE_* parameters, the fence
uploaded through the mission protocol (``MAV_MISSION_TYPE_FENCE``), ``MAV_CMD_DO_FENCE_ENABLE``,
the check at 10 Hz of simulated time and, on a new breach while armed, ArduPilot Rover's action:
the mode change of ``FENCE_ACTION`` (Rover/fence.cpp), AC_Fence's STATUSTEXT ("Circle fence
breached", NOTICE) and a FENCE_STATUS at once (``record_breach``). FENCE_STATUS also goes out
once a second while a fence is enabled, as ArduPilot's extended-status stream carries it, and
SYS_STATUS says the fence present, enabled and healthy (not breached) with
MAV_SYS_STATUS_GEOFENCE, as ArduPilot's does (what MAVProxy's fence module shows).

What this SITL does in the modes the action selects: RTL and LOITER are entered, as ArduPilot
enters them, and the board holds there (rudder centred, sail eased: it navigates nowhere, as in
its AUTO and GUIDED); SmartRTL cannot be entered (the board keeps no path), so its action falls
to the next mode, as Rover's does without a path; Terminate disarms. The ArduPilot board only:
PX4 has its own geofence parameters (GF_*), which this SITL does not have.

A HEARTBEAT goes out at once with the mode the fence took: a real board shows it within a
second (its 1 Hz heartbeat), and so does this SITL on its own time; in lockstep, where its
heartbeat follows the wall clock and the companion's cycles may run simulated time many times
faster, the boat would otherwise sail on in the new mode for many simulated seconds unseen.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.net.commands import CommandHandler, Reply
from sitl.net.links import Message, Peer
from sitl.net.missions import GLOBAL_FRAMES, MissionItem
from sitl.vehicle.ardupilot import ArduPilotBoard, RoverMode
from sitl.vehicle.board import ACCEPTED, CommandResult, Geofence
from sitl.vehicle.fence import (
    CHECK_PERIOD_S,
    Fence,
    FenceSettings,
    action_modes,
    breach_text,
    zones_from_items,
)

if TYPE_CHECKING:  # the server makes its guard
    from sitl.net.server import SitlServer

__all__ = ["FenceGuard"]

m = mavlink
STATUS_PERIOD_S = 1.0  # [s sim] FENCE_STATUS while a fence is enabled
_CANNOT_ENTER = {"SMART_RTL"}  # no path kept: Rover's SmartRTL refuses to start


class FenceGuard:
    """The fence of the server's ArduPilot board (:meth:`tick` after every physics step)."""

    def __init__(self, server: SitlServer) -> None:
        self.server = server
        self.fence = Fence(self._settings())
        self._items: list[MissionItem] | None = None  # the upload the zones were made of
        self._next_check = 0.0
        self._next_status = 0.0

    @staticmethod
    def applies(server: SitlServer) -> bool:
        return isinstance(server.vehicle, ArduPilotBoard)

    def commands(self) -> dict[int, CommandHandler]:
        return {m.MAV_CMD_DO_FENCE_ENABLE: self._do_fence_enable}

    def _settings(self) -> FenceSettings:
        p = self.server.params
        return FenceSettings(enable=p.int("FENCE_ENABLE") == 1, types=p.int("FENCE_TYPE"),
                             action=p.int("FENCE_ACTION"), radius=p["FENCE_RADIUS"],
                             margin=p["FENCE_MARGIN"])

    def _zones_now(self) -> None:
        """The zones of the newest fence upload, in metres from home."""
        items = self.server.missions.mission(m.MAV_MISSION_TYPE_FENCE)
        if items is self._items:
            return
        self._items = items
        home = self.server.cfg.home
        rows = []
        for item in items:
            if item.frame not in GLOBAL_FRAMES:
                continue  # ArduPilot's fence points are latitude/longitude
            east, north, _ = pymap3d.geodetic2enu(item.x * 1e-7, item.y * 1e-7, 0.0,
                                                  home.lat_deg, home.lon_deg, 0.0)
            rows.append((item.command, item.param1, float(north), float(east)))
        self.fence.zones = zones_from_items(rows)

    def _do_fence_enable(self, _peer: Peer, p: list[float]) -> Reply:
        """param1 0 disable, 1 enable, 2 disable the floor (a boat has none)."""
        what = round(p[0])
        if what not in (0, 1, 2):
            return Reply(CommandResult(m.MAV_RESULT_FAILED))
        if what != 2:
            self.fence.enable(what == 1)
            self.server.log(f"SITL: fence {'enabled' if what == 1 else 'disabled'} by command")
        return Reply(ACCEPTED)

    def tick(self) -> None:
        """The 10 Hz check, the action on a new breach, FENCE_STATUS once a second."""
        t = self.server.world.t
        if t + 1e-9 < self._next_check:
            return
        self._next_check = t + CHECK_PERIOD_S
        self.fence.configure(self._settings())
        self._zones_now()
        view = self.server.view()
        new = self.fence.check(view.north_m, view.east_m, int(t * 1000))
        fence = self.fence
        self.server.vehicle.geofence = Geofence(
            present=bool(fence.present),
            enabled=bool(fence.active) and fence.settings.action != 0,
            breached=fence.breaches != 0, arm_refusal=fence.pre_arm_failure())
        if new:
            self._breached(new)
        if self.fence.active and t + 1e-9 >= self._next_status:
            self._next_status = t + STATUS_PERIOD_S
            self.server.broadcast(self.status())

    def _breached(self, new: int) -> None:
        """A new breach: FENCE_STATUS and the text at once; the action if armed."""
        server, fence = self.server, self.fence
        text = breach_text(new)
        server.broadcast(self.status())
        server.statustext(text, m.MAV_SEVERITY_NOTICE)
        vehicle = server.vehicle
        taken = "reported only"
        if vehicle.armed:
            taken = self._act(action_modes(fence.settings.action, fence.breach_distance(new)))
        server.log(f"SITL: {text} ({fence.breach_distance(new):.1f} m past it): {taken}")

    def _act(self, modes: tuple[str, ...]) -> str:
        vehicle = self.server.vehicle
        assert isinstance(vehicle, ArduPilotBoard)
        for name in modes:
            if name == "DISARM":
                vehicle.disarm()
                return "disarmed (FENCE_ACTION Terminate)"
            if name in _CANNOT_ENTER:
                continue
            if name == "RTL" and not vehicle.position_ready(self.server.world.t):
                continue  # RTL needs a home: Rover then holds
            vehicle.set_mode(RoverMode[name])
            self.server.heartbeat()  # the new mode at once (see the module docstring)
            return f"mode {name}"
        return "reported only"

    def status(self) -> Message:
        """FENCE_STATUS: breached or not, how many breaches, of the boundary, when."""
        fence = self.fence
        return m.MAVLink_fence_status_message(
            int(fence.breaches != 0), fence.breach_count,
            m.FENCE_BREACH_BOUNDARY if fence.breach_count else m.FENCE_BREACH_NONE,
            fence.breach_time_ms, m.FENCE_MITIGATE_NONE)
