"""flexhinge_fit: a calibration fitted to identification bags, and its held-out check (no rclpy).

Public API:

* :func:`load_measurements` (:mod:`.measurements`): bags -> usable channels per deflection,
  :class:`FitDataError` for bags that cannot support a fit.
* :func:`fit_calibration` (:mod:`.fit`) -> :class:`FittedCalibration` (``.text`` is the
  ``.toml`` in the shipped form, ``.write(path)``, ``.model()``).
* :func:`holdout_check` (:mod:`.holdout`): fit on some deflections, predict the others.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "FitDataError": "measurements",
    "Measurements": "measurements",
    "load_measurements": "measurements",
    "FittedCalibration": "fit",
    "fit_calibration": "fit",
    "holdout_check": "holdout",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import the public names lazily."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"flexhinge_fit.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'flexhinge_fit' has no attribute {name!r}")
