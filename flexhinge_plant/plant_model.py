"""The interface every plant model offers, and loading one from a name or file.

Two implementations: :class:`flexhinge_plant.modal_model.DeflectionModel` (a calibration file)
and :class:`flexhinge_plant.user_matrices.UserMatrixModel` (a user's tabulated matrices). The
sampled rig (:mod:`flexhinge_plant.sampled_rig`) and the tools only use this interface.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from flexhinge_plant.calibration import ModelFileError, available_calibrations
from flexhinge_plant.modal_model import DeflectionModel
from flexhinge_plant.user_matrices import load_user_matrices

if TYPE_CHECKING:
    import control

__all__ = ["PlantModel", "load_model"]


@runtime_checkable
class PlantModel(Protocol):
    """A deflection-dependent 5x4 plant: inputs M, F, V1a, V2a; outputs theta, z1, z2, V1b, V2b.

    The state coordinates must mean the same at every deflection (the sampled rig keeps the state
    when it re-evaluates the model at a new angle).
    """

    name: str
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    n_states: int

    @property
    def deflection_range_deg(self) -> tuple[float, float]:
        """The deflection range ``(lo, hi)`` in degrees."""
        ...

    def matrices(
        self, deflection_deg: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous-time ``(A, B, C, D)`` at a deflection."""
        ...

    def state_space(self, deflection_deg: float) -> control.StateSpace:
        """Named ``control.StateSpace`` at a deflection."""
        ...

    def frequency_response(self, deflection_deg: float, freq_hz: np.ndarray) -> np.ndarray:
        """Complex response (5, 4, n) at ``freq_hz``."""
        ...

    def parasitic_frequency_hz(self, deflection_deg: float) -> float:
        """Frequency of the mode of interest."""
        ...

    def dc_gain(self, deflection_deg: float) -> np.ndarray:
        """Static gain matrix (5, 4)."""
        ...


def load_model(source: str | Path) -> PlantModel:
    """Load a plant model by shipped calibration name or by file.

    Parameters
    ----------
    source : str or pathlib.Path
        ``"model"`` / ``"rig"`` (shipped calibrations), a ``.toml`` calibration, or a ``.npz`` /
        ``.mat`` file of per-deflection matrices.

    Returns
    -------
    PlantModel
        A :class:`DeflectionModel` or a :class:`UserMatrixModel`.

    Raises
    ------
    ModelFileError
        If the file is missing, of an unknown kind, or invalid.
    """
    text = str(source)
    path = Path(source)
    if not path.suffix and text in available_calibrations():
        return DeflectionModel.from_file(text)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return DeflectionModel.from_file(path)
    if suffix in (".npz", ".mat"):
        return load_user_matrices(path)
    raise ModelFileError(
        text,
        "file",
        "unknown model kind: give 'model', 'rig', a .toml "
        "calibration, or a .npz / .mat matrix file",
    )
