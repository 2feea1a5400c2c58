"""The vehicle check before driving (issue 12 item 2): ArduPilot Rover's parameters ->
one verdict per parameter, naming the value found, the value needed and why.

Pure: no link, no clock. What it judges (DESIGN.md "MAVLink", ``firmware_bridge/ARDUPILOT.md``
for where in Rover's source each effect comes from):

* **the thrust path** — our port/starboard PWM reaches the motors unchanged only with
  ``PILOT_STEER_TYPE 1`` (two paddles: RC1 left, RC3 right), ThrottleLeft/Right (73/74) on
  some ``SERVOn_FUNCTION``, ``MOT_SLEWRATE 0`` (Rover slews only the common throttle, which
  distorts the differential; or a slew the caller models), ``MOT_THR_MAX 100``,
  ``MOT_THR_MIN 0``, ``MOT_THST_EXPO 0``, RC1/RC3 calibration (``RCn_MIN/TRIM/MAX/DZ/REVERSED``)
  equal to the profile's PWM map (``norm_input_dz`` would rescale every command otherwise)
  and the 73/74 outputs' ``SERVOn_MIN/TRIM/MAX/REVERSED`` equal to it too (the ESC's PWM is
  what the profile's thrust curve is measured against);
* **the failsafe** — the motors at neutral within :data:`NEUTRAL_WITHIN_S` of the runtime
  dying, on a boat with or without an RC receiver. Without one an expired override keeps its
  PWM, so what stops the boat is the radio failsafe (``FS_THR_ENABLE`` ≠ 0: 0.5 s without new
  RC input zeroes the pilot input), then ``FS_ACTION`` after ``FS_TIMEOUT`` (Hold or
  Terminate keep it stopped; RTL / SmartRTL / Loiter drive it); with one,
  ``RC_OVERRIDE_TIME`` (0 < t ≤ 1.5 s less the slew) hands the channels back to the receiver.
  A slew (``MOT_SLEWRATE`` s %/s) adds up to 100/s seconds to either. ``FS_GCS_ENABLE`` is the
  backstop (after ``FS_GCS_TIMEOUT``); off is a warning;
* **AIS** — ``AIS_TYPE`` 0 (Rover's default) is a warning: no AIS_VESSEL, no traffic;
* **the GCS id** — overrides are accepted only from ``SYSID_MYGCS`` (4.5/4.6) or
  ``MAV_GCS_SYSID`` (4.7); it must be the runtime's ``source_system``.

How a caller uses it (``doctor`` does; the session can, after each (re)connection, with
:func:`check_over_link`)::

    result = read_and_check(get, profile.pwm, gcs_sysid=config.link.source_system)
    if not result.ok:
        ...  # neutral only; one log line per result.failures(): v.line()

``get(name)`` returns the vehicle's value or None when it does not answer (a 4.7 vehicle has
no ``SYSID_MYGCS``; the check then asks for ``MAV_GCS_SYSID``). Or read the parameters
yourself with :func:`params_needed` in a loop and call :func:`check_vehicle_params`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass

from seadrone.firmware_bridge.mavlink.ardupilot import (
    PILOT_STEER_TYPE_TWO_PADDLES,
    RECOMMENDED_ARDUPILOT_PARAMS,
    SERVO_FUNCTION_THROTTLE_LEFT,
    SERVO_FUNCTION_THROTTLE_RIGHT,
)
from seadrone.firmware_bridge.mavlink.link import Link, MessageTimeout
from seadrone.firmware_bridge.vessel.profile import PwmMap

#: The motors must be at neutral this long after the runtime's last override at the latest.
NEUTRAL_WITHIN_S = 1.5
#: Rover/radio.cpp radio_failsafe_check: no new RC input for this long is a radio failsafe.
RADIO_FAILSAFE_NO_INPUT_S = 0.5
#: The RC inputs our port / starboard thrust goes on (two paddles: RC1 left, RC3 right).
PORT_RC, STARBOARD_RC = 1, 3
SERVO_OUTPUTS = 16
#: The 4.5/4.6 and the 4.7 name of the GCS system id (libraries/GCS_MAVLink/GCS.cpp).
GCS_SYSID_NAMES = ("SYSID_MYGCS", "MAV_GCS_SYSID")
#: Rover's FS_ACTION values (Rover/Parameters.cpp) and whether the motors stay at neutral.
FS_ACTIONS: dict[int, tuple[str, bool]] = {
    0: ("Nothing", True),  # MANUAL goes on with the pilot input zeroed by the failsafe
    1: ("RTL", False),
    2: ("Hold", True),
    3: ("SmartRTL or RTL", False),
    4: ("SmartRTL or Hold", False),
    5: ("Terminate", True),  # disarm: throttle outputs at SERVOn_TRIM
    6: ("Loiter or Hold", False),
}


class Severity(enum.StrEnum):
    PASS = "PASS"
    WARN = "WARN"
    FAIL = "FAIL"


@dataclass(frozen=True)
class ParamVerdict:
    """One parameter: the value found (None: the vehicle did not answer), what is needed and
    why it matters."""

    name: str
    severity: Severity
    found: float | None
    needed: str
    why: str

    @property
    def ok(self) -> bool:
        return self.severity is not Severity.FAIL

    def line(self) -> str:
        """``NAME is 0, needs 1: why`` (one log / doctor line)."""
        found = "not answered" if self.found is None else f"is {self.found:g}"
        if self.severity is Severity.PASS:
            return f"{self.name} {found} ({self.needed}): {self.why}"
        return f"{self.name} {found}, needs {self.needed}: {self.why}"


@dataclass(frozen=True)
class VehicleCheck:
    """Every verdict, in a stable order; ``ok`` when none failed (warnings allowed)."""

    verdicts: tuple[ParamVerdict, ...]

    @property
    def ok(self) -> bool:
        return all(v.ok for v in self.verdicts)

    def failures(self) -> tuple[ParamVerdict, ...]:
        return tuple(v for v in self.verdicts if v.severity is Severity.FAIL)

    def warnings(self) -> tuple[ParamVerdict, ...]:
        return tuple(v for v in self.verdicts if v.severity is Severity.WARN)

    def names(self, severity: Severity = Severity.FAIL) -> tuple[str, ...]:
        return tuple(v.name for v in self.verdicts if v.severity is severity)

    def summary(self) -> str:
        bad = self.failures()
        if not bad:
            return "vehicle parameters fit the runtime"
        return "vehicle parameters unfit: " + "; ".join(v.line() for v in bad)


# --- what to read -------------------------------------------------------------------------

_THRUST = ("PILOT_STEER_TYPE", "MOT_SLEWRATE", "MOT_THR_MAX", "MOT_THR_MIN", "MOT_THST_EXPO")
_FAILSAFE: tuple[str, ...] = ("RC_OVERRIDE_TIME", "FS_THR_ENABLE", "FS_TIMEOUT", "FS_ACTION")
_FAILSAFE += ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "AIS_TYPE")
_RC = tuple(
    f"RC{n}_{k}" for n in (PORT_RC, STARBOARD_RC) for k in ("MIN", "TRIM", "MAX", "DZ", "REVERSED")
)
_FUNCTIONS = tuple(f"SERVO{n}_FUNCTION" for n in range(1, SERVO_OUTPUTS + 1))
_SERVO_RANGE = ("MIN", "TRIM", "MAX", "REVERSED")
#: Parameters whose absence is a warning only (not on every firmware / not critical).
_OPTIONAL = {"MOT_THR_MIN", "MOT_THST_EXPO", "FS_GCS_TIMEOUT", "AIS_TYPE"}


def _throttle_outputs(found: Mapping[str, float]) -> list[int]:
    return [
        n
        for n in range(1, SERVO_OUTPUTS + 1)
        if found.get(f"SERVO{n}_FUNCTION")
        in (SERVO_FUNCTION_THROTTLE_LEFT, SERVO_FUNCTION_THROTTLE_RIGHT)
    ]


def params_needed(found: Mapping[str, float], unanswered: Collection[str] = ()) -> tuple[str, ...]:
    """The parameters the check still needs, given those read so far (``found``) and those
    the vehicle did not answer. Read them and call again until it returns ``()``: the first
    round is the fixed set and ``SYSID_MYGCS``; the next asks ``MAV_GCS_SYSID`` if the old
    name was not answered, and the ``SERVOn_MIN/TRIM/MAX/REVERSED`` of the outputs that
    carry ThrottleLeft/Right."""
    have = set(found) | set(unanswered)
    want: list[str] = [*_THRUST, *_FAILSAFE, *_RC, *_FUNCTIONS]
    if not any(n in found for n in GCS_SYSID_NAMES):
        old, new = GCS_SYSID_NAMES
        want.append(new if old in unanswered else old)
    for n in _throttle_outputs(found):
        want += [f"SERVO{n}_{k}" for k in _SERVO_RANGE]
    return tuple(n for n in want if n not in have)


def read_params(get: Callable[[str], float | None]) -> tuple[dict[str, float], set[str]]:
    """Everything :func:`params_needed` asks for, through ``get`` (None: not answered)."""
    found: dict[str, float] = {}
    unanswered: set[str] = set()
    while need := params_needed(found, unanswered):
        for name in need:
            value = get(name)
            if value is None or not math.isfinite(value):
                unanswered.add(name)
            else:
                found[name] = float(value)
    return found, unanswered


# --- the verdicts -------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return f"{v:g}"


def _norm_input_dz(pwm: float, lo: float, trim: float, hi: float, dz: float, rev: bool) -> float:
    """RC_Channel::norm_input_dz (the two-paddle scaling of RC1/RC3)."""
    dz_min, dz_max = trim - dz, trim + dz
    sign = -1.0 if rev else 1.0
    if pwm < dz_min and dz_min > lo:
        r = sign * (pwm - dz_min) / (dz_min - lo)
    elif pwm > dz_max and hi > dz_max:
        r = sign * (pwm - dz_max) / (hi - dz_max)
    else:
        r = 0.0
    return min(1.0, max(-1.0, r))


def rc_scaling_error(found: Mapping[str, float], channel: int, pwm: PwmMap) -> float:
    """The largest |Rover's normalised input − our command| over commands −1..1 (step 0.01)
    when the runtime sends ``pwm.pwm_us(command)`` on RC``channel``."""
    lo = found.get(f"RC{channel}_MIN", 1100.0)
    trim = found.get(f"RC{channel}_TRIM", 1500.0)
    hi = found.get(f"RC{channel}_MAX", 1900.0)
    dz = found.get(f"RC{channel}_DZ", 0.0)
    rev = found.get(f"RC{channel}_REVERSED", 0.0) != 0.0
    worst = 0.0
    for i in range(-100, 101):
        c = i / 100.0
        worst = max(worst, abs(_norm_input_dz(pwm.pwm_us(c), lo, trim, hi, dz, rev) - c))
    return worst


#: A calibration mismatch up to this normalised error (0.5 %, ~2 us on a 400 us half range)
#: is a warning; beyond it the thrust reaching the motors is not what the MPC asked for.
RC_SCALING_WARN = 0.005
RC_SCALING_FAIL = 0.02


def check_vehicle_params(
    found: Mapping[str, float],
    pwm: PwmMap,
    gcs_sysid: int,
    unanswered: Collection[str] = (),
    modelled_slew_pct_s: float | None = None,
) -> VehicleCheck:
    """Judge Rover's parameters ``found`` (name -> value) against what the runtime needs:
    ``pwm`` is the profile's PWM map (``VesselProfile.pwm``), ``gcs_sysid`` the runtime's
    ``[link] source_system``, ``modelled_slew_pct_s`` a ``MOT_SLEWRATE`` the controller
    models (None: it models none, so only 0 passes). A required parameter the vehicle did
    not answer fails. Returns one verdict per parameter, thrust path first."""
    rec = RECOMMENDED_ARDUPILOT_PARAMS
    out: list[ParamVerdict] = []

    def add(name: str, sev: Severity, needed: str, why: str) -> None:
        out.append(ParamVerdict(name, sev, found.get(name), needed, why))

    def missing(name: str, needed: str) -> bool:
        if name in found:
            return False
        sev = Severity.WARN if name in _OPTIONAL else Severity.FAIL
        add(name, sev, needed, "the vehicle does not answer for it: is this ArduPilot Rover?")
        return True

    # --- the thrust path ---
    if not missing("PILOT_STEER_TYPE", "1"):
        v = found["PILOT_STEER_TYPE"]
        if v == PILOT_STEER_TYPE_TWO_PADDLES:
            add("PILOT_STEER_TYPE", Severity.PASS, "1", "two paddles: RC1 left, RC3 right")
        else:
            add(
                "PILOT_STEER_TYPE",
                Severity.FAIL,
                f"{PILOT_STEER_TYPE_TWO_PADDLES} (two paddles)",
                f"with {_fmt(v)} RC1 is steering and RC3 throttle: our port/starboard thrust "
                "would not reach the motors",
            )
    for function, side, default_out in (
        (SERVO_FUNCTION_THROTTLE_LEFT, "Left", PORT_RC),
        (SERVO_FUNCTION_THROTTLE_RIGHT, "Right", STARBOARD_RC),
    ):
        outputs = [
            n for n in range(1, SERVO_OUTPUTS + 1) if found.get(f"SERVO{n}_FUNCTION") == function
        ]
        if outputs:
            name = f"SERVO{outputs[0]}_FUNCTION"
            add(name, Severity.PASS, f"{function}", f"Throttle{side} on output {outputs[0]}")
            continue
        name = f"SERVO{default_out}_FUNCTION"
        if name not in found and missing(name, f"{function} (Throttle{side}) on some output"):
            continue
        add(
            name,
            Severity.FAIL,
            f"{function} (Throttle{side}) on some SERVOn_FUNCTION (SERVO{default_out} recommended)",
            f"no output is Throttle{side}: without both 73 and 74 Rover does not skid-steer "
            f"and the {'port' if side == 'Left' else 'starboard'} thruster is not ours",
        )
    slew_s = 0.0
    if not missing("MOT_SLEWRATE", "0"):
        v = found["MOT_SLEWRATE"]
        slew_s = 100.0 / v if v > 0.0 else 0.0
        if v == 0.0:
            add("MOT_SLEWRATE", Severity.PASS, "0", "no slew: the thrust is as commanded")
        elif modelled_slew_pct_s is not None and v == modelled_slew_pct_s:
            add("MOT_SLEWRATE", Severity.PASS, _fmt(v), "the slew the controller models")
        else:
            needed = "0" if modelled_slew_pct_s is None else f"0 or {_fmt(modelled_slew_pct_s)}"
            add(
                "MOT_SLEWRATE",
                Severity.FAIL,
                needed,
                f"Rover slews the common throttle (L+R)/2 at {_fmt(v)} %/s but not the "
                "differential: the thrust per motor is not what the MPC asked for",
            )
    for name, want, why in (
        ("MOT_THR_MAX", 100.0, "a lower maximum clips our full thrust"),
        ("MOT_THR_MIN", 0.0, "a minimum throttle adds thrust to every small command"),
        ("MOT_THST_EXPO", 0.0, "thrust curve expo rescales every command"),
    ):
        if missing(name, _fmt(want)):
            continue
        ok = found[name] == want
        add(name, Severity.PASS if ok else Severity.FAIL, _fmt(want), "thrust path" if ok else why)
    for ch, side in ((PORT_RC, "port"), (STARBOARD_RC, "starboard")):
        names = [f"RC{ch}_{k}" for k in ("MIN", "TRIM", "MAX", "DZ", "REVERSED")]
        absent = [n for n in names if n not in found]
        if absent:
            for n in absent:
                missing(n, "the profile's PWM map")
            continue
        err = rc_scaling_error(found, ch, pwm)
        needed = f"{pwm.min_us}/{pwm.neutral_us}/{pwm.max_us}, DZ 0, not reversed"
        cal = "/".join(_fmt(found[n]) for n in names[:3])
        detail = f"(RC{ch} {cal}, DZ {_fmt(found[names[3]])}, reversed {_fmt(found[names[4]])})"
        if err <= 1e-9:
            sev, why = Severity.PASS, f"{side} thrust scaled as the profile's PWM map"
        elif err <= RC_SCALING_WARN:
            sev, why = Severity.WARN, f"{side} command off by up to {err:.1%} {detail}"
        else:
            sev = Severity.FAIL
            why = f"Rover rescales our {side} command by up to {err:.0%} {detail}"
        wants = {
            names[0]: pwm.min_us,
            names[1]: pwm.neutral_us,
            names[2]: pwm.max_us,
            names[3]: 0,
            names[4]: 0,
        }
        for n in names:  # one verdict per parameter
            if found[n] == wants[n]:
                add(
                    n,
                    Severity.PASS,
                    f"{wants[n]} ({needed})",
                    why if sev is Severity.PASS else f"RC{ch} calibration ({side})",
                )
            else:
                add(n, sev, _fmt(wants[n]), why)
    for output in _throttle_outputs(found):
        function = int(found[f"SERVO{output}_FUNCTION"])
        servo_ok = "the ESC sees the PWM range the profile's thrust curve was measured with"
        wants = {
            f"SERVO{output}_MIN": pwm.min_us,
            f"SERVO{output}_TRIM": pwm.neutral_us,
            f"SERVO{output}_MAX": pwm.max_us,
            f"SERVO{output}_REVERSED": 0,
        }
        for name, want in wants.items():
            if missing(name, _fmt(want)):
                continue
            if found[name] == want:
                add(name, Severity.PASS, _fmt(want), servo_ok)
            else:
                add(
                    name,
                    Severity.FAIL,
                    _fmt(want),
                    f"output {output} ({function}) drives its ESC with another PWM range than the "
                    "profile's thrust curve was measured with",
                )
    # --- the failsafe: neutral within NEUTRAL_WITHIN_S with or without a receiver ---
    budget_s = NEUTRAL_WITHIN_S - slew_s
    if not missing("FS_THR_ENABLE", "1 or 2"):
        v = found["FS_THR_ENABLE"]
        if v == 0.0:
            add(
                "FS_THR_ENABLE",
                Severity.FAIL,
                "1 or 2",
                "without a receiver an expired override stays on the motors: the radio "
                "failsafe is what stops the boat when the runtime dies",
            )
        elif budget_s < RADIO_FAILSAFE_NO_INPUT_S:
            add(
                "FS_THR_ENABLE",
                Severity.FAIL,
                f"{_fmt(v)} with MOT_SLEWRATE 0",
                f"the radio failsafe zeroes the input after {RADIO_FAILSAFE_NO_INPUT_S:g} s, "
                f"the slew then takes {slew_s:.2f} s: over {NEUTRAL_WITHIN_S:g} s",
            )
        else:
            add(
                "FS_THR_ENABLE",
                Severity.PASS,
                "1 or 2",
                f"neutral {RADIO_FAILSAFE_NO_INPUT_S + slew_s:.2f} s after the last RC input "
                "without a receiver",
            )
    if not missing("RC_OVERRIDE_TIME", f"0 < t <= {_fmt(rec['RC_OVERRIDE_TIME'])}"):
        v = found["RC_OVERRIDE_TIME"]
        needed = f"{_fmt(rec['RC_OVERRIDE_TIME'])} (0 < t <= {max(0.0, budget_s):.2f} s)"
        if v == 0.0:
            add(
                "RC_OVERRIDE_TIME",
                Severity.FAIL,
                needed,
                "0: the vehicle ignores every RC override",
            )
        elif v < 0.0:
            add(
                "RC_OVERRIDE_TIME",
                Severity.FAIL,
                needed,
                "overrides never expire: on a boat with a receiver the last thrust stays on",
            )
        elif v > budget_s:
            add(
                "RC_OVERRIDE_TIME",
                Severity.FAIL,
                needed,
                f"with a receiver the last thrust stays on {v + slew_s:.2f} s after the runtime "
                f"dies (max {NEUTRAL_WITHIN_S:g} s)",
            )
        else:
            add(
                "RC_OVERRIDE_TIME",
                Severity.PASS,
                needed,
                f"with a receiver, the sticks again {v + slew_s:.2f} s after the last override",
            )
    if not missing("FS_ACTION", "2 (Hold)"):
        v = found["FS_ACTION"]
        label, stops = FS_ACTIONS.get(int(v), (f"unknown {v:g}", False))
        if int(v) == 2 or int(v) == 5:
            add("FS_ACTION", Severity.PASS, "2 (Hold)", f"{label}: the motors stay at neutral")
        elif stops:
            add(
                "FS_ACTION",
                Severity.WARN,
                "2 (Hold)",
                f"{label}: MANUAL stays, driven again as soon as the failsafe clears",
            )
        else:
            add(
                "FS_ACTION",
                Severity.FAIL,
                "2 (Hold)",
                f"{label}: after FS_TIMEOUT the autopilot drives the motors itself",
            )
    if not missing("FS_TIMEOUT", "<= 5 s"):
        v = found["FS_TIMEOUT"]
        ok = v <= 5.0
        add(
            "FS_TIMEOUT",
            Severity.PASS if ok else Severity.WARN,
            f"{_fmt(rec['FS_TIMEOUT'])} s (<= 5 s)",
            "FS_ACTION this long after the failsafe started"
            if ok
            else f"Hold only {_fmt(v)} s after the radio failsafe",
        )
    if not missing("FS_GCS_ENABLE", "1"):
        v = found["FS_GCS_ENABLE"]
        timeout = found.get("FS_GCS_TIMEOUT")
        after = f" after {timeout:g} s" if timeout is not None else ""
        if v == 0.0:
            add(
                "FS_GCS_ENABLE",
                Severity.WARN,
                _fmt(rec["FS_GCS_ENABLE"]),
                "no GCS failsafe: the backstop when the runtime's heartbeat and overrides stop "
                "is off",
            )
        else:
            add("FS_GCS_ENABLE", Severity.PASS, "1", f"GCS failsafe{after} (backstop)")
    missing("FS_GCS_TIMEOUT", _fmt(rec["FS_GCS_TIMEOUT"]))
    # --- AIS: without it the COLREG layer sees no traffic (a warning: not every sea has any)
    if not missing("AIS_TYPE", "1 (an AIS receiver)"):
        v = found["AIS_TYPE"]
        if v == 0.0:
            add(
                "AIS_TYPE",
                Severity.WARN,
                "1 (an AIS receiver, NMEA)",
                "no AIS configured: Rover sends no AIS_VESSEL, the COLREG layer sees no traffic",
            )
        else:
            add("AIS_TYPE", Severity.PASS, "1", "AIS receiver configured")
    # --- the GCS id ---
    names = [n for n in GCS_SYSID_NAMES if n in found]
    if not names:
        add(
            GCS_SYSID_NAMES[0] if GCS_SYSID_NAMES[0] not in unanswered else GCS_SYSID_NAMES[1],
            Severity.FAIL,
            str(gcs_sysid),
            "neither SYSID_MYGCS (4.5/4.6) nor MAV_GCS_SYSID (4.7) answered",
        )
    else:
        name = names[0]
        v = found[name]
        if int(v) == gcs_sysid and v == int(v):
            add(name, Severity.PASS, str(gcs_sysid), "= [link] source_system: overrides accepted")
        else:
            add(
                name,
                Severity.FAIL,
                f"{gcs_sysid} ([link] source_system)",
                f"the vehicle accepts RC overrides only from system {_fmt(v)}",
            )
    return VehicleCheck(tuple(out))


def read_and_check(
    get: Callable[[str], float | None],
    pwm: PwmMap,
    gcs_sysid: int,
    modelled_slew_pct_s: float | None = None,
) -> VehicleCheck:
    """Read every parameter the check needs through ``get`` (None: not answered) and judge
    them (:func:`check_vehicle_params`). The session calls this after each (re)connection,
    before its first non-neutral command, e.g. with
    ``get = lambda n: _or_none(link.param_get, n)``, and sends only neutral while
    ``not result.ok``, logging ``v.line()`` for each of ``result.failures()``."""
    found, unanswered = read_params(get)
    return check_vehicle_params(found, pwm, gcs_sysid, unanswered, modelled_slew_pct_s)


def check_over_link(
    link: Link,
    pwm: PwmMap,
    gcs_sysid: int,
    timeout_s: float | None = 0.5,
    modelled_slew_pct_s: float | None = None,
) -> VehicleCheck:
    """:func:`read_and_check` through ``link.param_get`` (PARAM_REQUEST_READ with the link's
    retries; a name the vehicle does not answer within ``timeout_s`` per try counts as not
    answered). Blocking (about 45 reads, ~50 ms each on a 57600 baud line): call it from the
    session's own thread, e.g. in ``VehicleSession`` after each (re)connection and before
    ``ready`` is set::

        check = check_over_link(self.link, config.vehicle.profile.pwm,
                                config.link.source_system)
        for v in check.failures() + check.warnings():
            emit(WARNING, "vehicle_check", v.line(), ok=v.ok, param=v.name,
                 found=v.found, needed=v.needed)
        if not check.ok:
            ...  # neutral only (NeutralReason.VEHICLE_SETUP), check again later

    A :class:`~.link.LinkError` other than a timeout (the link is gone) propagates."""

    def get(name: str) -> float | None:
        try:
            return link.param_get(name, timeout_s=timeout_s)
        except MessageTimeout:
            return None

    return read_and_check(get, pwm, gcs_sysid, modelled_slew_pct_s)


__all__ = [
    "check_over_link",
    "GCS_SYSID_NAMES",
    "NEUTRAL_WITHIN_S",
    "ParamVerdict",
    "Severity",
    "VehicleCheck",
    "check_vehicle_params",
    "params_needed",
    "rc_scaling_error",
    "read_and_check",
    "read_params",
]
