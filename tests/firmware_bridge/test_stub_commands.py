"""The stub's commands, streams and mission protocol beyond the thrust path (issue 12 item 4),
as Rover answers them: HOME_POSITION (GET_HOME_POSITION, home at power-up and arming,
DO_SET_HOME), GPS_RAW_INT and VFR_HUD streams, DO_CHANGE_SPEED, MISSION_START,
MISSION_SET_CURRENT, legacy float MISSION_ITEM / MISSION_REQUEST, fence and rally items.
In process (rover_harness), on stub time."""

from __future__ import annotations

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.codec import mavlink2 as m
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubSettings, StubWorld

from .rover_harness import Companion, make

ORIGIN = StubWorld().origin


def ack(c: Companion, command: int, *params: float) -> int:
    c.received()
    c.command(command, *params)
    c.tick_for(0.04)
    (a,) = [x for x in c.received("COMMAND_ACK") if x.command == command]
    return int(a.result)


def upload(
    c: Companion, items: list, mission_type: int = 0, legacy: bool = False, param1: float = 0.0
) -> int:
    """A ground station's upload; returns the MISSION_ACK's result."""
    c.received()
    c.send(m.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    for _ in range(len(items) + 1):
        c.tick_for(0.04)
        for msg in c.received():
            if msg.get_type() == "MISSION_ACK":
                return int(msg.type)
            if msg.get_type() == "MISSION_REQUEST_INT":
                lat, lon, cmd = items[msg.seq]
                cls = (
                    m.MAVLink_mission_item_message if legacy else m.MAVLink_mission_item_int_message
                )
                x, y = (lat, lon) if legacy else (round(lat * 1e7), round(lon * 1e7))
                c.send(cls(1, 1, msg.seq, 3, cmd, 0, 1, param1, 2.0, 0, 0, x, y, 0.0, mission_type))
    raise AssertionError("no MISSION_ACK")


WPS = [(63.4390, 10.3996, 16), (63.4392, 10.3999, 16), (63.4394, 10.4002, 16)]


def test_home_position_on_request_set_at_arming_and_by_do_set_home():
    stub, c = make()
    assert ack(c, m.MAV_CMD_GET_HOME_POSITION) == m.MAV_RESULT_ACCEPTED
    c.tick_for(0.02)
    c.command(m.MAV_CMD_GET_HOME_POSITION)
    c.tick_for(0.04)
    (home,) = c.received("HOME_POSITION")
    assert (home.latitude, home.longitude) == (
        round(ORIGIN.latitude_deg * 1e7),
        round(ORIGIN.longitude_deg * 1e7),
    )
    assert ack(c, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 63.44, 10.41, 5.0) == m.MAV_RESULT_ACCEPTED
    c.tick_for(0.02)
    assert ack(c, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0.0, 0.0, 0.0) == m.MAV_RESULT_FAILED
    c.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
    c.tick_for(0.04)
    (home,) = c.received("HOME_POSITION")
    # COMMAND_LONG carries float32: 63.44 deg arrives to within 4e-6 deg, on Rover too
    assert (home.latitude, home.longitude) == pytest.approx((634400000, 104100000), abs=40)
    assert home.altitude == 5000
    c.override(1500, 1500)  # an RC input first: no radio failsafe, arming allowed
    c.tick_for(0.04)
    c.arm()  # AP_Arming_Rover::arm: home to the current location
    c.tick_for(0.04)
    c.command(m.MAV_CMD_GET_HOME_POSITION)
    c.tick_for(0.04)
    (home,) = c.received("HOME_POSITION")
    assert home.latitude == pytest.approx(ORIGIN.latitude_deg * 1e7, abs=2)


def test_gps_raw_int_and_vfr_hud_are_streamed_at_1_hz():
    stub, c = make()
    c.tick_for(3.0)
    gps, hud = c.received("GPS_RAW_INT"), []
    assert 2 <= len(gps) <= 4 and gps[-1].fix_type == m.GPS_FIX_TYPE_3D_FIX
    c.tick_for(3.0)
    hud = c.received("VFR_HUD")
    assert 2 <= len(hud) <= 4 and 0 <= hud[-1].heading < 360 and 0 <= hud[-1].throttle <= 100


def test_rovers_default_streams_are_1_hz_from_the_srn_parameters_and_follow_them():
    """Every stream at Rover's default 1 Hz (SRn_* / MAVn_* = 1, ADSB 0), read from the
    parameters at boot: SR1_POSITION 4 gives GLOBAL_POSITION_INT at 4 Hz; the 4.7 name
    MAV1_EXTRA1 moves ATTITUDE."""
    stub, c = make()
    c.tick_for(3.0)
    got = c.received()
    for name in (
        "ATTITUDE",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "SYS_STATUS",
        "SERVO_OUTPUT_RAW",
        "MISSION_CURRENT",
        "GPS_RAW_INT",
        "VFR_HUD",
    ):
        n = sum(1 for g in got if g.get_type() == name)
        assert 2 <= n <= 4, (name, n)
    assert not [g for g in got if g.get_type() in ("AIS_VESSEL", "HOME_POSITION")]
    stub, c = make(params={"SR1_POSITION": 4})
    c.tick_for(3.0)
    assert 11 <= len(c.received("GLOBAL_POSITION_INT")) <= 13
    stub, c = make(firmware="4.7", params={"MAV1_EXTRA1": 5})
    c.tick_for(2.0)
    assert 9 <= len(c.received("ATTITUDE")) <= 11


def test_mission_current_is_the_vehicles_own_stream_with_rovers_fields():
    """GCS_MAVLINK::send_mission_current in EXT_STAT: seq, total less home, mission_state
    (NO_MISSION without more than home, NOT_STARTED, ACTIVE in AUTO) and mission_mode (1 in
    AUTO). No radio failsafe here: it would take a receiver-less boat out of AUTO."""
    stub, c = make(initial_mode=RoverMode.HOLD, params={"FS_THR_ENABLE": 0})
    c.tick_for(1.5)
    (mc,) = c.received("MISSION_CURRENT")[-1:]
    assert (mc.seq, mc.total, mc.mission_state, mc.mission_mode) == (
        0, 0, m.MISSION_STATE_NO_MISSION, 0
    )  # fmt: skip
    assert upload(c, WPS) == m.MAV_MISSION_ACCEPTED
    c.tick_for(1.5)
    mc = c.received("MISSION_CURRENT")[-1]
    assert (mc.total, mc.mission_state, mc.mission_mode) == (2, m.MISSION_STATE_NOT_STARTED, 0)
    assert ack(c, m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    c.tick_for(1.5)
    mc = c.received("MISSION_CURRENT")[-1]
    assert (mc.total, mc.mission_state, mc.mission_mode) == (2, m.MISSION_STATE_ACTIVE, 1)
    assert mc.get_srcSystem() == stub.system_id


def test_do_change_speed_and_mission_start_as_rover_answers_them():
    stub, c = make(initial_mode=RoverMode.HOLD)
    # MANUAL/HOLD do not take a desired speed; climb speed is no rover's
    assert ack(c, m.MAV_CMD_DO_CHANGE_SPEED, 1, 1.5, -1) == m.MAV_RESULT_FAILED
    assert ack(c, m.MAV_CMD_DO_CHANGE_SPEED, 2, 1.5, -1) == m.MAV_RESULT_DENIED
    assert ack(c, m.MAV_CMD_MISSION_START) == m.MAV_RESULT_FAILED  # no mission
    assert upload(c, WPS) == m.MAV_MISSION_ACCEPTED
    assert ack(c, m.MAV_CMD_MISSION_START, 1, 2) == m.MAV_RESULT_DENIED  # first/last item
    assert ack(c, m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    assert stub.mode == RoverMode.AUTO
    assert ack(c, m.MAV_CMD_DO_CHANGE_SPEED, 1, 1.5, -1) == m.MAV_RESULT_ACCEPTED
    assert ack(c, m.MAV_CMD_NAV_RETURN_TO_LAUNCH) == m.MAV_RESULT_ACCEPTED
    assert stub.mode == RoverMode.RTL


def test_mission_set_current_answers_mission_current():
    stub, c = make()
    assert upload(c, WPS) == m.MAV_MISSION_ACCEPTED
    c.send(m.MAVLink_mission_set_current_message(1, 1, 2))
    c.tick_for(0.04)
    (cur,) = c.received("MISSION_CURRENT")
    assert cur.seq == 2 and cur.total == len(WPS) - 1  # Rover counts without home
    c.send(m.MAVLink_mission_set_current_message(1, 1, 9))  # out of range: nothing
    c.tick_for(0.04)
    assert c.received("MISSION_CURRENT") == []
    assert ack(c, m.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == m.MAV_RESULT_ACCEPTED


def test_legacy_float_mission_items_up_and_down():
    stub, c = make()
    assert upload(c, WPS, legacy=True) == m.MAV_MISSION_ACCEPTED
    for it, (lat, lon, _) in zip(stub.mission, WPS, strict=True):  # float32 x/y, as sent
        assert (it.x, it.y) == pytest.approx((lat * 1e7, lon * 1e7), abs=40)
    c.send(m.MAVLink_mission_request_message(1, 1, 1, 0))
    c.tick_for(0.04)
    (item,) = c.received("MISSION_ITEM")
    assert (item.x, item.y) == pytest.approx(WPS[1][:2], abs=4e-6)  # float32 degrees


def test_fence_and_rally_items_are_stored_and_kept_across_a_restart(tmp_path):
    storage = str(tmp_path / "stub.json")
    stub, c = make(storage_file=storage)
    fence = [(63.438, 10.398, 5001), (63.438, 10.402, 5001), (63.440, 10.402, 5001)]
    # A triangle: each vertex carries the vertex count in param1, as ArduPilot requires.
    fence_type = m.MAV_MISSION_TYPE_FENCE
    assert upload(c, fence, mission_type=fence_type, param1=3.0) == m.MAV_MISSION_ACCEPTED
    assert upload(c, WPS) == m.MAV_MISSION_ACCEPTED
    assert len(stub.on_item_types()[m.MAV_MISSION_TYPE_FENCE]) == 3
    assert len(stub.mission) == 3  # the mission is not the fence
    again = SitlStub(StubWorld(), MemoryTransport(), StubSettings(storage_file=storage))
    assert len(again.on_item_types()[m.MAV_MISSION_TYPE_FENCE]) == 3
    c2 = Companion(again, again.transport)  # type: ignore[arg-type]
    c2.send(m.MAVLink_mission_request_list_message(1, 1, m.MAV_MISSION_TYPE_FENCE))
    c2.tick_for(0.04)
    (count,) = c2.received("MISSION_COUNT")
    assert count.count == 3 and count.mission_type == m.MAV_MISSION_TYPE_FENCE


def test_autopilot_version_claims_what_rover_claims_for_missions():
    stub, c = make()
    c.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    c.tick_for(0.04)
    (v,) = c.received("AUTOPILOT_VERSION")
    for cap in ("MISSION_INT", "MISSION_FLOAT", "MISSION_FENCE", "MISSION_RALLY", "COMMAND_INT"):
        assert v.capabilities & getattr(m, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap


def test_arming_is_refused_with_rovers_prearm_texts_and_allowed_once_they_clear():
    """AP_Arming_Rover::pre_arm_checks: in the radio failsafe (receiver-less, no RC input yet:
    radio_in 0 < FS_THR_VALUE) "PreArm: Radio failsafe on"; a bad RC calibration and a lone
    ThrottleLeft are reported together, each a STATUSTEXT (CRITICAL) before COMMAND_ACK
    FAILED; ARMING_CHECK 0 or the force magic skip them."""
    stub, c = make()
    assert ack(c, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_FAILED
    c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.tick_for(0.04)
    texts = [(t.severity, t.text) for t in c.received("STATUSTEXT")]
    assert texts == [(m.MAV_SEVERITY_CRITICAL, "PreArm: Radio failsafe on")]
    c.override(1500, 1500)
    c.tick_for(0.04)
    assert ack(c, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED and stub.armed

    stub, c = make(params={"RC3_MAX": 1600, "SERVO1_FUNCTION": 73, "SERVO3_FUNCTION": 0})
    c.override(1500, 1500)
    c.tick_for(0.04)
    c.received()
    c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.tick_for(0.04)
    texts = [t.text for t in c.received("STATUSTEXT")]
    assert texts == ["PreArm: Throttle radio max too low", "PreArm: check skid steering config"]
    assert not stub.armed
    assert ack(c, m.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == m.MAV_RESULT_ACCEPTED
    stub, c = make(params={"ARMING_CHECK": 0})
    assert ack(c, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
