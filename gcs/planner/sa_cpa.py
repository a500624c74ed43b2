"""FCA-SA's conflict rows: the exact closest-approach test on stacked coordinates, in few calls.

``Kernel.hits(w0, u)`` says, for every pair, whether ``w0 + s u`` (s in [0, 1]) comes closer
than the safety distance: ``too_close(closest_approach_xyz(w0, u)[1], safety)`` of
``gcs.planner.collision``, to the last bit (the same floating-point operations in the same order:
dot products summed in coordinate order, s = -wu / uu clipped to [0, 1], |w0 + s u|^2 summed in
coordinate order, its square root against safety - TOLERANCE). What differs is the bookkeeping,
which was most of the time at the annealer's sizes (a few thousand pairs per call):

- the three coordinates are one array of shape (3, ...), so every step is one numpy call for all
  three (18 calls instead of about 40, no ``errstate`` or ``where`` temporaries);
- the temporaries live in buffers kept from call to call (``scratch``): a fresh array of a few
  hundred kB is mapped from the system and faulted in page by page on every call, which cost
  more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gcs.planner.collision import TOLERANCE

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class Kernel:
    """The exact conflict test at one safety distance, with reusable scratch buffers."""

    def __init__(self, safety: float) -> None:
        self.limit = safety - TOLERANCE
        self._buffers: dict[str, FloatArray] = {}

    def scratch(self, name: str, shape: tuple[int, ...]) -> FloatArray:
        """A float buffer of this shape (its content is whatever the last user left), valid
        until the next request of the same name."""
        size = math.prod(shape)
        buf = self._buffers.get(name)
        if buf is None or buf.size < size:
            buf = np.empty(max(size, 2 * buf.size if buf is not None else 0))
            self._buffers[name] = buf
        return buf[:size].reshape(shape)

    def hits(self, w0: FloatArray, u: FloatArray) -> BoolArray:
        """Pairs (any shape after the leading axis of 3 coordinates) closer than the safety
        distance. ``w0`` and ``u`` must not be the buffers "sq", "uu" or "s"."""
        shape = u.shape[1:]
        sq = np.multiply(u, u, out=self.scratch("sq", u.shape))
        uu = np.add(sq[0], sq[1], out=self.scratch("uu", shape))
        uu += sq[2]
        prod = np.multiply(w0, u, out=sq)
        s = np.add(prod[0], prod[1], out=self.scratch("s", shape))
        s += prod[2]  # wu
        moving = uu > 0.0
        np.divide(s, np.where(moving, uu, 1.0), out=s)  # (a masked divide is much slower)
        s *= moving  # 0 where the separation is constant (wu is finite: 0 or -0)
        np.negative(s, out=s)  # -(wu / uu) is (-wu) / uu: division rounds symmetrically
        np.maximum(s, 0.0, out=s)
        np.minimum(s, 1.0, out=s)
        gap = np.multiply(s, u, out=prod)
        gap += w0
        gap *= gap
        total = np.add(gap[0], gap[1], out=uu)
        total += gap[2]
        np.sqrt(total, out=total)
        close: BoolArray = total < self.limit
        return close
