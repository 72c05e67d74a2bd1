"""flexhinge_tuning: FRF estimation and the thesis' PPF/RFC tuning method, offline (no rclpy).

Public API (see the modules for details):

* FRF estimation (:mod:`.frf`): :func:`estimate_frf` (H1 + coherence from numpy arrays,
  periodic or Welch), :func:`assemble_frd` (per-input estimates -> 5x4),
  :class:`PeriodicExcitation`, :class:`WelchExcitation`, :func:`periodic_chirp`,
  :func:`save_frf_set` / :func:`load_frf_set`.
* Plant properties (:mod:`.plant_props`): ``omega_par`` and the leafspring-A ``gm`` from a model
  or FRF data.
* Tuning: the search (:mod:`.tuning`): :func:`tune`, :func:`evaluate`,
  :func:`closed_loop_response`, :func:`text_progress`; its sources (:mod:`.sources`):
  :class:`ModelSource`, :class:`FrdSource`; its window (:mod:`.grid`): :class:`Grid`; its
  results (:mod:`.results`): :class:`TuningResult`, :class:`DeflectionSearch`,
  :class:`PointEvaluation`.
* Report (:mod:`.report`): :func:`write_report`, :class:`MeasuredDeflection`.
* Errors: :class:`TuningInputError`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "TuningInputError": "errors",
    "FrfEstimate": "frf",
    "PeriodicExcitation": "frf",
    "WelchExcitation": "frf",
    "assemble_frd": "frf",
    "estimate_frf": "frf",
    "load_frf_set": "frf",
    "periodic_chirp": "frf",
    "save_frf_set": "frf",
    "MeasuredDeflection": "report",
    "write_report": "report",
    "DeflectionSearch": "results",
    "FrdSource": "sources",
    "Grid": "grid",
    "ModelSource": "sources",
    "PointEvaluation": "results",
    "TuningResult": "results",
    "closed_loop_response": "tuning",
    "evaluate": "tuning",
    "text_progress": "tuning",
    "tune": "tuning",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import the public names lazily (``import flexhinge_tuning.gain_margin`` stays light)."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"flexhinge_tuning.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'flexhinge_tuning' has no attribute {name!r}")
