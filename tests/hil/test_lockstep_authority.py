"""Authority (issue 13 item 3), in lockstep against the stub: impostor telemetry is dropped
and counted, an unsafe parameter change (broadcast or found by the periodic re-read) gives
neutral with a log line, and a vehicle reboot shorter than the vehicle timeout is seen in
the boot time and triggers the set-up again. Times are the stub's clock."""

from __future__ import annotations

import pytest

from seadrone.firmware_bridge.mavlink.codec import Codec, mavlink2
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.service.session import PARAM_CHECK_PERIOD_S

from .conftest import LONG_RUN_SCENARIO


@pytest.fixture
def rig(driving_rig):
    return driving_rig(settle_s=1.0)


def _neutral(rig, o) -> bool:
    n = rig.config.vehicle.profile.pwm.neutral_us
    return o.port_us == n and o.starboard_us == n


def _to_runtime(rig, system: int, component: int, *msgs) -> None:
    """Frames as if from (system, component), into the runtime's end of the line."""
    codec = Codec(system, component)
    rig.line.stub_end.inner.write(b"".join(codec.encode(m) for m in msgs))


def _to_vehicle(rig, system: int, component: int, *msgs) -> None:
    """Frames from a third party on the line, to the vehicle (the stub)."""
    codec = Codec(system, component)
    rig.line.runtime_end.inner.write(b"".join(codec.encode(m) for m in msgs))


def test_impostor_telemetry_and_heartbeats_from_another_component_or_system_are_dropped(rig):
    state0 = rig.telemetry.state(rig.link.now_s())
    far = mavlink2.MAVLink_global_position_int_message(
        10**9, 634_000_000, 104_000_000, 0, 0, 500, 0, 0, 0
    )
    disarmed = mavlink2.MAVLink_heartbeat_message(11, 3, 0, 0, 3, 3)  # not armed, mode 0
    before = rig.link.stats()
    for _ in range(20):
        _to_runtime(rig, 1, 2, far, disarmed)  # the vehicle's system, another component
        _to_runtime(rig, 2, 1, far, disarmed)  # another system
        rig.run_for(0.1)
    after = rig.link.stats()
    impostor = after.impostor_frames - before.impostor_frames
    foreign = after.foreign_frames - before.foreign_frames
    print(f"impostor frames dropped: {impostor} (component), {foreign} (system)")
    assert impostor == 40 and foreign >= 40
    assert not rig.events("implausible")
    assert all(not _neutral(rig, o) for o in rig.line.overrides_since(rig.stub.time_s - 2.0))
    state = rig.telemetry.state(rig.link.now_s())
    assert abs(state.y_m - state0.y_m) < 10.0  # moved as the boat moves, not 100 km
    assert rig.loop.summary("x")["link"]["impostor_frames"] == after.impostor_frames


def _param_set(name: str, value: float):
    return mavlink2.MAVLink_param_set_message(
        1, 1, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32
    )


def test_rc_override_time_minus_1_set_by_a_third_party_gives_neutral_and_a_log_line(rig):
    _to_vehicle(rig, 250, 190, _param_set("RC_OVERRIDE_TIME", -1.0))
    set_s = rig.stub.time_s
    assert rig.run_until(
        lambda: any(_neutral(rig, o) for o in rig.line.overrides_since(set_s)), 2.0
    )
    first = next(o for o in rig.line.overrides_since(set_s) if _neutral(rig, o))
    print(f"RC_OVERRIDE_TIME=-1 broadcast -> neutral after {first.stub_s - set_s:.3f} s")
    assert first.stub_s - set_s <= 0.2
    lines = [e for e in rig.events("vehicle_params") if e["ok"] is False]
    assert len(lines) == 1 and "never expire" in lines[0]["msg"]
    assert rig.events("neutral")[-1]["reason"] == "unsafe_params"
    # put back: control resumes
    _to_vehicle(rig, 250, 190, _param_set("RC_OVERRIDE_TIME", 3.0))
    back_s = rig.stub.time_s
    assert rig.run_until(
        lambda: any(not _neutral(rig, o) for o in rig.line.overrides_since(back_s)), 2.0
    )


def test_a_silent_failsafe_change_is_found_by_the_periodic_re_read(rig):
    rig.stub._params["FS_THR_ENABLE"] = 0.0  # changed without a PARAM_VALUE broadcast
    set_s = rig.stub.time_s
    assert rig.run_until(
        lambda: any(_neutral(rig, o) for o in rig.line.overrides_since(set_s)),
        PARAM_CHECK_PERIOD_S + 2.0,
    )
    first = next(o for o in rig.line.overrides_since(set_s) if _neutral(rig, o))
    print(f"silent FS_THR_ENABLE=0 -> neutral after {first.stub_s - set_s:.3f} s")
    assert first.stub_s - set_s <= PARAM_CHECK_PERIOD_S + 1.0
    assert rig.events("neutral")[-1]["reason"] == "unsafe_params"
    assert "FS_THR_ENABLE" in rig.events("neutral")[-1]["detail"]


