"""The loop's current feed (`[current]`, runtime/service/loop.py CurrentFeed): the configured prior
until the estimator is valid, then the estimate; each position fix folded in once."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.firmware_bridge.mavlink.telemetry import VesselState
from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.service.config import CurrentConfig, parse_runtime_config
from seadrone.runtime.service.loop import CurrentFeed

BASE = {
    "link": {"endpoint": "/dev/null"},
    "origin": {"latitude_deg": 63.4, "longitude_deg": 10.4},
    "mission": {"goal": {"x": 1.0, "y": 2.0}},
}


def test_current_table_gives_the_prior_toward_a_nautical_course(tmp_path):
    cfg = parse_runtime_config(
        {**BASE, "current": {"estimate": False, "prior_speed_m_s": 0.2, "prior_toward_deg": 90}},
        tmp_path / "c.toml",
    )
    assert cfg.current.estimate is False
    assert cfg.current.prior_enu_m_s == pytest.approx((0.2, 0.0), abs=1e-12)
    assert parse_runtime_config(BASE, tmp_path / "d.toml").current == CurrentConfig()


@pytest.mark.parametrize(
    ("key", "value"), [("prior_speed_m_s", -0.1), ("prior_speed_m_s", 5.0), ("estimate", "yes")]
)
def test_bad_current_values_name_the_key(tmp_path, key, value):
    with pytest.raises(SettingsError, match=rf"current\.{key}"):
        parse_runtime_config({**BASE, "current": {key: value}}, tmp_path / "c.toml")


def _drifting_fixes(current_enu_m_s, seconds: float):
    """A boat holding yaw north at 1.5 m/s through the water, carried by the current: the fixes
    a GNSS would give it (no noise), at 10 Hz."""
    u_m_s = 1.5
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        ground = np.array([current_enu_m_s[0], u_m_s + current_enu_m_s[1]])
        xy = ground * t
        state = VesselState(float(xy[0]), float(xy[1]), math.pi / 2, 1.5, 0.0, 0.0, t)
        yield t, state, (float(xy[0]), float(xy[1])), ground


def _thrust_for_surge(profile, u_m_s: float) -> np.ndarray:
    """Each thruster's half of the drag at steady surge: X_u u + X_|u|u |u| u (Fossen)."""
    drag_n = (profile.surge_linear_kg_s + profile.surge_quadratic_kg_m * abs(u_m_s)) * u_m_s
    return np.array([drag_n / 2.0, drag_n / 2.0])


def test_feed_gives_the_prior_until_valid_then_the_estimate():
    profile = load_profile("wamv")
    prior = (0.05, 0.0)
    feed = CurrentFeed(CurrentConfig(estimate=True, prior_enu_m_s=prior), profile)
    feed.applied(_thrust_for_surge(profile, 1.5))
    true_current = (0.3, 0.0)
    seen = []
    for t, state, xy, ground in _drifting_fixes(true_current, 60.0):
        c = feed.update(state, xy, ground, t)
        seen.append((t, feed.valid, c.copy()))
    early = [c for t, valid, c in seen if t < 5.0]
    assert all(np.allclose(c, prior) for c in early)  # not valid this early: the prior
    assert feed.valid
    assert math.dist(seen[-1][2], true_current) <= 0.05
    assert feed.summary()["valid"] and feed.summary()["estimated"]


def test_the_same_fix_is_folded_in_once():
    feed = CurrentFeed(CurrentConfig(), load_profile("wamv"))
    _, state, xy, ground = next(_drifting_fixes((0.0, 0.0), 1.0))
    feed.update(state, xy, ground, 1.0)
    feed.update(state, xy, ground, 1.0)
    assert feed.estimator is not None and feed.estimator.rejected_samples == 0


def test_without_estimation_the_prior_is_used_throughout():
    feed = CurrentFeed(
        CurrentConfig(estimate=False, prior_enu_m_s=(0.1, 0.2)), load_profile("wamv")
    )
    _, state, xy, ground = next(_drifting_fixes((0.3, 0.0), 1.0))
    assert np.allclose(feed.update(state, xy, ground, 0.0), (0.1, 0.2))
    assert feed.summary() == {"estimated": False, "valid": False, "enu_m_s": [0.1, 0.2]}
