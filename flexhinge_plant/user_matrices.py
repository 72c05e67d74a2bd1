"""A user's own per-deflection state-space matrices (``.npz`` or MATLAB ``.mat``).

A lab exporting from a multibody tool provides, for n tabulated deflections:

=====================  ==============  ==================================================
array                  shape           meaning
=====================  ==============  ==================================================
``deflection_deg``     (n,)            strictly increasing deflections in degrees
``A``                  (n, nx, nx)     continuous-time state matrices
``B``                  (n, nx, 4)      inputs M [N*m], F [N], V1a, V2a [V]
``C``                  (n, 5, nx)      outputs theta [rad], z1, z2 [m], V1b, V2b [V]
``D``                  (n, 5, 4)       direct feed-through
``parasitic_frequency_hz``  (n,)       optional: frequency of the mode of interest
``symmetric``          scalar          optional (default false): model at -d equals +d
``name``               string          optional
=====================  ==============  ==================================================

In a ``.mat`` file MATLAB's natural layout ``A(:, :, k)`` (deflection last) is accepted too.

The matrices are interpolated element-wise (PCHIP) between the tabulated deflections. That is only
meaningful when the realisations are **consistent across deflections**: the same state
coordinates at every deflection (e.g. a modal realisation with the same mode order and
normalisation, as :mod:`flexhinge_plant.modal_model` uses), not independently balanced or
minimal realisations, whose state bases differ from one deflection to the next.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.io

from flexhinge_plant.calibration import INPUT_NAMES, OUTPUT_NAMES, ModelFileError
from flexhinge_plant.interpolation import DeflectionTable
from flexhinge_plant.modal_model import named_state_space

if TYPE_CHECKING:
    import control

__all__ = ["UserMatrixModel", "export_matrices", "load_user_matrices", "save_user_matrices"]

MIN_PARASITIC_HZ = 15.0
"""Without ``parasitic_frequency_hz`` in the file, the mode of interest is taken as the mode above
this frequency with the largest estimated F->z1 resonance peak."""


class UserMatrixModel:
    """Deflection-dependent model from tabulated state-space matrices.

    Same interface as :class:`flexhinge_plant.modal_model.DeflectionModel` (``matrices``,
    ``state_space``, ``frequency_response``, ``parasitic_frequency_hz``, ``dc_gain``,
    ``deflection_range_deg``).

    Parameters
    ----------
    deflection_deg : array_like
        (n,) tabulated deflections in degrees, strictly increasing.
    a, b, c, d : array_like
        (n, nx, nx), (n, nx, 4), (n, 5, nx), (n, 5, 4) continuous-time matrices.
    symmetric : bool
        Mirror the table to negative deflections (all deflections must then be >= 0).
    parasitic_frequency_hz : array_like, optional
        (n,) frequency of the mode of interest; estimated from the matrices when omitted.
    name : str
        Model name.
    file : str
        Where the data came from (used in error messages).

    Raises
    ------
    ModelFileError
        If any array has the wrong shape or non-finite values.
    """

    input_names = INPUT_NAMES
    output_names = OUTPUT_NAMES

    def __init__(
        self,
        deflection_deg: Any,
        a: Any,
        b: Any,
        c: Any,
        d: Any,
        *,
        symmetric: bool = False,
        parasitic_frequency_hz: Any = None,
        name: str = "user",
        file: str = "<arrays>",
    ) -> None:
        self.name = name
        self.file = file
        arrays = _validate(file, deflection_deg, a, b, c, d, symmetric, parasitic_frequency_hz)
        self._deg, a, b, c, d, fpar = arrays
        self.n_states = a.shape[1]
        self.state_names = tuple(f"x{i}" for i in range(self.n_states))
        what = f"user matrices {file!r}"
        self._tables = [DeflectionTable(self._deg, m, symmetric, what) for m in (a, b, c, d)]
        self._fpar = DeflectionTable(self._deg, fpar, symmetric, what) if fpar is not None else None

    @property
    def deflection_range_deg(self) -> tuple[float, float]:
        """The deflection range ``(lo, hi)`` in degrees."""
        return self._tables[0].range_deg

    @property
    def deflection_deg(self) -> tuple[float, ...]:
        """Tabulated deflections in degrees."""
        return tuple(float(x) for x in self._deg)

    def matrices(
        self, deflection_deg: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return the element-wise interpolated ``(A, B, C, D)`` at a deflection.

        Raises
        ------
        ValueError
            If the deflection is outside :attr:`deflection_range_deg` (the message names it).
        """
        a, b, c, d = (t(deflection_deg) for t in self._tables)
        return a, b, c, d

    def state_space(self, deflection_deg: float) -> control.StateSpace:
        """Return the model at a deflection as a named ``control.StateSpace``."""
        return named_state_space(self, deflection_deg)

    def frequency_response(self, deflection_deg: float, freq_hz: np.ndarray) -> np.ndarray:
        """Return ``C (j w I - A)^-1 B + D`` as a complex array (5, 4, n) (direct solve)."""
        a, b, c, d = self.matrices(deflection_deg)
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        s = 2j * math.pi * f
        x = np.linalg.solve(s[:, None, None] * np.eye(self.n_states)[None] - a[None], b[None])
        h = np.einsum("on,fni->oif", c, x) + d[:, :, None]
        return h

    def dc_gain(self, deflection_deg: float) -> np.ndarray:
        """Return the static gain matrix (5, 4) at a deflection."""
        return self.frequency_response(deflection_deg, np.array([0.0]))[:, :, 0].real

    def eigenfrequencies_hz(self, deflection_deg: float) -> np.ndarray:
        """Return the undamped natural frequencies |lambda| / 2 pi of the oscillatory poles."""
        ev = np.linalg.eigvals(self.matrices(deflection_deg)[0])
        return np.sort(np.abs(ev[ev.imag > 0])) / (2 * math.pi)

    def parasitic_frequency_hz(self, deflection_deg: float) -> float:
        """Return the frequency (Hz) of the mode of interest at a deflection.

        From the file's ``parasitic_frequency_hz`` when given, else the oscillatory mode above
        :data:`MIN_PARASITIC_HZ` whose estimated F->z1 resonance peak ``|r| / |Re(lambda)|`` is
        largest.
        """
        if self._fpar is not None:
            return float(self._fpar(deflection_deg))
        a, b, c, _ = self.matrices(deflection_deg)
        ev, v = np.linalg.eig(a)
        res = (c[1] @ v) * np.linalg.solve(v, b[:, 1])
        f = np.abs(ev) / (2 * math.pi)
        ok = (ev.imag > 0) & (f > MIN_PARASITIC_HZ)
        if not ok.any():
            raise ValueError(f"{self.file}: no oscillatory mode above {MIN_PARASITIC_HZ} Hz")
        score = np.where(ok, np.abs(res) / np.maximum(np.abs(ev.real), 1e-300), -np.inf)
        return float(f[int(np.argmax(score))])


