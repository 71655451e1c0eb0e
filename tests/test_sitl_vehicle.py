"""The pure vehicle behaviour (sitl.vehicle: the common vehicle, the two boards, the
telemetry), without sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.px4_modes import MAIN_AUTO, MAIN_MANUAL, custom_mode, split_custom_mode
from sitl.vehicle.ardupilot import ArduPilotBoard, RoverMode
from sitl.vehicle.board import Vehicle
from sitl.vehicle.messages import BUILDERS, BoatView, build_message
from sitl.vehicle.params import ParamTable
from sitl.vehicle.pwm import mainsail_percent_from_pwm
from sitl.vehicle.px4 import SELECTABLE, Px4Board, Px4Mode
from sitl.vehicle.streams import STREAMED, StreamScheduler

RELEASE_ALL = [0] * 8 + [65535] * 10


def _override(v: Vehicle, t: float, sysid: int = 255, **chans: int) -> bool:
    values = [65535] * 18
    for name, value in chans.items():
        values[int(name[2:]) - 1] = value
    return v.rc_override(sysid, 1, values, t)


def test_sail_mapping_matches_ardupilot():
    assert mainsail_percent_from_pwm(1530, 1500, 2000, 30) == 0.0
    assert mainsail_percent_from_pwm(2000, 1500, 2000, 30) == 100.0
    assert mainsail_percent_from_pwm(1765, 1500, 2000, 30) == pytest.approx(50.0)
    v = ArduPilotBoard(ParamTable())
    _override(v, 0.0, ch3=1765)
    servos, _, u2 = v.model_inputs(0.0)
    assert servos[3] == 1500 and u2 == pytest.approx(math.pi / 4)


def test_each_channel_expires_on_its_own_and_wrong_target_is_ignored():
    v = ArduPilotBoard(ParamTable())
    _override(v, 0.0, ch1=1900)
    _override(v, 2.0, ch3=1800)
    assert v.channel_pwm(1, 3.0) == 1900 and v.channel_pwm(1, 3.1) == 1500
    assert v.channel_pwm(3, 4.9) == 1800
    assert not v.rc_override(255, 7, [1000] * 18, 5.0)  # addressed to system 7
    assert v.channel_pwm(2, 5.0) == 1500


def test_reversed_servo_and_mainsail_option_channel():
    v = ArduPilotBoard(ParamTable({"SERVO1_REVERSED": 1, "RC6_OPTION": 207}))
    _override(v, 0.0, ch1=2000, ch3=2000, ch6=1750)  # RC6_DZ is 0
    servos, u1, u2 = v.model_inputs(0.0)
    assert servos[0] == 1000 and u1 == pytest.approx(-math.pi / 4)  # the boat turns left
    assert u2 == pytest.approx(math.pi / 4)  # sail from RC6, not the throttle


def test_gcs_sysid_parameter_and_its_old_name():
    v = ArduPilotBoard(ParamTable({"SYSID_MYGCS": 42}))
    assert not _override(v, 0.0, sysid=255, ch1=2000)
    assert _override(v, 0.0, sysid=42, ch1=2000)
    assert v.override_count == 1 and v.ignored_override_count == 1


def test_px4_mode_encoding_round_trips():
    for mode in SELECTABLE:
        assert Px4Mode.from_main_sub(*split_custom_mode(int(mode))) is mode
    assert int(Px4Mode.AUTO_LOITER) == custom_mode(MAIN_AUTO, 3)
    assert Px4Mode.from_main_sub(MAIN_AUTO, 0) is Px4Mode.AUTO_LOITER  # AUTO alone: LOITER
    assert Px4Mode.from_main_sub(MAIN_MANUAL, 3) is None  # a sub mode only under AUTO
    assert Px4Mode.from_main_sub(3, 0) is None  # POSCTL: only a failsafe's action here
    refused = Px4Board(ParamTable()).set_main_sub(3, 0)
    assert refused.text == "Mode 3/0 not supported"


def test_each_board_has_its_own_modes():
    ap, px4 = ArduPilotBoard(ParamTable()), Px4Board(ParamTable())
    assert ap.mode is RoverMode.MANUAL and px4.mode is Px4Mode.MANUAL  # INITIAL_MODE 0
    assert ap.set_mode_message(int(RoverMode.HOLD)).ok and ap.heartbeat().custom_mode == 4
    assert px4.set_mode_message(int(Px4Mode.AUTO_LOITER)).ok
    assert px4.heartbeat().custom_mode == int(Px4Mode.AUTO_LOITER)
    assert px4.heartbeat().autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert ap.heartbeat().autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert ap.autonomous_hold() and px4.autonomous_hold()  # both hold: rudder centred, eased
    assert ap.servo_outputs(0.0)[3] == px4.servo_outputs(0.0)[3] == 2000
    # the SITL's INITIAL_MODE and MODEn are in Rover's numbers on both boards
    assert Px4Board(ParamTable({"INITIAL_MODE": 4})).mode is Px4Mode.AUTO_LOITER
    assert not px4.select_mode_number(3).ok  # Rover's STEERING: no PX4 mode does it here


def test_actuators_only_in_px4_profile_and_nan_leaves_alone():
    ap = ArduPilotBoard(ParamTable())
    assert ap.do_set_actuator([0.5] * 6).result == mavlink.MAV_RESULT_UNSUPPORTED
    px4 = Px4Board(ParamTable())
    assert px4.do_set_actuator([0.5, -1.0] + [math.nan] * 4).ok
    assert px4.do_set_actuator([math.nan, math.nan] + [math.nan] * 4).ok
    servos, u1, u2 = px4.model_inputs(0.0)
    assert servos[0] == 1750 and u1 == pytest.approx(0.5 * math.pi / 4) and u2 == 0.0
    assert px4.do_set_actuator([2.0] + [math.nan] * 5).result == mavlink.MAV_RESULT_DENIED


def test_scheduler_defaults_and_stop():
    s = StreamScheduler()
    first = s.due(0.0)
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE in first and not s.due(0.5)
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE in s.due(1.0)
    s.request_data_stream(mavlink.MAV_DATA_STREAM_ALL, 0, start=False)
    assert s.due(5.0) == []
    assert s.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000).ok  # 50 Hz refused,
    assert not s.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 19_999).ok  # not at 50


def _view(t: float, gps_ok: bool = True) -> BoatView:
    return BoatView(t, 48.39, -4.48, 0.0, 1.0, 2.0, 0.5, 1.5, 1.0, 0.1, 270.0, 3.0, 4.0, -40.0,
                    gps_ok=gps_ok)


def test_every_streamed_message_has_a_builder_and_an_unknown_id_none():
    v = ArduPilotBoard(ParamTable())
    assert set(STREAMED) | {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION} == set(BUILDERS)
    for msg_id in BUILDERS:
        msgs = build_message(msg_id, v, _view(10.0), comm_errors=70_000)
        assert msgs and all(m.id == msg_id for m in msgs)
    assert build_message(mavlink.MAVLINK_MSG_ID_HEARTBEAT, v, _view(10.0)) == []
    status = build_message(mavlink.MAVLINK_MSG_ID_SYS_STATUS, v, _view(10.0), 70_000)[0]
    assert status.errors_comm == 65535


def test_positions_wait_for_the_estimate_and_stop_in_a_gps_dropout():
    v = ArduPilotBoard(ParamTable())
    m = mavlink
    early, dropout = _view(v.ekf_settle_s - 0.1), _view(10.0, gps_ok=False)
    assert build_message(m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, v, early) == []
    assert build_message(m.MAVLINK_MSG_ID_HOME_POSITION, v, early) == []
    assert build_message(m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, v, early)  # raw GPS: no EKF
    for msg_id in (m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        assert build_message(msg_id, v, dropout) == []
    gps = build_message(m.MAVLINK_MSG_ID_GPS_RAW_INT, v, dropout)[0]
    assert gps.fix_type == m.GPS_FIX_TYPE_NO_FIX
    status = build_message(m.MAVLINK_MSG_ID_SYS_STATUS, v, early)[0]
    assert not status.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_GPS
