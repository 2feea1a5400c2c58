"""The water-current estimator against the truth plant, from what the boat really measures.

Every run drives the truth ``Plant`` (wamv profile, thrust lag) with one fixed open-loop thrust
schedule of straight legs and turns both ways, and feeds the estimator GNSS position and
velocity over ground (ENU), yaw and yaw rate with seeded Gaussian noise at the estimator's
default noise levels (0.5 m, 0.1 m/s, 0.3 deg, 0.1 deg/s), plus the thrust commanded.
Measured on this machine: the estimate is within 0.05 m/s of a 0.3 m/s cross current after
8.3 s (worst of seeds 1-5) and stays within 0.03 m/s from 60 s on; a step of the current
is tracked to within 0.05 m/s about 26 s after it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.firmware_bridge.vessel.plant import Plant, vessel_derivatives
from seadrone.runtime.control.estimator import CurrentEstimator, EstimatorConfig, NavMeasurement

PERIOD_S = 0.1
CROSS_CURRENT_ENU_M_S = (0.0, 0.3)  # the boat starts heading east: the water flows north


def thrust_schedule_n(t_s: float) -> np.ndarray:
    """30 s straight, 10 s turning to port, 10 s straight, 10 s turning to starboard."""
    phase = t_s % 60.0
    if phase < 30.0 or 40.0 <= phase < 50.0:
        return np.array([120.0, 120.0])
    if phase < 40.0:
        return np.array([40.0, 200.0])
    return np.array([200.0, 40.0])


def run(
    profile,
    current_enu_m_s,
    duration_s: float = 180.0,
    seed: int = 1,
    step_at_s: float | None = None,
    step_to_enu_m_s=None,
):
    """Returns rows (t, est_e, est_n, true_e, true_n, valid, u_err, v_err) and the estimator."""
    rng = np.random.default_rng(seed)
    plant = Plant(profile, np.zeros(6), np.array(current_enu_m_s, dtype=float))
    est = CurrentEstimator(profile, EstimatorConfig())
    cmd = np.zeros(2)
    rows = []
    for k in range(int(round(duration_s / PERIOD_S))):
        t = k * PERIOD_S
        if step_at_s is not None and t >= step_at_s:
            plant.current_enu_m_s = np.array(step_to_enu_m_s, dtype=float)
        s = plant.state
        ground = vessel_derivatives(s, plant.thrust_n, profile, plant.current_enu_m_s)[:2]
        m = NavMeasurement(
            t_s=t,
            x_m=s[0] + rng.normal(0.0, 0.5),
            y_m=s[1] + rng.normal(0.0, 0.5),
            yaw_rad=s[2] + rng.normal(0.0, math.radians(0.3)),
            yaw_rate_rad_s=s[5] + rng.normal(0.0, math.radians(0.1)),
            ground_ve_m_s=ground[0] + rng.normal(0.0, 0.1),
            ground_vn_m_s=ground[1] + rng.normal(0.0, 0.1),
        )
        e = est.update(m, cmd)
        rows.append(
            (t, *e.current_enu_m_s, *plant.current_enu_m_s, e.valid, e.u_m_s - s[3], e.v_m_s - s[4])
        )
        cmd = thrust_schedule_n(t)
        plant.step(cmd, PERIOD_S)
    return np.array(rows, dtype=float), est


def error_m_s(rows: np.ndarray) -> np.ndarray:
    return np.hypot(rows[:, 1] - rows[:, 3], rows[:, 2] - rows[:, 4])


def settle_time_s(rows: np.ndarray, tol_m_s: float, after_s: float = 0.0) -> float:
    """First time after which the error stays within ``tol_m_s`` to the end of the run."""
    err = error_m_s(rows)
    late = rows[:, 0] >= after_s
    bad = np.where(late & (err > tol_m_s))[0]
    if len(bad) == 0:
        return after_s
    assert bad[-1] + 1 < len(rows), "never settled"
    return float(rows[bad[-1] + 1, 0])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_cross_current_estimate_converges_within_5cm_s_in_20s(wamv, seed):
    rows, est = run(wamv, CROSS_CURRENT_ENU_M_S, seed=seed)
    assert settle_time_s(rows, 0.05) <= 20.0
    assert error_m_s(rows)[rows[:, 0] >= 60.0].max() <= 0.04
    # ... and it says so: valid from 20 s on, with the water-relative velocity right too.
    late = rows[:, 0] >= 20.0
    assert rows[late, 5].mean() >= 0.9
    assert np.abs(rows[late, 6:8]).max() <= 0.1
    assert est.estimate is not None and est.estimate.current_sigma_m_s <= 0.03


def test_zero_current_estimate_stays_near_zero(wamv):
    rows, _ = run(wamv, (0.0, 0.0), seed=4)
    late = rows[:, 0] >= 20.0
    assert np.hypot(rows[late, 1], rows[late, 2]).max() <= 0.05
    assert np.hypot(rows[late, 1], rows[late, 2]).mean() <= 0.02


def test_current_step_is_tracked_within_40s(wamv):
    new_current = (0.2, -0.1)
    rows, _ = run(
        wamv, CROSS_CURRENT_ENU_M_S, duration_s=240.0, step_at_s=120.0, step_to_enu_m_s=new_current
    )
    assert settle_time_s(rows, 0.05, after_s=120.0) - 120.0 <= 40.0
    end = rows[-1]
    assert end[1] == pytest.approx(new_current[0], abs=0.05)
    assert end[2] == pytest.approx(new_current[1], abs=0.05)


def test_position_only_fixes_still_converge(wamv):
    """Without GNSS velocity the filter differentiates the fixes through the model."""
    rng = np.random.default_rng(5)
    plant = Plant(wamv, np.zeros(6), np.array(CROSS_CURRENT_ENU_M_S))
    est = CurrentEstimator(wamv)
    cmd = np.zeros(2)
    for k in range(1800):
        s = plant.state
        est.update(
            NavMeasurement(
                k * PERIOD_S, s[0] + rng.normal(0, 0.5), s[1] + rng.normal(0, 0.5), s[2], s[5]
            ),
            cmd,
        )
        cmd = thrust_schedule_n(k * PERIOD_S)
        plant.step(cmd, PERIOD_S)
    e = est.estimate
    assert e is not None
    assert math.dist(e.current_enu_m_s, CROSS_CURRENT_ENU_M_S) <= 0.05


def _good(t_s: float) -> NavMeasurement:
    return NavMeasurement(t_s, 1.0, 2.0, 0.1, 0.0, 1.0, 0.3)


@pytest.mark.parametrize(
    "bad",
    [
        NavMeasurement(1.0, math.nan, 2.0, 0.1, 0.0, 1.0, 0.3),
        NavMeasurement(1.0, 1.0, 2.0, math.inf, 0.0, 1.0, 0.3),
        NavMeasurement(1.0, 1.0, 2.0, 0.1, 0.0, math.nan, 0.3),
        NavMeasurement(math.nan, 1.0, 2.0, 0.1, 0.0, 1.0, 0.3),
        NavMeasurement(0.5, 1.0, 2.0, 0.1, 0.0, 1.0, 0.3),  # time went backwards
    ],
    ids=["nan_position", "inf_yaw", "nan_velocity", "nan_time", "time_backwards"],
)
def test_bad_sample_is_ignored_and_last_estimate_kept(wamv, bad):
    est = CurrentEstimator(wamv)
    est.update(_good(0.0), [100.0, 100.0])
    before = est.update(_good(0.6), [100.0, 100.0])
    out = est.update(bad, [100.0, 100.0])
    assert not out.accepted and out.reason
    assert out.current_enu_m_s == before.current_enu_m_s
    assert est.rejected_samples == 1
    after = est.update(_good(0.7), [100.0, 100.0])  # and it carries on
    assert after.accepted
    assert np.all(np.isfinite(est.state_for_mpc()))


def test_non_finite_thrust_is_ignored_but_malformed_calls_raise(wamv):
    est = CurrentEstimator(wamv)
    first = est.update(_good(0.0), [0.0, 0.0])
    out = est.update(_good(0.1), [math.nan, 10.0])
    assert not out.accepted and out.current_enu_m_s == first.current_enu_m_s
    with pytest.raises(ValueError):
        est.update(_good(0.2), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        est.update((0.2, 1.0, 2.0), [1.0, 2.0])  # type: ignore[arg-type]


def test_bad_first_sample_gives_prior_not_nan(wamv):
    est = CurrentEstimator(wamv)
    out = est.update(NavMeasurement(0.0, math.nan, 0.0, 0.0, 0.0), [0.0, 0.0])
    assert not out.accepted and not out.valid
    assert all(math.isfinite(c) for c in out.current_enu_m_s)


def test_long_gap_reinitialises_and_drops_validity(wamv):
    rows, est = run(wamv, CROSS_CURRENT_ENU_M_S, duration_s=60.0)
    assert est.estimate is not None and est.estimate.valid
    last = est.estimate.current_enu_m_s
    out = est.update(NavMeasurement(70.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.3), [120.0, 120.0])
    assert out.accepted and not out.valid
    assert out.current_enu_m_s == pytest.approx(last)  # the current is kept as the prior


def test_config_refuses_nonsense():
    with pytest.raises(ValueError):
        EstimatorConfig(position_sigma_m=0.0)
    with pytest.raises(ValueError):
        EstimatorConfig(current_drift_sigma_m_s_sqrt_s=math.nan)
