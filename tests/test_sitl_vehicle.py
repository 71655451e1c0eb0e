"""The pure vehicle behaviour (sitl.vehicle.ardupilot), without sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.vehicle.ardupilot import (
    ParamTable,
    Profile,
    RoverMode,
    StreamScheduler,
    Vehicle,
    mainsail_percent_from_pwm,
    mode_from_px4,
    px4_custom_mode,
)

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
    v = Vehicle(ParamTable())
    _override(v, 0.0, ch3=1765)
    servos, _, u2 = v.model_inputs(0.0)
    assert servos[3] == 1500 and u2 == pytest.approx(math.pi / 4)


def test_each_channel_expires_on_its_own_and_wrong_target_is_ignored():
    v = Vehicle(ParamTable())
    _override(v, 0.0, ch1=1900)
    _override(v, 2.0, ch3=1800)
    assert v.channel_pwm(1, 3.0) == 1900 and v.channel_pwm(1, 3.1) == 1500
    assert v.channel_pwm(3, 4.9) == 1800
    assert not v.rc_override(255, 7, [1000] * 18, 5.0)  # addressed to system 7
    assert v.channel_pwm(2, 5.0) == 1500


def test_reversed_servo_and_mainsail_option_channel():
    v = Vehicle(ParamTable({"SERVO1_REVERSED": 1, "RC6_OPTION": 207}))
    _override(v, 0.0, ch1=2000, ch3=2000, ch6=1750)  # RC6_DZ is 0
    servos, u1, u2 = v.model_inputs(0.0)
    assert servos[0] == 1000 and u1 == pytest.approx(-math.pi / 4)  # the boat turns left
    assert u2 == pytest.approx(math.pi / 4)  # sail from RC6, not the throttle


def test_gcs_sysid_parameter_and_its_old_name():
    v = Vehicle(ParamTable({"SYSID_MYGCS": 42}))
    assert not _override(v, 0.0, sysid=255, ch1=2000)
    assert _override(v, 0.0, sysid=42, ch1=2000)
    assert v.override_count == 1 and v.ignored_override_count == 1


def test_px4_mode_encoding_round_trips():
    for mode in (RoverMode.MANUAL, RoverMode.HOLD, RoverMode.AUTO, RoverMode.RTL):
        c = px4_custom_mode(mode)
        assert mode_from_px4((c >> 16) & 0xFF, (c >> 24) & 0xFF) is mode


def test_actuators_only_in_px4_profile_and_nan_leaves_alone():
    ap = Vehicle(ParamTable())
    assert ap.do_set_actuator([0.5] * 6).result == mavlink.MAV_RESULT_UNSUPPORTED
    px4 = Vehicle(ParamTable(), Profile.PX4)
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
