"""flexhinge_robustness: Monte Carlo robustness of the damper settings over model uncertainty.

Public API (see the modules for details):

* Uncertainty (:mod:`.uncertainty`): :func:`load_uncertainty` (a TOML file the user edits; the
  shipped default is :func:`default_uncertainty_path`), :class:`Uncertainty`,
  :class:`UncertaintyFileError`, :func:`zero_uncertainty`.
* Perturbed plants (:mod:`.perturb`): :func:`draw_samples`, :func:`perturbed_calibration`.
* The study (:mod:`.study`): :func:`robustness_response` -> :class:`RobustnessResult`.
* Running it (:mod:`.cluster`): :func:`study_client` (a ``dask.distributed`` client).
* Rendering: :func:`robustness_plot` (PNG, :mod:`.plot`), :func:`robustness_section`
  (markdown, :mod:`.section`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Uncertainty": "uncertainty",
    "UncertaintyFileError": "uncertainty",
    "default_uncertainty_path": "uncertainty",
    "load_uncertainty": "uncertainty",
    "zero_uncertainty": "uncertainty",
    "PlantSamples": "perturb",
    "draw_samples": "perturb",
    "perturbed_calibration": "perturb",
    "DAMPING_LAWS": "study",
    "RobustnessResult": "study",
    "robustness_response": "study",
    "tuned_settings": "study",
    "study_client": "cluster",
    "robustness_plot": "plot",
    "robustness_section": "section",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import the public names lazily (the CLI's --help stays fast)."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"flexhinge_robustness.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'flexhinge_robustness' has no attribute {name!r}")
