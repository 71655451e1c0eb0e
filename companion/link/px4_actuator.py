"""``--px4-output actuator`` (PX4 v1.14 and later): MAV_CMD_DO_SET_ACTUATOR in PX4's MANUAL.

The rudder goes as param1 and the sail as param2 (-1 tight .. +1 eased) of one command, for
outputs given the functions "Peripheral via Actuator Set 1" and "2" (:class:`Actuators`). PX4
does not time these values out (``src/lib/mixer_module/functions/FunctionActuatorSet.hpp``
keeps them until the next command, in every mode): a companion that dies leaves the rudder and
the sail where it last put them until the boat is disarmed (the outputs' disarmed values) or
the kill switch is used. The run says so when the link opens. Both values go in one command
because PX4 sets all six actuator-set outputs from every DO_SET_ACTUATOR, a NaN as the
output's disarmed value: MAVSDK's ``Action.set_actuator`` (one value, NaN in the others) would
put the other servo to its disarmed value after each command. MavlinkDirect cannot send NaN,
so params 3..6 go as 0 (actuator sets 3..6 belong to this link).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkDirectResult
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.base import LinkError
from companion.link.px4_modes import MAIN_MANUAL
from companion.link.px4_output import SAFE
from companion.link.px4_protocol import ack_result, command_long

__all__ = ["CLOSE_WAIT", "FAIL_AFTER", "ActuatorOutput", "Actuators"]

CLOSE_WAIT = 3.0  # [s] longer than MAVSDK's command timeout (4 tries x 0.5 s)
FAIL_AFTER = 2.0  # [s] every actuator command failing this long (none acked) -> LinkError
# MavlinkDirect results that say nothing about the autopilot's will: the command or its ack lost
_TRANSIENT = frozenset({MavlinkDirectResult.TIMEOUT, MavlinkDirectResult.NO_SYSTEM,
                        MavlinkDirectResult.CONNECTION_ERROR})


class Actuators:
    """MAV_CMD_DO_SET_ACTUATOR through MavlinkDirect's blocking ``send_command``, from a
    thread of its own (``px4-actuators``): the rudder (param1) and the sail (param2) in one
    command, at most one in flight, and only the newest values wait for it.

    A TIMEOUT (MAVSDK's retries lost) sends those values again unless newer ones wait. The
    loop never waits for a command: :meth:`set` only hands the values over. (MAVSDK's
    ``send_command_async`` would spare the thread, but its Python wrapper keeps every
    callback for as long as the plugin lives: 10 a second at 10 Hz, without end.)
    """

    def __init__(self, direct: Any, target_system: int, clock: Callable[[], float]):
        self._direct, self._target, self._clock = direct, target_system, clock
        self._cond = threading.Condition()
        self._waiting: tuple[float, float] | None = None  # the newest values to send
        self._in_flight = False
        self._failing_since: float | None = None  # first failure since the last success
        self._failure = ""
        self._refusal: str | None = None  # for the next check()
        self._stopped = False
        self._thread: threading.Thread | None = None
        self.commanded = False  # anything asked for since open
        self.sent = 0

    def set(self, rudder: float, sail: float) -> None:
        with self._cond:
            self.commanded = True
            self._waiting = (rudder, sail)
            if self._thread is None and not self._stopped:
                self._thread = threading.Thread(target=self._run, name="px4-actuators",
                                                daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def check(self) -> None:
        """Raise :class:`LinkError` for a refusal since the last call, or for every command
        failing (none acknowledged) for more than ``FAIL_AFTER`` seconds."""
        with self._cond:
            if self._refusal is not None:
                refusal, self._refusal = self._refusal, None
                raise LinkError(refusal)
            if self._failing_since is not None:
                failing = self._clock() - self._failing_since
                if failing > FAIL_AFTER:
                    raise LinkError(f"no actuator command acknowledged for {failing:.1f} s "
                                    f"({self._failure}): is the autopilot still there?")

    def wait_idle(self, timeout: float) -> bool:
        """Wait (at most ``timeout``) until nothing waits or is in flight; whether so."""
        with self._cond:
            return self._cond.wait_for(
                lambda: not self._in_flight and self._waiting is None, timeout)

    def drain(self, timeout: float) -> bool:
        """Wait (at most ``timeout``) for what is waiting or in flight, then send nothing;
        whether no command is left in flight (MAVSDK may then be destroyed). A command still
        in flight then (a board gone: MAVSDK retrying) gets ``CLOSE_WAIT`` more to end."""
        idle = self.wait_idle(timeout)
        with self._cond:
            self._stopped = True  # a lost command is not sent again
            self._cond.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join(timeout=0.5 if idle else CLOSE_WAIT)
            return not thread.is_alive()
        return True

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopped or self._waiting is not None)
                if self._stopped or self._waiting is None:
                    return
                values, self._waiting = self._waiting, None
                self._in_flight = True
                self.sent += 1
            result, code = self._command(values)
            with self._cond:
                self._result(result, code, values)
                self._in_flight = False
                self._cond.notify_all()

    def _command(self, values: tuple[float, float]) -> tuple[Any, int | None]:
        """One DO_SET_ACTUATOR, acknowledged or not: MAVSDK's result, the ack's MAV_RESULT."""
        rudder, sail = values  # param7: actuator set 0
        command = command_long(self._target, mavlink.MAV_CMD_DO_SET_ACTUATOR, rudder, sail)
        try:
            ack = self._direct.send_command(command)
        except MavlinkDirectError as exc:
            return exc.result, None
        return MavlinkDirectResult.SUCCESS, ack_result(ack)

    def _result(self, result: Any, code: int | None, values: tuple[float, float]) -> None:
        """What a command's outcome changes (the lock held)."""
        if result == MavlinkDirectResult.SUCCESS:
            if code == mavlink.MAV_RESULT_ACCEPTED:
                self._failing_since = None
            elif self._refusal is None:
                enum = mavlink.enums["MAV_RESULT"].get(code)
                self._refusal = ("the autopilot refused to set the rudder and sail "
                                 f"(DO_SET_ACTUATOR): {enum.name if enum else code}")
        elif result in _TRANSIENT:
            if self._failing_since is None:
                self._failing_since, self._failure = self._clock(), result.name
            if result == MavlinkDirectResult.TIMEOUT and self._waiting is None:
                self._waiting = values  # lost: again, unless newer values wait
        elif self._refusal is None:
            self._refusal = f"MAVSDK could not send the actuator command: {result.name}"


class ActuatorOutput:
    """``--px4-output actuator`` (PX4 v1.14 and later): DO_SET_ACTUATOR in MANUAL.

    The values never expire on PX4, so this output has nothing to keep alive: :meth:`send`
    queues one command (see :class:`Actuators`) and raises :class:`LinkError` for a refusal
    (DENIED, UNSUPPORTED, FAILED ...) since the last call, or once every command has failed
    for ``FAIL_AFTER`` seconds; :meth:`release` leaves the actuators safe (rudder centred,
    sail eased), the end-mode switch that follows being the hand-back proper.
    """

    name = "actuator"
    steering_mode = "MANUAL"
    main_mode = MAIN_MANUAL
    released = "actuators left safe (rudder centred, sail eased)"
    note = ("--px4-output actuator: the rudder and sail are DO_SET_ACTUATOR values, which PX4 "
            "does not time out. If the companion dies (crash, SIGKILL, power) they stay where it "
            "last put them, in every mode, until the boat is disarmed (the outputs' disarmed "
            "values) or the kill switch is used: the person at the radio is then the only "
            "protection. While it runs, stale telemetry still centres the rudder and eases the "
            "sail, and every hand-back leaves them so")

    def __init__(self, direct: Any, target_system: int,
                 clock: Callable[[], float], log: Callable[[str], None]):
        self._actuators = Actuators(direct, target_system, clock)

    def send(self, rudder: float, sail: float) -> None:
        self._actuators.check()
        self._actuators.set(rudder, sail)

    def release(self, steering: Callable[[], bool]) -> None:
        """The safe values, queued and never waited for (a lost command is resent until
        :meth:`close`, which waits at most ``CLOSE_WAIT`` for it), even after a failure
        :meth:`send` reported, in any mode (PX4 keeps them in every one); nothing if the
        companion never commanded the actuators."""
        if self._actuators.commanded:
            self._actuators.set(*SAFE)

    def lead(self) -> None:
        """MANUAL needs nothing first."""

    def stop(self) -> None:
        """Nothing streams."""

    def refused(self, text: str) -> str:
        return text

    def alive(self) -> None:
        pass

    def busy(self) -> contextlib.AbstractContextManager[None]:
        return contextlib.nullcontext()

    def close(self) -> bool:
        """Let the commands in flight end (the hand-back's safe values among them)."""
        return self._actuators.drain(CLOSE_WAIT)
