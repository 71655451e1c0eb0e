"""The ArduPilot Rover-sailboat link: pymavlink, RC_CHANNELS_OVERRIDE in MANUAL.

ArduPilot obeys RC overrides only from its GCS system id (MAV_GCS_SYSID, formerly
SYSID_MYGCS, default 255), so the companion speaks as that system id, from component 191
(MAV_COMP_ID_ONBOARD_COMPUTER), with a MAV_TYPE_ONBOARD_CONTROLLER heartbeat at 1 Hz. An
override lasts RC_OVERRIDE_TIME (3 s) on the board: if the companion dies, the channels fall
back to the radio by themselves.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import threading
import time
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link.actuators import (
    PwmMap,
    normalized_rudder,
    normalized_sail,
    rudder_pwm,
    sail_pwm,
)
from companion.link.base import Actuation, LinkError, TelemetryBox
from companion.link.telemetry import Telemetry
from companion.link.tlog import TlogWriter

__all__ = ["ROVER_MODES", "ArduPilotLink"]

mavlink = mavutil.mavlink
ROVER_MODES = {name: number for number, name in mavutil.mode_mapping_rover.items()}
COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
_IGNORE, _RELEASE = 65535, 0  # RC_CHANNELS_OVERRIDE, channels 1-8
# streams the loop needs (message id -> share of the control rate)
_STREAMS = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_WIND: 0.2,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.2,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 0.2,
}
MAX_STREAM_HZ = 25.0  # per stream, what a board at SCHED_LOOP_RATE 50 grants


def _deg_e7(value: int) -> float:
    return value * 1e-7


class ArduPilotLink:
    autopilot = "ardupilot"
    manual_mode = "MANUAL"
    end_modes = tuple(ROVER_MODES)
    released = "overrides released"

    def __init__(
        self,
        url: str,
        pwm: PwmMap | None = None,
        gcs_sysid: int = 255,
        tlog: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] = lambda _line: None,
    ):
        self.url, self.pwm, self.gcs_sysid = url, pwm or PwmMap(), gcs_sysid
        self._clock, self._log = clock, log
        self._tlog_path = tlog
        self._tlog: TlogWriter | None = None
        self._box = TelemetryBox()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._acks: dict[int, int] = {}
        self._ack_cond = threading.Condition()
        self._params: dict[str, float] = {}
        self.statustext: list[str] = []
        self.target_system, self.target_component = 1, 1
        self.conn = None
        self.bad_frames = 0

    # --- connection -------------------------------------------------------------------
    def open(self, timeout: float = 10.0) -> None:
        try:
            self.conn = mavutil.mavlink_connection(
                self.url, source_system=self.gcs_sysid, source_component=COMPANION_COMPONENT,
                dialect="ardupilotmega", autoreconnect=True)
        except Exception as exc:  # pymavlink raises bare OSErrors and others for bad URLs
            raise LinkError(f"cannot open {self.url}: {exc}") from None
        if self._tlog_path:
            self._tlog = TlogWriter(self._tlog_path)
            self.conn.mav.set_send_callback(lambda msg: self._tlog.write(msg.get_msgbuf()))
        self._spawn(self._receive, "mavlink-rx")
        self._spawn(self._heartbeat, "mavlink-heartbeat")
        if not self._box.wait_for(lambda tel: math.isfinite(tel.heartbeat_at), timeout):
            self.close()
            raise LinkError(f"no heartbeat from an autopilot on {self.url} within "
                            f"{timeout:g} s: is it connected and sending?")

    def _spawn(self, target: Callable[[], None], name: str) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        if self.conn is not None:
            self.conn.close()
        if self._tlog is not None:
            self._tlog.close()

    def _send(self, method: str, *args) -> None:
        try:
            with self._send_lock:
                getattr(self.conn.mav, method)(*args)
        except (OSError, struct.error) as exc:  # a serial port gone, a value out of range
            raise LinkError(f"cannot send on {self.url}: {exc}") from None

    def _heartbeat(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(LinkError):  # the loop notices a dead link
                self._send("heartbeat_send", mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                           mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
            self._stop.wait(1.0)

    # --- receiving --------------------------------------------------------------------
    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            if self._tlog is not None:
                self._tlog.write(msg.get_msgbuf())
            if msg.get_srcSystem() != self.target_system and msg.get_type() != "HEARTBEAT":
                continue
            handler = getattr(self, f"_on_{msg.get_type().lower()}", None)
            if handler is not None:
                handler(msg, self._clock())

    def _on_heartbeat(self, msg, now: float) -> None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != 1:
            return  # ground stations, companions, other components
        self.target_system = msg.get_srcSystem()
        mode = mavutil.mode_mapping_rover.get(msg.custom_mode, f"MODE{msg.custom_mode}")
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self._box.update(heartbeat_at=now, mode=mode, armed=armed)

    def _on_global_position_int(self, msg, now: float) -> None:
        tel = self._box.get()
        yaw = tel.yaw_ned
        if not math.isfinite(yaw) and msg.hdg != 65535:
            yaw = math.radians(msg.hdg / 100.0)
        self._box.update(position_at=now, boot_time=msg.time_boot_ms / 1000.0,
                         latitude_deg=_deg_e7(msg.lat), longitude_deg=_deg_e7(msg.lon),
                         velocity_north=msg.vx / 100.0, velocity_east=msg.vy / 100.0, yaw_ned=yaw)

    def _on_attitude(self, msg, now: float) -> None:
        self._box.update(attitude_at=now, yaw_ned=msg.yaw % (2 * math.pi),
                         yaw_rate_ned=msg.yawspeed)

    def _on_local_position_ned(self, msg, now: float) -> None:
        self._box.update(position_ready=True)  # ArduPilot sends it only once the EKF is ready

    def _on_wind(self, msg, now: float) -> None:
        self._box.update(wind_at=now, wind_speed=msg.speed,
                         wind_from_compass_deg=msg.direction % 360.0)

    def _on_command_ack(self, msg, now: float) -> None:
        with self._ack_cond:
            self._acks[msg.command] = msg.result
            self._ack_cond.notify_all()

    def _on_statustext(self, msg, now: float) -> None:
        self.statustext.append(msg.text)
        self._log(f"autopilot: {msg.text}")

    def _on_param_value(self, msg, now: float) -> None:
        with self._ack_cond:
            self._params[msg.param_id] = msg.param_value
            self._ack_cond.notify_all()

    # --- the Link interface -----------------------------------------------------------
    def telemetry(self) -> Telemetry:
        return self._box.get()

    def wait_telemetry(self, after_boot_time: float, timeout: float) -> Telemetry:
        return self._box.wait_position(after_boot_time, timeout)

    def request_rates(self, hz: float) -> None:
        """SET_MESSAGE_INTERVAL per message (ArduPilot streams all at 1 Hz until asked), and
        REQUEST_DATA_STREAM as the fallback older firmware understands."""
        for msg_id, share in _STREAMS.items():
            rate = min(MAX_STREAM_HZ, max(1.0, hz * share))
            name = mavlink.mavlink_map[msg_id].msgname
            try:  # acknowledged, re-sent until it is: a lost request would leave it at 1 Hz
                self._command_wait(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate),
                                   3.0, f"stream {name} at {rate:g} Hz")
            except LinkError as exc:
                self._log(f"{exc}; the loop predicts further between its samples")
        for stream in (mavlink.MAV_DATA_STREAM_POSITION, mavlink.MAV_DATA_STREAM_EXTRA1):
            self._send("request_data_stream_send", self.target_system, self.target_component,
                       stream, int(min(MAX_STREAM_HZ, hz)), 1)

    def _command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        with self._ack_cond:
            self._acks.pop(command, None)
        self._send("command_long_send", self.target_system, self.target_component, command,
                   0, *p)

    def _command_wait(self, command: int, params: tuple, timeout: float, what: str) -> None:
        deadline = self._clock() + timeout
        while True:
            self._command(command, *params)
            with self._ack_cond:
                self._ack_cond.wait_for(lambda: command in self._acks, 0.5)
                result = self._acks.get(command)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return
            if result is not None and result != mavlink.MAV_RESULT_IN_PROGRESS:
                why = self.statustext[-1] if self.statustext else f"result {result}"
                raise LinkError(f"the autopilot refused to {what}: {why}")
            if self._clock() > deadline:
                raise LinkError(f"the autopilot did not answer the request to {what} within "
                                f"{timeout:g} s")

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None:
        """The board's value of ``name``, or None if it does not answer (asked ``tries``
        times: on a link losing 20 % each way a round trip fails one time in three, and a
        missing value is a refusal, so ask until that is vanishingly rare)."""
        with self._ack_cond:
            self._params.pop(name, None)
        for _ in range(tries):
            self._send("param_request_read_send", self.target_system, self.target_component,
                       name.encode(), -1)
            with self._ack_cond:
                if self._ack_cond.wait_for(lambda: name in self._params, timeout):
                    return self._params[name]
        return None

    def set_mode(self, mode: str, timeout: float = 3.0) -> None:
        if mode not in ROVER_MODES:
            raise LinkError(f"unknown Rover mode {mode!r} (known: {', '.join(ROVER_MODES)})")
        self._command_wait(mavlink.MAV_CMD_DO_SET_MODE,
                           (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ROVER_MODES[mode]),
                           timeout, f"switch to {mode}")
        if not self._box.wait_for(lambda tel: tel.mode == mode, timeout):
            raise LinkError(f"the autopilot accepted {mode} but still reports "
                            f"{self._box.get().mode}")

    def arm(self, timeout: float = 5.0) -> None:
        # ArduPilot refuses to arm unless the steering and throttle sticks are neutral
        self._override({self.pwm.rudder.number: self.pwm.rudder.trim,
                        self.pwm.sail.number: self.pwm.sail.trim})
        time.sleep(0.1)
        self._command_wait(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), timeout, "arm")

    def _override(self, channels: dict[int, int]) -> None:
        values = [_IGNORE] * 8
        for number, pwm in channels.items():
            if not 1 <= number <= len(values):  # 0 would index channel 8, silently
                raise LinkError(f"RC{number}: an RC override reaches channels 1..8 only; map "
                                "steering and the mainsail to 1..8")
            values[number - 1] = pwm
        self._send("rc_channels_override_send", self.target_system, self.target_component,
                   *values)

    def send(self, rudder: float, sail: float) -> Actuation:
        r, s = rudder_pwm(rudder, self.pwm), sail_pwm(sail, self.pwm)
        self._override({self.pwm.rudder.number: r, self.pwm.sail.number: s})
        return Actuation(normalized_rudder(rudder), 2.0 * normalized_sail(sail) - 1.0, r, s)

    def send_safe(self) -> Actuation:
        return self.send(0.0, math.pi / 2)

    def release(self) -> None:
        self._override({self.pwm.rudder.number: _RELEASE, self.pwm.sail.number: _RELEASE})