def _validate(
    file: str, deg: Any, a: Any, b: Any, c: Any, d: Any, symmetric: bool, fpar: Any
) -> tuple[np.ndarray, ...]:
    try:
        x = np.asarray(deg, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ModelFileError(file, "deflection_deg", "must be an array of numbers") from None
    n = x.size
    if n == 0:
        raise ModelFileError(file, "deflection_deg", "must not be empty")
    if not np.all(np.isfinite(x)):
        raise ModelFileError(file, "deflection_deg", "contains non-finite values")
    if n > 1 and np.any(np.diff(x) <= 0):
        i = int(np.argmax(np.diff(x) <= 0)) + 1
        raise ModelFileError(
            file,
            f"deflection_deg[{i}]",
            f"deflection_deg values must be strictly increasing, got {x[i]:g} after {x[i - 1]:g}",
        )
    if symmetric and x[0] < 0:
        raise ModelFileError(
            file, "deflection_deg[0]", f"must be >= 0 when symmetric is true, got {x[0]:g}"
        )
    a = _array(file, "A", a)
    if a.ndim != 3 or a.shape[0] != n or a.shape[1] != a.shape[2] or a.shape[1] == 0:
        raise ModelFileError(file, "A", f"must have shape (n, nx, nx) with n = {n}, got {a.shape}")
    nx = a.shape[1]
    out = [x, a]
    for key, arr, shape in (("B", b, (n, nx, 4)), ("C", c, (n, 5, nx)), ("D", d, (n, 5, 4))):
        arr = _array(file, key, arr)
        if arr.shape != shape:
            raise ModelFileError(
                file, key, f"must have shape {shape} (n = {n}, nx = {nx}), got {arr.shape}"
            )
        out.append(arr)
    for key, arr in zip("ABCD", out[1:], strict=True):
        bad = ~np.isfinite(arr)
        if bad.any():
            k, *idx = np.argwhere(bad)[0]
            raise ModelFileError(
                file,
                f"{key}[{k}]",
                f"contains non-finite values (e.g. {arr[(k, *idx)]} at "
                f"{list(map(int, idx))}, deflection {x[k]:g} deg)",
            )
    if fpar is not None:
        fp = _array(file, "parasitic_frequency_hz", fpar).ravel()
        if fp.shape != (n,) or not np.all(np.isfinite(fp)) or np.any(fp <= 0):
            raise ModelFileError(
                file, "parasitic_frequency_hz", f"must be {n} finite values > 0, got {fp.tolist()}"
            )
        out.append(fp)
    else:
        out.append(None)
    return tuple(out)


def _array(file: str, key: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelFileError(file, key, "must be a numeric array") from None
    return arr


def load_user_matrices(path: str | Path) -> UserMatrixModel:
    """Load per-deflection matrices from a ``.npz`` or MATLAB ``.mat`` file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file; its suffix selects the format.

    Returns
    -------
    UserMatrixModel
        The model.

    Raises
    ------
    ModelFileError
        If the file cannot be read, an array is missing, or shapes/values are invalid.
    """
    path = Path(path)
    file = str(path)
    suffix = path.suffix.lower()
    raw = _read_arrays(path, suffix)
    for key in ("deflection_deg", "A", "B", "C", "D"):
        if key not in raw:
            raise ModelFileError(file, key, "missing")
    deg = np.asarray(raw["deflection_deg"], dtype=float).ravel()
    mats = {k: np.asarray(raw[k]) for k in "ABCD"}
    if suffix == ".mat":
        mats = {k: _mat_layout(v, deg.size) for k, v in mats.items()}
    symmetric = False
    if "symmetric" in raw:
        sym = np.asarray(raw["symmetric"]).ravel()
        if sym.size != 1 or sym.dtype.kind not in "biuf":
            raise ModelFileError(file, "symmetric", "must be a scalar true/false")
        symmetric = bool(sym[0])
    name = path.stem
    if "name" in raw:
        nm = np.asarray(raw["name"]).ravel()
        name = str(nm[0]) if nm.size else name
    return UserMatrixModel(
        deg,
        mats["A"],
        mats["B"],
        mats["C"],
        mats["D"],
        symmetric=symmetric,
        parasitic_frequency_hz=raw.get("parasitic_frequency_hz"),
        name=name,
        file=file,
    )


_FORMATS = {
    ".npz": "an .npz archive of arrays (numpy.savez)",
    ".mat": "a MATLAB .mat file (scipy.io.loadmat)",
}


def _read_arrays(path: Path, suffix: str) -> dict[str, np.ndarray]:
    """The named arrays of an ``.npz`` or ``.mat`` file; `ModelFileError` for any unreadable one."""
    file = str(path)
    if suffix not in _FORMATS:
        raise ModelFileError(file, "file", f"unknown format {suffix!r} (use .npz or .mat)")
    if not path.is_file():
        raise ModelFileError(file, "file", "no such file")
    if path.stat().st_size == 0:
        raise ModelFileError(file, "file", f"is empty, expected {_FORMATS[suffix]}")
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                if not hasattr(z, "files"):
                    raise ValueError("a single .npy array, not an archive")
                return {k: z[k] for k in z.files}
        return {k: v for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}
    except OSError as exc:
        raise ModelFileError(file, "file", f"cannot be read ({exc.strerror or exc})") from None
    except Exception:  # numpy and scipy raise many kinds (EOFError, MatReadError, pickle, zip)
        raise ModelFileError(file, "file", f"is not {_FORMATS[suffix]}") from None


def _mat_layout(arr: np.ndarray, n: int) -> np.ndarray:
    """MATLAB stores A(:, :, k): move a trailing deflection axis to the front."""
    if arr.ndim == 2 and n == 1:
        return arr[None]
    if arr.ndim == 3 and arr.shape[0] != n and arr.shape[-1] == n:
        return np.moveaxis(arr, -1, 0)
    return arr


def save_user_matrices(
    path: str | Path,
    deflection_deg: Any,
    a: Any,
    b: Any,
    c: Any,
    d: Any,
    *,
    symmetric: bool = False,
    parasitic_frequency_hz: Any = None,
    name: str | None = None,
) -> Path:
    """Write per-deflection matrices in the layout :func:`load_user_matrices` reads.

    Parameters
    ----------
    path : str or pathlib.Path
        Target ``.npz`` or ``.mat`` file (``.mat`` gets MATLAB's deflection-last layout).
    deflection_deg, a, b, c, d : array_like
        As for :class:`UserMatrixModel` (deflection axis first).
    symmetric : bool
        Stored as a scalar flag.
    parasitic_frequency_hz : array_like, optional
        (n,) frequencies of the mode of interest.
    name : str, optional
        Model name.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    path = Path(path)
    data: dict[str, Any] = {
        "deflection_deg": np.asarray(deflection_deg, dtype=float),
        "A": np.asarray(a, float),
        "B": np.asarray(b, float),
        "C": np.asarray(c, float),
        "D": np.asarray(d, float),
        "symmetric": np.array(bool(symmetric)),
    }
    if parasitic_frequency_hz is not None:
        data["parasitic_frequency_hz"] = np.asarray(parasitic_frequency_hz, dtype=float)
    if name is not None:
        data["name"] = np.array(name)
    if path.suffix.lower() == ".mat":
        for k in "ABCD":
            data[k] = np.moveaxis(data[k], 0, -1)
        data["symmetric"] = np.array(float(symmetric))
        scipy.io.savemat(path, data)
    else:
        np.savez(path, **data)
    return path


def export_matrices(
    model: Any, deflection_deg: Any, path: str | Path, *, symmetric: bool = False
) -> Path:
    """Tabulate a model's ``matrices()`` at the given deflections and save them.

    Parameters
    ----------
    model : DeflectionModel or UserMatrixModel
        Any model with ``matrices(deg)``, ``parasitic_frequency_hz(deg)`` and ``name``.
    deflection_deg : array_like
        Deflections to tabulate (strictly increasing).
    path : str or pathlib.Path
        Target ``.npz`` or ``.mat`` file.
    symmetric : bool
        Store the flag that mirrors the table to negative deflections.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    degs = np.asarray(deflection_deg, dtype=float)
    mats = [model.matrices(x) for x in degs]
    a, b, c, d = (np.array([m[i] for m in mats]) for i in range(4))
    return save_user_matrices(
        path,
        degs,
        a,
        b,
        c,
        d,
        symmetric=symmetric,
        parasitic_frequency_hz=[model.parasitic_frequency_hz(x) for x in degs],
        name=getattr(model, "name", None),
    )
