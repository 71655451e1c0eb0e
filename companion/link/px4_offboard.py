"""``--px4-output offboard`` (PX4 v1.13): steering through something PX4 times out.

The companion steers only in PX4's **Offboard** mode, with a stream of
SET_ACTUATOR_CONTROL_TARGET setpoints (group 0: control 2, yaw, the rudder -1..1; control 3,
throttle, the sail -1 tight .. +1 eased; the others 0), sent through MAVSDK's MavlinkDirect at
every control cycle and at least every ``KEEPALIVE`` seconds between them (:class:`Setpoints`).
PX4 takes each one as the proof of life its offboard check wants
(``commander/HealthAndArmingChecks/checks/offboardCheck.cpp``): with none for
``COM_OF_LOSS_T`` (default 1 s) it leaves Offboard at once for the ``COM_OBL_RC_ACT`` action
(``commander/failsafe/failsafe.cpp``, ``checkModeFallback``; set 5, Hold, for a boat), and its
own controller drives the outputs again. SIGKILL, a crash or a power cut of the companion thus
ends in PX4's failsafe within COM_OF_LOSS_T. Armed, PX4 refuses Offboard until the setpoints
stream (``Commander.cpp``: TEMPORARILY_REJECTED), so switching to it or arming in it streams
safe setpoints for ``OFFBOARD_LEAD`` first ("the signal for more than a second", PX4's
Offboard page).

The stream is the companion's alone: between the loop's commands it repeats the last one for
at most ``HOLD_LAST`` seconds, then safe values (rudder centred, sail eased); when nothing
has called the link for ``SILENT_AFTER`` seconds (a hung loop in a live process) it stops, so
PX4's failsafe acts then too. The hand-back streams safe values until the board reports the
end mode, so the switch never races the failsafe. MAVSDK's Offboard plugin is not used: it
resends the last setpoint at 20 Hz from its own thread for as long as the process lives, a
hung loop included.

SET_ACTUATOR_CONTROL_TARGET in Offboard drives the outputs on PX4 v1.13 only
(``mavlink_receiver.cpp``, offboard_control_mode.actuator). PX4 v1.14 and later dropped the
message with the control-allocation rework; direct actuators in Offboard are there only
through ROS 2 / uXRCE-DDS (OffboardControlMode.direct_actuator with ActuatorServos), which this
link does not speak. Such a board never sees the stream, so it refuses the switch to Offboard
or arming in it, and the refusal names ``--px4-output actuator`` and its cost.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkMessage
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.base import LinkError
from companion.link.px4_modes import MAIN_OFFBOARD
from companion.link.px4_output import SAFE

__all__ = ["HOLD_LAST", "KEEPALIVE", "OFFBOARD_LEAD", "OFFBOARD_REFUSED", "OFFBOARD_RUDDER",
           "OFFBOARD_SAIL", "SILENT_AFTER", "OffboardOutput", "Setpoints"]

OFFBOARD_RUDDER, OFFBOARD_SAIL = 2, 3  # SET_ACTUATOR_CONTROL_TARGET group 0: yaw, throttle
KEEPALIVE = 0.15  # [s] longest gap between setpoints (PX4 wants > 2 Hz; x4 SITL: 0.6 s)
HOLD_LAST = 0.5  # [s] the loop's last command repeated at most this long, then safe values
SILENT_AFTER = 3.0  # [s] nothing called the link this long: the stream stops (PX4 takes over)
OFFBOARD_LEAD = 1.0  # [s] setpoints streamed before asking for Offboard or arming in it
OFFBOARD_REFUSED = (
    "PX4 v1.14 and later no longer take SET_ACTUATOR_CONTROL_TARGET: on such a board run with "
    "--px4-output actuator (DO_SET_ACTUATOR in MANUAL), which PX4 never times out, so after a "
    "companion crash the rudder and sail stay where they were until the boat is disarmed (see "
    "the README, PX4)")


class Setpoints:
    """The Offboard setpoint stream: SET_ACTUATOR_CONTROL_TARGET through MavlinkDirect.

    :meth:`stream` sends at once and keeps streaming: a background thread sends the values
    again whenever ``KEEPALIVE`` seconds pass without a setpoint, the loop's last command for
    ``HOLD_LAST`` seconds, then safe values; it stops by itself once ``alive`` has not been
    called for ``SILENT_AFTER`` seconds outside a call (:meth:`busy`). Each new value gets a
    new ``time_usec``; a repeat keeps its stamp (a lockstep SITL advances only on new ones).
    """

    def __init__(self, direct: Any, target_system: int,
                 clock: Callable[[], float], log: Callable[[str], None]):
        self._direct, self._target, self._clock, self._log = direct, target_system, clock, log
        self._cond = threading.Condition()
        self._values: tuple[float, float] | None = None  # (rudder, sail); None: not streaming
        self._safe = False  # the values are the safe ones (kept for good, not HOLD_LAST)
        self._stamp = 0  # time_usec of the values
        self._set_at = 0.0  # when the companion asked for them
        self._sent_at = -math.inf
        self._alive_at = clock()
        self._in_calls = 0
        self._closed = False
        self._failure: str | None = None  # a send that failed, for the next stream()
        self._while: Callable[[], bool] | None = None  # kept safe: streamed while this holds
        self._thread: threading.Thread | None = None
        self.sent = 0

    @property
    def streaming(self) -> bool:
        with self._cond:
            return self._values is not None

    def alive(self) -> None:
        """The companion called the link: the stream may go on."""
        self._alive_at = self._clock()

    @contextlib.contextmanager
    def busy(self) -> Iterator[None]:
        """A call into the link that may block (a MAVSDK call, a wait): alive throughout."""
        with self._cond:
            self._in_calls += 1
        try:
            yield
        finally:
            with self._cond:
                self._in_calls -= 1
            self.alive()

    def stream(self, rudder: float, sail: float, safe: bool = False) -> None:
        """Send these values now and keep streaming them; raises LinkError if a send failed."""
        with self._cond:
            if self._failure is not None:
                failure, self._failure = self._failure, None
                raise LinkError(failure)
            if self._closed:
                raise LinkError("cannot set the actuators: the PX4 link is not open")
            self._set(rudder, sail, safe)
            self._send()
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="px4-setpoints",
                                                daemon=True)
                self._thread.start()
            self._cond.notify_all()
        self.alive()

    def stop(self, last: tuple[float, float] | None = None) -> bool:
        """Stop streaming, after one more setpoint ``last`` if given; whether it was streaming
        (nothing is sent if it was not)."""
        with self._cond:
            was = self._values is not None
            if was and last is not None and not self._closed:
                self._set(*last, safe=True)
                self._send()
            self._values = None
            self._cond.notify_all()
            return was

    def keep_safe(self, while_: Callable[[], bool]) -> None:
        """Safe values from now on, sent now and streamed until :meth:`stop`, or until
        ``while_()`` no longer holds (the board has left Offboard: the pilot's mode); nothing
        if it is not streaming. A failed send is left for the next :meth:`stream`."""
        with self._cond:
            if self._values is None or self._closed:
                return
            self._set(*SAFE, safe=True)
            self._while = while_
            self._send()
            self._cond.notify_all()

    def close(self) -> None:
        """Nothing is sent after this (before MAVSDK is destroyed)."""
        with self._cond:
            self._closed = True
            self._values = None
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _set(self, rudder: float, sail: float, safe: bool) -> None:
        self._values, self._safe, self._while = (rudder, sail), safe, None
        self._stamp = max(self._stamp + 1, int(self._clock() * 1e6))
        self._set_at = self._clock()

    def _send(self) -> None:
        """One setpoint with the values (the lock held; MavlinkDirect only queues it)."""
        if self._values is None:
            return
        rudder, sail = self._values
        controls = [0.0] * 8
        controls[OFFBOARD_RUDDER], controls[OFFBOARD_SAIL] = rudder, sail
        fields = {"time_usec": self._stamp, "group_mlx": 0, "target_system": self._target,
                  "target_component": mavlink.MAV_COMP_ID_AUTOPILOT1, "controls": controls}
        try:
            self._direct.send_message(MavlinkMessage(
                "SET_ACTUATOR_CONTROL_TARGET", 0, 0, self._target,
                mavlink.MAV_COMP_ID_AUTOPILOT1, json.dumps(fields)))
        except MavlinkDirectError as exc:
            self._failure = f"MAVSDK could not send the Offboard setpoint: {exc.result.name}"
            return
        self._sent_at = self._clock()
        self.sent += 1

    def _run(self) -> None:
        with self._cond:
            while not self._closed:
                if self._values is None:
                    self._cond.wait()
                    continue
                now = self._clock()
                due = self._sent_at + KEEPALIVE
                if now < due:
                    self._cond.wait(due - now)
                    continue
                if self._in_calls == 0 and now - self._alive_at > SILENT_AFTER:
                    self._values = None
                    self._log(f"nothing called the PX4 link for {now - self._alive_at:.1f} s: "
                              "the Offboard setpoints stop, PX4 leaves Offboard after "
                              "COM_OF_LOSS_T (COM_OBL_RC_ACT)")
                    continue
                if self._while is not None and not self._while():
                    self._values = None  # kept safe for a switch the board made otherwise
                    continue
                if not self._safe and now - self._set_at > HOLD_LAST:
                    self._set(*SAFE, safe=True)  # the loop went quiet: safe values only
                self._send()


class OffboardOutput:
    """``--px4-output offboard`` (PX4 v1.13): Offboard setpoints that PX4 times out.

    The steering mode is OFFBOARD; :class:`Setpoints` streams the values, and when the stream
    stops PX4's offboard-loss failsafe takes the boat after COM_OF_LOSS_T.
    """

    name = "offboard"
    steering_mode = "OFFBOARD"
    main_mode = MAIN_OFFBOARD
    released = "safe Offboard setpoints (rudder centred, sail eased) until PX4 leaves Offboard"
    note: str | None = None  # nothing to warn of: PX4 times the setpoints out

    def __init__(self, direct: Any, target_system: int,
                 clock: Callable[[], float], log: Callable[[str], None]):
        self._setpoints = Setpoints(direct, target_system, clock, log)

    def send(self, rudder: float, sail: float) -> None:
        self._setpoints.stream(rudder, sail, safe=(rudder, sail) == SAFE)

    def release(self, steering: Callable[[], bool]) -> None:
        """Still in Offboard (``steering()``): safe setpoints, streamed until :meth:`stop`
        (the end-mode switch seen through), :meth:`close`, or the board leaving Offboard
        otherwise (the pilot's mode). A stream that stopped before the switch would race
        it against PX4's offboard-loss failsafe, COM_OF_LOSS_T later, and a lost or slow
        command would lose: the boat would end in COM_OBL_RC_ACT's mode, not the end mode.
        Out of Offboard (the pilot's mode): one safe setpoint, then nothing. Nothing at all if
        it never streamed."""
        if steering():
            self._setpoints.keep_safe(steering)
        else:
            self._setpoints.stop(last=SAFE)

    def lead(self) -> None:
        """Before switching to Offboard or arming in it: safe setpoints for ``OFFBOARD_LEAD``
        (unless already streaming), as PX4 takes neither before the signal."""
        if not self._setpoints.streaming:
            self._setpoints.stream(*SAFE, safe=True)
            time.sleep(OFFBOARD_LEAD)

    def stop(self) -> None:
        """Out of Offboard (or refused it): no stream left behind."""
        self._setpoints.stop()

    def refused(self, text: str) -> str:
        return f"{text}, although the setpoints have streamed for {OFFBOARD_LEAD:g} s: " \
               f"{OFFBOARD_REFUSED}"

    def alive(self) -> None:
        self._setpoints.alive()

    def busy(self) -> contextlib.AbstractContextManager[None]:
        return self._setpoints.busy()

    def close(self) -> bool:
        """The stream ends (MavlinkDirect only queues a setpoint: nothing stays in flight)."""
        self._setpoints.close()
        return True
