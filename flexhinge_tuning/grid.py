"""The search window of the tuner and its resolution (thesis eqs. 4-6)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexhinge_tuning.errors import TuningInputError

__all__ = ["Grid"]


@dataclass(frozen=True)
class Grid:
    """The search window and its resolution (linear spacing on every axis).

    Parameters
    ----------
    n : int or tuple of 3 int
        Points per axis ``(K/gm, zeta_c, omega_c/omega_par)``; an int means the same on all.
    gain_ratio, zeta, freq_ratio : tuple of 2 float
        ``(lo, hi)`` of each axis (thesis eqs. 4-6 by default).
    """

    n: int | tuple[int, int, int] = 21
    gain_ratio: tuple[float, float] = (0.3, 1.0)
    zeta: tuple[float, float] = (0.01, 0.5)
    freq_ratio: tuple[float, float] = (1.0, 3.0)

    def __post_init__(self) -> None:
        n = self.n
        if isinstance(n, (int, np.integer)):
            n = (int(n),) * 3
        n = tuple(int(v) for v in n)
        if len(n) != 3:
            raise TuningInputError(f"grid n must be an int or 3 ints, got {self.n!r}")
        object.__setattr__(self, "n", n)
        for name, (lo, hi), k in zip(
            ("gain_ratio", "zeta", "freq_ratio"),
            (self.gain_ratio, self.zeta, self.freq_ratio),
            n,
            strict=True,
        ):
            if k < 1:
                raise TuningInputError(f"empty grid window: {name} has {k} points (needs >= 1)")
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise TuningInputError(
                    f"empty grid window: {name} = ({lo:g}, {hi:g}) needs finite lo <= hi"
                )
            if lo <= 0:
                raise TuningInputError(f"grid window {name} = ({lo:g}, {hi:g}) must be > 0")
            if k == 1 and lo != hi:
                raise TuningInputError(
                    f"grid {name} has 1 point but a window ({lo:g}, {hi:g}): "
                    "give lo == hi or more points"
                )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nK, nzeta, nomega)``."""
        return self.n  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Number of grid points."""
        a, b, c = self.shape
        return a * b * c

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three axes (normalised values)."""
        nk, nz, nw = self.shape
        return (
            np.linspace(*self.gain_ratio, nk),
            np.linspace(*self.zeta, nz),
            np.linspace(*self.freq_ratio, nw),
        )

    def points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flattened ``(K/gm, zeta, ratio)`` of all points, C order over :attr:`shape`."""
        kk, zz, ww = np.meshgrid(*self.axes(), indexing="ij")
        return kk.ravel(), zz.ravel(), ww.ravel()

    def window_corners(self) -> tuple[tuple[float, float], ...]:
        """The four ``(zeta, ratio)`` corners of the shape window."""
        return tuple((z, w) for z in self.zeta for w in self.freq_ratio)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description."""
        return {
            "n": list(self.shape),
            "gain_ratio": list(self.gain_ratio),
            "zeta": list(self.zeta),
            "freq_ratio": list(self.freq_ratio),
        }
