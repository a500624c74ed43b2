"""Motion-time model of one straight leg, and the shared time law of a synchronised move.

Two models:

- ``"trapezoid"`` (the default): rest to rest with speed limit ``v_max`` and acceleration limit
  ``a_max``. A leg long enough to reach ``v_max`` (``dist >= v_max**2 / a_max``) accelerates for
  ``v_max / a_max`` seconds, cruises, and brakes for as long:
  ``T = dist / v_max + v_max / a_max``. A shorter leg flies a triangular profile that peaks below
  ``v_max``: ``T = 2 * sqrt(dist / a_max)``.
- ``"constant"``: the paper's model, constant speed ``v_max`` from the first instant,
  ``T = dist / v_max`` (``a_max`` is ignored).

Synchronised transitions (docs/geometry.md) fly every UAV of a move with one normalised law
``gcs.planner.trajectory.law(tau, ramp)`` over the duration of the longest leg. ``ramp`` returns
the ramp fraction of that law which makes the longest leg fly exactly its rest-to-rest profile.
Every shorter leg is the same law scaled down by ``dist / dist_max``, so its speed and
acceleration stay below the limits too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Model = Literal["trapezoid", "constant"]
MODELS: tuple[str, ...] = ("trapezoid", "constant")


@dataclass(frozen=True)
class Kinematics:
    """Rest-to-rest time of straight legs under a speed (and acceleration) limit."""

    model: Model = "trapezoid"
    v_max: float = 1.0
    a_max: float = 1.0

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(
                f"kinematic model must be one of {', '.join(MODELS)}, got {self.model!r}"
            )
        for name in ("v_max", "a_max"):
            value = getattr(self, name)
            numeric = isinstance(value, int | float | np.integer | np.floating)
            if isinstance(value, bool) or not numeric:
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    @property
    def ramp_distance(self) -> float:
        """Shortest leg that reaches v_max (0 for the constant-speed model)."""
        if self.model == "constant":
            return 0.0
        return self.v_max**2 / self.a_max

    @property
    def text(self) -> str:
        """The limits for a sentence: "v_max 1 m/s and a_max 1 m/s^2"."""
        if self.model == "constant":
            return f"v_max {self.v_max:g} m/s"
        return f"v_max {self.v_max:g} m/s and a_max {self.a_max:g} m/s^2"

    def reach(self, seconds: float) -> float:
        """Longest rest-to-rest straight leg flown within ``seconds``."""
        if self.model == "constant":
            return self.v_max * seconds
        ramp_time = self.v_max / self.a_max
        if seconds >= 2 * ramp_time:
            return self.v_max * (seconds - ramp_time)
        return self.a_max * seconds**2 / 4.0

    @overload
    def duration(self, dist: float) -> float: ...

    @overload
    def duration(self, dist: FloatArray) -> FloatArray: ...

    def duration(self, dist: ArrayLike) -> FloatArray | float:
        """Rest-to-rest time of straight legs of length ``dist`` (elementwise, 0 for 0)."""
        d = np.asarray(dist, dtype=float)
        if not np.all(np.isfinite(d)) or np.any(d < 0):
            raise ValueError("leg distances must be finite and non-negative")
        if self.model == "constant":
            t = d / self.v_max
        else:
            full = d / self.v_max + self.v_max / self.a_max
            short = 2.0 * np.sqrt(d / self.a_max)
            t = np.where(d >= self.ramp_distance, full, short)
        if t.ndim == 0:
            return float(t)
        return t

    def ramp(self, dist_max: float) -> float:
        """Ramp fraction in [0, 0.5] of the shared law for a move whose longest leg is dist_max.

        With ``law(tau, ramp)`` over ``duration(dist_max)``, the longest leg reaches at most
        ``v_max`` and accelerates at most at ``a_max``; 0 for the constant-speed model.
        """
        d = float(dist_max)
        if not math.isfinite(d) or d < 0:
            raise ValueError(f"dist_max must be finite and non-negative, got {dist_max!r}")
        if self.model == "constant":
            return 0.0
        if d <= self.ramp_distance:
            return 0.5  # triangular profile (also the limit for a zero-length move)
        ramp_time = self.v_max / self.a_max
        return ramp_time / self.duration(d)
