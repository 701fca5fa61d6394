"""The robot model of the paper (eqs. 1-11) and the angle conventions used on ROS topics.

Conventions
-----------
The paper's state is (x, y, α) with velocity ``C (sin α, −cos α)`` (eq. 8), where α is the
angle of the position around the centre of a clockwise circle (Fig. 1).  The heading, i.e. the
REP 103 yaw of the velocity, is therefore ``yaw = α − π/2`` and ``α = yaw + π/2``.  The field
turns every robot with ``α̇ = (q/m) Bz`` (eq. 7) at speed ``(q/m) |Bz| R`` (eqs. 4, 6): Bz > 0
turns counter-clockwise, Bz < 0 clockwise, Bz = 0 stops the robot.  The centre of the circle a
robot is on while turning with sign ``s = sign(Bz)`` is ``(x, y) + s R (cos α, sin α)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .units import HALF_PI, TWO_PI, FloatArray


def wrap_angle(angle: FloatArray | float) -> FloatArray | float:
    """Wrap an angle to [−π, π), as a ROS yaw is usually reported."""
    return (np.asarray(angle) + math.pi) % TWO_PI - math.pi if isinstance(angle, np.ndarray) \
        else (float(angle) + math.pi) % TWO_PI - math.pi


def yaw_from_alpha(alpha: FloatArray | float) -> FloatArray | float:
    """REP 103 heading (yaw) of a robot whose paper angle is α: yaw = α − π/2."""
    return wrap_angle(alpha - HALF_PI)


def alpha_from_yaw(yaw: FloatArray | float) -> FloatArray | float:
    """Paper angle α of a robot heading along ``yaw``: α = yaw + π/2."""
    return wrap_angle(yaw + HALF_PI)


def finite(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ValueError naming ``name`` if it is NaN or infinite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def positive(name: str, value: float) -> float:
    """Return ``value`` as a finite float > 0, or raise ValueError naming ``name``."""
    v = finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {v:g}")
    return v


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot: circle radius R [m] and charge-to-mass ratio q/m [C/kg]."""

    radius: float = 1.0
    charge_to_mass: float = 1.0

    def __post_init__(self) -> None:
        positive("radius", self.radius)
        positive("charge_to_mass", self.charge_to_mass)

    def speed(self, field_magnitude: float) -> float:
        """Speed C = q|B|R/m [m/s] (eq. 8)."""
        return self.charge_to_mass * abs(field_magnitude) * self.radius

    def turn_rate(self, bz: float) -> float:
        """Signed turn rate u = q Bz / m [rad/s] (eq. 8)."""
        return self.charge_to_mass * bz

    def angular_rate(self, field_magnitude: float) -> float:
        """|u| = q|B|/m [rad/s]: converts the paper's scaled time (eq. 10) to seconds."""
        return self.charge_to_mass * abs(field_magnitude)


@dataclass(frozen=True)
class RobotState:
    """Pose of one robot in the paper's coordinates: position [m] and α [rad]."""

    x: float
    y: float
    alpha: float

    def __post_init__(self) -> None:
        finite("x", self.x)
        finite("y", self.y)
        finite("alpha", self.alpha)

    @classmethod
    def from_yaw(cls, x: float, y: float, yaw: float) -> RobotState:
        """State from a REP 103 pose (x, y, yaw)."""
        return cls(x, y, float(alpha_from_yaw(finite("yaw", yaw))))

    @property
    def yaw(self) -> float:
        """REP 103 heading of this state."""
        return float(yaw_from_alpha(self.alpha))

    def as_array(self) -> FloatArray:
        return np.array([self.x, self.y, self.alpha], dtype=float)


def circle_centre(x: FloatArray | float, y: FloatArray | float, alpha: FloatArray | float,
                  radius: FloatArray | float, sign: FloatArray | float) -> FloatArray:
    """Centre of the circle traced when turning with ``sign`` (+1 CCW, −1 CW); shape (..., 2)."""
    return np.stack([x + sign * radius * np.cos(alpha), y + sign * radius * np.sin(alpha)], axis=-1)
