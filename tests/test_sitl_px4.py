"""The SITL's PX4 board without sockets (sitl.vehicle.px4): Offboard and PX4's offboard-loss
failsafe as PX4's commander does them, and DO_SET_ACTUATOR, against the setpoint layout the
companion's PX4 link sends (moved from tests/test_link_px4.py with the board's own mode type)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytest.importorskip("mavsdk")

from companion.link.px4 import OFFBOARD_RUDDER, OFFBOARD_SAIL
from sitl.vehicle.params import ParamTable
from sitl.vehicle.profile import Profile
from sitl.vehicle.px4 import Px4Board, Px4Mode

COM_OF_LOSS_T = 1.0  # [s] PX4's default, the SITL's too


def _main_mode(msg) -> int:
    return (msg.custom_mode >> 16) & 0xFF  # PX4: main << 16 | sub << 24


def _offboard_boat(action: int = 0) -> Px4Board:
    v = Px4Board(ParamTable({"COM_OBL_RC_ACT": action}, Profile.PX4), 0.0)
    assert v.mode is Px4Mode.OFFBOARD  # boots in Offboard, disarmed
    return v


def _setpoint(v: Px4Board, t: float, rudder: float = 0.5, sail: float = -1.0) -> None:
    controls = [0.0] * 8
    controls[OFFBOARD_RUDDER], controls[OFFBOARD_SAIL] = rudder, sail
    v.offboard_setpoint(0, controls, round(t * 1e6), t)
    v.tick(t)


def test_sitl_px4_offboard_needs_the_stream_and_fails_safe_after_com_of_loss_t():
    v = _offboard_boat(action=5)  # Hold
    assert "Arm: no offboard signal" in v.arm(1.0).text  # arming in Offboard needs the stream
    assert v.set_mode(Px4Mode.AUTO_LOITER).ok and v.arm(1.0).ok
    refused = v.set_mode(Px4Mode.OFFBOARD)  # armed, no setpoints: PX4 refuses Offboard
    assert refused.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert refused.text == "Switching to Offboard is currently not available"
    _setpoint(v, 1.0)
    assert v.set_mode(Px4Mode.OFFBOARD).ok
    _setpoint(v, 1.1)
    assert v.servo_outputs(1.1)[0] == 1750 and v.servo_outputs(1.1)[3] == 1000  # steered
    # no setpoint for COM_OF_LOSS_T: Hold at once, rudder centred, sail eased, and it says so
    assert v.tick(1.1 + COM_OF_LOSS_T) is None and v.failsafe is None
    note = v.tick(1.11 + COM_OF_LOSS_T)
    assert note is not None and note.text == "Failsafe activated" and v.failsafe == "Hold"
    assert note.log.startswith("offboard signal lost at t=2.11 s (last setpoint: 1.10 s")
    hb = v.heartbeat()
    assert (_main_mode(hb), hb.custom_mode >> 24) == (4, 3)  # AUTO.LOITER
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert v.servo_outputs(2.2)[0] == 1500 and v.servo_outputs(2.2)[3] == 2000
    # the setpoints come back: Offboard again (the pilot's mode never changed)
    _setpoint(v, 3.0)
    assert v.failsafe is None and _main_mode(v.heartbeat()) == 6
    assert v.servo_outputs(3.0)[0] == 1750
    # the pilot picks a mode: that is the mode, failsafe or not
    v.tick(4.5)
    assert v.failsafe == "Hold" and v.set_mode(Px4Mode.MANUAL).ok
    assert v.failsafe is None and _main_mode(v.heartbeat()) == 1


@pytest.mark.parametrize(("action", "main", "armed", "sail_pwm"), [
    (0, 3, True, 2000),  # PX4's default: Position mode (POSCTL), sticks neutral: stop
    (3, 4, True, 2000),  # Return
    (7, 6, False, 1000),  # Disarm: disarmed in Offboard, the radio's (sheet tight) again
])
def test_sitl_px4_offboard_loss_takes_the_com_obl_rc_act_action(action, main, armed,
                                                                sail_pwm):
    v = _offboard_boat(action)
    _setpoint(v, 1.0)
    assert v.arm(1.0).ok
    _setpoint(v, 1.05)
    note = v.tick(1.1 + COM_OF_LOSS_T)
    assert note is not None and note.text == "Failsafe activated"
    assert _main_mode(v.heartbeat()) == main and v.armed is armed
    assert v.servo_outputs(3.0)[0] == 1500 and v.servo_outputs(3.0)[3] == sail_pwm


def test_sitl_px4_profile_takes_do_set_actuator_in_manual():
    """The actuator output's contract with the SITL's PX4 profile: in MANUAL, armed,
    DO_SET_ACTUATOR param1 steers and param2 sets the sail, and the values stay (PX4 keeps
    them) in whatever mode follows."""
    v = _offboard_boat()
    assert v.set_mode(Px4Mode.MANUAL).ok and v.arm(1.0).ok
    assert v.do_set_actuator([0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).ok
    v.tick(1.1)
    assert v.servo_outputs(1.1)[0] == 1750 and v.servo_outputs(1.1)[3] == 2000
    assert v.do_set_actuator([-1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).ok
    assert v.servo_outputs(1.2)[0] == 1000 and v.servo_outputs(1.2)[3] == 1000
    assert v.set_mode(Px4Mode.AUTO_LOITER).ok
    assert v.servo_outputs(1.3)[0] == 1000  # no timeout, no mode takes them back
    assert not v.do_set_actuator([2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).ok  # out of -1..1
    assert not v.do_set_actuator([0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0]).ok  # only set 0 exists
