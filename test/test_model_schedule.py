"""Model conventions (α ↔ REP 103 yaw, eq. 8) and schedule conversions."""
import math

import numpy as np
import pytest

from microdubins_ros.core.model import RobotParams, RobotState, alpha_from_yaw, circle_centre, yaw_from_alpha
from microdubins_ros.core.propagation import arc, propagate
from microdubins_ros.core.schedule import Schedule


def test_yaw_is_alpha_minus_half_pi():
    # α = 0: velocity (sin 0, −cos 0) = (0, −1), i.e. heading −π/2 in REP 103.
    assert yaw_from_alpha(0.0) == pytest.approx(-math.pi / 2)
    for a in np.linspace(-7, 7, 29):
        yaw = yaw_from_alpha(a)
        assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((math.sin(a), -math.cos(a)), abs=1e-12)
        assert math.cos(alpha_from_yaw(yaw) - a) == pytest.approx(1.0)


def test_eq8_speed_and_turn_rate():
    r = RobotParams(radius=2e-4, charge_to_mass=3.0)
    assert r.speed(0.5) == pytest.approx(3.0 * 0.5 * 2e-4)
    assert r.turn_rate(-0.5) == pytest.approx(-1.5)
    # A tiny step of the closed form moves at the speed of eq. 8 along (sin α, −cos α).
    dt, bz, a = 1e-7, -0.5, 0.7
    s = arc(np.array([0.0, 0.0, a]), r.radius, r.turn_rate(bz) * dt)
    assert s[:2] / dt == pytest.approx(r.speed(bz) * np.array([math.sin(a), -math.cos(a)]), rel=1e-6)


def test_field_off_stands_still():
    # Bz = 0: no speed and no turn (eq. 8), so 5 s with the field off after an arc leave the
    # robot exactly where the arc ended
    r = RobotParams(radius=1.0, charge_to_mass=1.0)
    assert r.speed(0.0) == 0.0 and r.turn_rate(0.0) == 0.0
    s0 = np.array([[1.0, 2.0, 0.3]])
    after_arc = propagate(s0, 1.0, 1.0, [1.5], [1.0])
    assert not np.allclose(after_arc, s0)  # the arc itself moves it
    assert np.array_equal(propagate(s0, 1.0, 1.0, [1.5, 5.0], [1.0, 0.0]), after_arc)


def test_circle_centre_is_fixed_while_turning():
    for sign in (1, -1):
        s0 = np.array([0.3, -0.2, 1.1])
        c0 = circle_centre(*s0, 1.5, sign)
        s1 = arc(s0, 1.5, sign * 2.0)
        assert circle_centre(*s1, 1.5, sign) == pytest.approx(c0, abs=1e-12)


@pytest.mark.parametrize("bad, match", [(dict(radius=0.0), "radius must be > 0"),
                                        (dict(radius=-1.0), "radius must be > 0"),
                                        (dict(charge_to_mass=math.nan), "charge_to_mass must be finite"),
                                        (dict(radius=math.inf), "radius must be finite")])
def test_bad_params_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        RobotParams(**bad)


def test_state_from_yaw_round_trip():
    s = RobotState.from_yaw(1.0, 2.0, 0.25)
    assert s.yaw == pytest.approx(0.25)
    with pytest.raises(ValueError, match="finite"):
        RobotState(0.0, math.nan, 0.0)


def test_theta_round_trip_and_switch_times():
    theta = [3.43, 1.57, 1.57, 1.57]
    sch = Schedule.from_theta(theta)
    assert sch.signs.tolist() == [1, -1, 1, -1]
    assert sch.switch_times == pytest.approx(np.cumsum(theta)[:-1])
    assert sch.total_time == pytest.approx(sum(theta))
    th, first = sch.to_theta(p=3)
    assert first == 1 and th == pytest.approx(theta + [0.0, 0.0])


def test_free_first_and_compression():
    sch = Schedule.from_theta([0.0, 2.0, 1.0, 0.0, 0.5])  # θ_1 = 0: effectively starts with −1
    th, first = sch.to_theta()
    assert first == -1 and th == pytest.approx([2.0, 1.5])  # the zero arc merges its neighbours
    assert sch.field_changes() == [(0.0, -1), (2.0, 1), (3.5, 0)]


def test_schedule_rejects_bad_segments():
    with pytest.raises(ValueError, match="directions must be -1, 0 or"):
        Schedule.from_segments([(1.0, 2)])
    with pytest.raises(ValueError, match="durations must be >= 0"):
        Schedule.from_segments([(-1.0, 1)])
    with pytest.raises(ValueError, match="first_sign must be"):
        Schedule.from_theta([1.0], first_sign=0)
    with pytest.raises(ValueError, match="field off"):
        Schedule.from_segments([(1.0, 1), (1.0, 0)]).to_theta()