def test_a_reboot_shorter_than_the_vehicle_timeout_triggers_the_set_up_again(rig):
    stub = rig.stub
    setups = rig.session.setups
    reboot_s = stub.time_s
    # The vehicle's boot clock restarts (a 0.5 s reboot: the heartbeat never went silent
    # for the 3 s vehicle timeout, and still says armed, MANUAL).
    stub._time_boot_ms = lambda: int((stub.time_s - reboot_s + 0.5) * 1000.0)  # type: ignore[method-assign]
    assert rig.run_until(lambda: bool(rig.events("vehicle_reboot")), 1.0)
    assert rig.run_until(
        lambda: any(_neutral(rig, o) for o in rig.line.overrides_since(reboot_s)), 1.0
    )
    first = next(o for o in rig.line.overrides_since(reboot_s) if _neutral(rig, o))
    print(f"reboot -> neutral after {first.stub_s - reboot_s:.3f} s")
    assert first.stub_s - reboot_s <= 0.2
    assert rig.run_until(lambda: rig.session.setups == setups + 1, 10.0)
    assert rig.session.reboots == 1
    resumed_s = rig.stub.time_s
    assert rig.run_until(
        lambda: any(not _neutral(rig, o) for o in rig.line.overrides_since(resumed_s)), 10.0
    )
    assert "vehicle_setup" in [e["reason"] for e in rig.events("neutral")]


def test_after_a_reboot_the_runtime_asks_for_its_message_rates_again(rig):
    """A reboot puts every stream back to Rover's 1 Hz (SET_MESSAGE_INTERVAL lives in RAM):
    at 1 Hz GLOBAL_POSITION_INT would leave the runtime with stale telemetry. The set-up after
    the reboot sets the runtime's own rates again."""
    from seadrone.firmware_bridge.mavlink.telemetry import DEFAULT_MESSAGE_RATES_HZ

    stub = rig.stub
    gpi = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert stub.message_interval_s(gpi) == pytest.approx(1.0 / DEFAULT_MESSAGE_RATES_HZ[gpi])
    reboot_s = stub.time_s
    stub.reset_message_intervals()
    stub._time_boot_ms = lambda: int((stub.time_s - reboot_s + 0.5) * 1000.0)  # type: ignore[method-assign]
    assert stub.message_interval_s(gpi) == pytest.approx(1.0)  # Rover's SR1_POSITION
    setups = rig.session.setups
    assert rig.run_until(lambda: rig.session.setups == setups + 1, 10.0)
    for msg_id, rate_hz in DEFAULT_MESSAGE_RATES_HZ.items():
        assert stub.message_interval_s(msg_id) == pytest.approx(1.0 / rate_hz), msg_id
    resumed_s = stub.time_s
    assert rig.run_until(
        lambda: any(not _neutral(rig, o) for o in rig.line.overrides_since(resumed_s)), 10.0
    )


def test_with_signing_on_impostor_frames_with_the_vehicles_own_ids_are_refused(tmp_path):
    """The issue's 14 m: unsigned GLOBAL_POSITION_INT with the vehicle's system *and*
    component. Only signing tells them apart; with the key on both sides they are refused."""
    from seadrone.runtime.evaluation.hil import (
        DEFAULT_ORIGIN,
        recommended_stub_settings,
        runtime_config_for_scenario,
        world_from_scenario,
    )
    from seadrone.runtime.evaluation.lockstep import LockstepRig
    from seadrone.runtime.service.config import parse_runtime_config

    key = bytes(range(1, 33))
    key_path = tmp_path / "mavlink.key"
    key_path.write_bytes(key)
    path = tmp_path / "long_run.toml"
    path.write_text(LONG_RUN_SCENARIO)
    sc = load_scenario(path)
    cfg = runtime_config_for_scenario(sc, "lockstep", 115200, "wamv", DEFAULT_ORIGIN)
    cfg["link"]["signing_key_path"] = str(key_path)
    rig = LockstepRig(
        parse_runtime_config(cfg, str(path)),
        world_from_scenario(sc, DEFAULT_ORIGIN, 7, True),
        recommended_stub_settings(signing_key=key),
    )
    rig.start()
    try:
        assert rig.run_until(rig.driving, 30.0), "the signed runtime never drove the boat"
        rig.run_for(1.0)
        state0 = rig.telemetry.state(rig.link.now_s())
        before = rig.link.stats()
        far = mavlink2.MAVLink_global_position_int_message(
            10**9, 634_000_000, 104_000_000, 0, 0, 500, 0, 0, 0
        )
        for _ in range(20):
            _to_runtime(rig, 1, 1, far)  # the vehicle's own ids, unsigned
            rig.run_for(0.1)
        after = rig.link.stats()
        refused = after.unsigned_rejected - before.unsigned_rejected
        print(f"signed link: {refused} unsigned impostor frames with the vehicle's ids refused")
        assert refused == 20
        state = rig.telemetry.state(rig.link.now_s())
        assert abs(state.y_m - state0.y_m) < 10.0
        assert not rig.events("implausible")
        assert all(not _neutral(rig, o) for o in rig.line.overrides_since(rig.stub.time_s - 2.0))
    finally:
        rig.stop()
