"""Frequency-response (H1) estimation from sampled input/output records (no rclpy).

The bag reader hands over numpy arrays: the excited input's samples, the output samples, the
sample rate and how the excitation was made.  Two estimators:

* **Periodic excitation** (:class:`PeriodicExcitation`, e.g. a periodic chirp): segment length =
  one period, rectangular window, no overlap, no detrending, the first ``drop_periods`` periods
  dropped (transient), the rest averaged.  For a periodic input in steady state every DFT bin is
  leakage free, so H1 is exact up to noise (docs/architecture.md, "Identification": ~1.5-2 %
  error, coherence >= 0.998 at 2 kHz on the emulated rig, damped loops).  Frequencies: the bins
  ``k fs / P`` inside ``[f_lo_hz, f_hi_hz]`` that carry input power.
* **Non-periodic excitation** (:class:`WelchExcitation`): Welch averaging with a (Hann) window
  and overlap.

Both are ``scipy.signal.csd`` / ``welch`` (``Pxy = conj(X) Y``): ``H1 = P_uy / P_uu`` and coherence
``|P_uy|^2 / (P_uu P_yy)``.  The result is a ``control.FrequencyResponseData`` with named
input/outputs plus the coherence; :func:`assemble_frd` joins the per-input estimates of several
records (one per excited input) into the full 5x4.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.signal

from flexhinge_tuning.errors import TuningInputError

__all__ = [
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "FrfEstimate",
    "PeriodicExcitation",
    "WelchExcitation",
    "assemble_frd",
    "estimate_frf",
    "load_frf_set",
    "periodic_chirp",
    "save_frf_set",
]

INPUT_NAMES: tuple[str, ...] = ("M", "F", "V1a", "V2a")
OUTPUT_NAMES: tuple[str, ...] = ("theta", "z1", "z2", "V1b", "V2b")


@dataclass(frozen=True)
class PeriodicExcitation:
    """How a periodic excitation sits in the record.

    Attributes
    ----------
    period_samples : int
        Samples per period (= segment length).
    n_periods : int
        Periods in the record, dropped ones included.
    f_lo_hz, f_hi_hz : float
        Excited band (e.g. the chirp's start and end frequencies).
    drop_periods : int
        Leading periods discarded (transient); default 1.
    start_sample : int
        Index of the first sample of the first period in the arrays.
    """

    period_samples: int
    n_periods: int
    f_lo_hz: float
    f_hi_hz: float
    drop_periods: int = 1
    start_sample: int = 0

    @classmethod
    def from_chirp_definition(
        cls, definition: Mapping[str, Any], first_step: int = 0
    ) -> PeriodicExcitation:
        """From the chirp definition an identification bag stores
        (``flexhinge_ident.chirp.ChirpSpec.definition``: ``period_samples``, ``n_periods``,
        ``drop_periods``, the claimed ``band_hz`` or else ``f0_hz`` and ``f1_effective_hz`` or
        ``f1_hz``, ``start_step``), for arrays whose element 0 is plant step ``first_step``."""
        try:
            start = definition.get("start_step")
            period, n_periods = int(definition["period_samples"]), int(definition["n_periods"])
            f_lo, f_hi = definition.get(
                "band_hz",
                (definition["f0_hz"], definition.get("f1_effective_hz", definition["f1_hz"])),
            )
            return cls(
                period,
                n_periods,
                float(f_lo),
                float(f_hi),
                int(definition.get("drop_periods", 1)),
                int(start) - int(first_step) if start is not None else 0,
            )
        except KeyError as exc:
            raise TuningInputError(
                f"chirp definition lacks {exc}: needs period_samples, "
                "n_periods, f0_hz, f1_hz (and start_step)"
            ) from None


@dataclass(frozen=True)
class WelchExcitation:
    """Welch averaging for a non-periodic excitation (sweep, noise).

    Attributes
    ----------
    segment_samples : int
        Segment length.
    f_lo_hz, f_hi_hz : float
        Band to return.
    overlap : float
        Fraction of overlap between segments (default 0.5).
    window : str
        scipy window name (default ``'hann'``).
    start_sample : int
        First sample used.
    """

    segment_samples: int
    f_lo_hz: float
    f_hi_hz: float
    overlap: float = 0.5
    window: str = "hann"
    start_sample: int = 0


@dataclass
class FrfEstimate:
    """An H1 estimate with coherence.

    Attributes
    ----------
    frd : control.FrequencyResponseData
        Outputs x inputs, named; frequencies in rad/s as python-control wants them.
    coherence : numpy.ndarray
        (n_outputs, n_inputs, n_freq), NaN where not identified.
    freq_hz : numpy.ndarray
        (n_freq,) frequencies in Hz.
    n_averages : int
        Periods / segments averaged.
    method : str
        ``'periodic'`` or ``'welch'``.
    """

    frd: control.FrequencyResponseData
    coherence: np.ndarray
    freq_hz: np.ndarray
    n_averages: int
    method: str

    @property
    def input_names(self) -> tuple[str, ...]:
        """Input labels."""
        return tuple(self.frd.input_labels)

    @property
    def output_names(self) -> tuple[str, ...]:
        """Output labels."""
        return tuple(self.frd.output_labels)

    def response(self, output: str, input_: str) -> np.ndarray:
        """Complex response of one channel (n_freq,)."""
        return np.asarray(self.frd.frdata)[self._o(output), self._i(input_)]

    def coherence_of(self, output: str, input_: str) -> np.ndarray:
        """Coherence of one channel (n_freq,)."""
        return self.coherence[self._o(output), self._i(input_)]

    def _o(self, name: str) -> int:
        if name not in self.output_names:
            raise TuningInputError(
                f"no output {name!r} in the estimate (have {', '.join(self.output_names)})"
            )
        return self.output_names.index(name)

    def _i(self, name: str) -> int:
        if name not in self.input_names:
            raise TuningInputError(
                f"no input {name!r} in the estimate (have {', '.join(self.input_names)})"
            )
        return self.input_names.index(name)


def periodic_chirp(
    sample_rate_hz: float,
    period_samples: int,
    n_periods: int,
    f_lo_hz: float,
    f_hi_hz: float,
    amplitude: float = 1.0,
    kind: str = "linear",
) -> tuple[np.ndarray, PeriodicExcitation]:
    """A chirp from ``f_lo_hz`` to ``f_hi_hz`` repeated ``n_periods`` times (reference signal).

    Returns
    -------
    signal : numpy.ndarray
        ``n_periods * period_samples`` samples.
    excitation : PeriodicExcitation
        Its description (first period to be dropped).
    """
    if period_samples < 2 or n_periods < 1:
        raise TuningInputError("periodic chirp needs period_samples >= 2 and n_periods >= 1")
    t = np.arange(period_samples) / sample_rate_hz
    big_t = period_samples / sample_rate_hz
    if kind == "linear":
        phase = 2 * math.pi * (f_lo_hz * t + 0.5 * (f_hi_hz - f_lo_hz) * t * t / big_t)
    elif kind == "log":
        k = math.log(f_hi_hz / f_lo_hz) / big_t
        phase = 2 * math.pi * f_lo_hz * (np.exp(k * t) - 1.0) / k
    else:
        raise TuningInputError(f"chirp kind must be 'linear' or 'log', got {kind!r}")
    one = amplitude * np.sin(phase)
    return np.tile(one, n_periods), PeriodicExcitation(period_samples, n_periods, f_lo_hz, f_hi_hz)


def _outputs(y: Any, n: int, names: Sequence[str] | None) -> tuple[np.ndarray, tuple[str, ...]]:
    if isinstance(y, Mapping):
        if not y:
            raise TuningInputError("no output signals given")
        keys = tuple(str(k) for k in y)
        arrays = []
        for k in keys:
            a = np.asarray(y[k], dtype=float)
            if a.ndim != 1:
                raise TuningInputError(f"output {k!r} must be 1-D, got shape {a.shape}")
            arrays.append(a)
        lengths = {k: a.size for k, a in zip(keys, arrays, strict=True)}
        bad = {k: m for k, m in lengths.items() if m != n}
        if bad:
            raise TuningInputError(
                "inconsistent arrays: the input has "
                f"{n} samples but " + ", ".join(f"{k!r} has {m}" for k, m in bad.items())
            )
        return np.column_stack(arrays), keys
    arr = np.asarray(y, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise TuningInputError(
            f"outputs must be (n_samples,) or (n_samples, n_outputs), got shape {arr.shape}"
        )
    if arr.shape[0] != n:
        if arr.shape[1] == n:
            raise TuningInputError(
                f"inconsistent arrays: outputs are {arr.shape}, the input "
                f"{n} samples: pass (n_samples, n_outputs), not transposed"
            )
        raise TuningInputError(
            f"inconsistent arrays: the input has {n} samples, the outputs {arr.shape[0]}"
        )
    if names is None:
        names = (
            OUTPUT_NAMES
            if arr.shape[1] == len(OUTPUT_NAMES)
            else tuple(f"y{i}" for i in range(arr.shape[1]))
        )
    names = tuple(str(v) for v in names)
    if len(names) != arr.shape[1]:
        raise TuningInputError(
            f"inconsistent arrays: {arr.shape[1]} output signals but {len(names)} output names"
        )
    return arr, names


def estimate_frf(
    u: Any,
    y: Any,
    sample_rate_hz: float,
    excitation: PeriodicExcitation | WelchExcitation,
    *,
    input_name: str = "F",
    output_names: Sequence[str] | None = None,
    min_input_level: float = 1e-2,
) -> FrfEstimate:
    """Estimate the frequency responses from one excited input to every output (H1).

    Parameters
    ----------
    u : array_like
        (n,) samples of the excited input (physical units).
    y : array_like or mapping
        (n,) / (n, n_out) output samples, or a mapping name -> (n,) array.
    sample_rate_hz : float
        Sample rate.
    excitation : PeriodicExcitation or WelchExcitation
        How the excitation sits in the record (periodic: rectangular window, segment = period,
        first period(s) dropped; otherwise Welch).
    input_name : str
        Name of the excited input (``'M'``, ``'F'``, ``'V1a'``, ``'V2a'``).
    output_names : sequence of str, optional
        Output names (default: the plant's five when there are five columns; the mapping's keys).
    min_input_level : float
        Bins whose input amplitude is below this fraction of the largest in-band one are left
        out (periodic: a chirp's band edges; Welch: ignored).

    Returns
    -------
    FrfEstimate
        ``frd`` (n_out x 1) and coherence (n_out, 1, n_freq).

    Raises
    ------
    TuningInputError
        With one sentence saying what is missing: record too short (for the excitation, or the
        period/segment too short for the lowest frequency), zero input, inconsistent arrays,
        non-finite samples, bad sample rate or band.
    """
    fs = float(sample_rate_hz)
    if not (math.isfinite(fs) and fs > 0):
        raise TuningInputError(f"sample rate must be a positive number of Hz, got {sample_rate_hz}")
    uu = np.asarray(u, dtype=float)
    if uu.ndim != 1:
        raise TuningInputError(f"the input must be a 1-D array of samples, got shape {uu.shape}")
    n = uu.size
    if n == 0:
        raise TuningInputError("the input record is empty")
    yy, names = _outputs(y, n, output_names)
    if not np.all(np.isfinite(uu)):
        raise TuningInputError(f"input {input_name!r} has NaN/inf samples")
    bad = [names[i] for i in range(yy.shape[1]) if not np.all(np.isfinite(yy[:, i]))]
    if bad:
        raise TuningInputError(f"outputs {', '.join(bad)} have NaN/inf samples")
    f_lo, f_hi = float(excitation.f_lo_hz), float(excitation.f_hi_hz)
    if not (0 < f_lo < f_hi):
        raise TuningInputError(
            f"excited band must satisfy 0 < f_lo < f_hi, got ({f_lo:g}, {f_hi:g}) Hz"
        )
    if f_hi > fs / 2:
        raise TuningInputError(
            f"excited band reaches {f_hi:g} Hz, above the Nyquist frequency "
            f"{fs / 2:g} Hz of {fs:g} Hz sampling"
        )
    start = int(excitation.start_sample)
    if start < 0:
        raise TuningInputError(f"start_sample must be >= 0, got {start}")
    if isinstance(excitation, PeriodicExcitation):
        p = int(excitation.period_samples)
        if p < 2:
            raise TuningInputError(f"period must have >= 2 samples, got {p}")
        if fs / p > f_lo:
            raise TuningInputError(
                f"period too short for the lowest frequency: {p} samples = {p / fs:.4g} s "
                f"resolves {fs / p:.4g} Hz, but the excitation starts at {f_lo:g} Hz (needs a "
                f"period of >= {math.ceil(fs / f_lo)} samples)"
            )
        used = int(excitation.n_periods) - int(excitation.drop_periods)
        if excitation.drop_periods < 0 or used < 2:
            raise TuningInputError(
                f"periodic excitation needs at least 2 averaged periods after dropping "
                f"{excitation.drop_periods} (coherence needs >= 2 averages); n_periods = "
                f"{excitation.n_periods}"
            )
        need = start + int(excitation.n_periods) * p
        if n < need:
            have = (n - start) / p if n > start else 0.0
            raise TuningInputError(
                f"record too short: {n} samples ({n / fs:.4g} s) but the excitation needs "
                f"{need} (start {start} + {excitation.n_periods} periods of {p} samples); "
                f"the record holds {have:.2f} periods"
            )
        lo = start + int(excitation.drop_periods) * p
        hi = start + int(excitation.n_periods) * p
        kwargs = dict(
            fs=fs, window="boxcar", nperseg=p, noverlap=0, detrend=False, scaling="spectrum"
        )
        n_avg = used
        method = "periodic"
    elif isinstance(excitation, WelchExcitation):
        p = int(excitation.segment_samples)
        if fs / p > 0.5 * f_lo:
            raise TuningInputError(
                f"segment too short for the lowest frequency: {p} samples resolve "
                f"{fs / p:.4g} Hz, {f_lo:g} Hz needs >= {math.ceil(2 * fs / f_lo)} samples"
            )
        if not 0 <= excitation.overlap < 1:
            raise TuningInputError(f"overlap must be in [0, 1), got {excitation.overlap}")
        nover = int(round(excitation.overlap * p))
        lo, hi = start, n
        n_avg = 0 if hi - lo < p else 1 + (hi - lo - p) // (p - nover)
        if n_avg < 2:
            raise TuningInputError(
                f"record too short: {hi - lo} samples ({(hi - lo) / fs:.4g} s) after sample "
                f"{start} give {n_avg} Welch segment(s) of {p}; coherence needs >= 2 "
                f"(>= {p + (p - nover)} samples)"
            )
        kwargs = dict(
            fs=fs,
            window=excitation.window,
            nperseg=p,
            noverlap=nover,
            detrend=False,
            scaling="spectrum",
        )
        method = "welch"
    else:
        raise TuningInputError(
            f"excitation must be a PeriodicExcitation or WelchExcitation, "
            f"got {type(excitation).__name__}"
        )
    us = uu[lo:hi]
    ys = yy[lo:hi].T
    if not np.any(us != us[0]):
        raise TuningInputError(
            f"no excitation: input {input_name!r} is constant ({us[0]:g}) over the analysed "
            f"samples {lo}..{hi}; was the chirp injected on {input_name}?"
        )
    f, puu = scipy.signal.welch(us, **kwargs)
    _, puy = scipy.signal.csd(us[None, :], ys, **kwargs)
    _, pyy = scipy.signal.welch(ys, **kwargs)
    band = (f >= f_lo) & (f <= f_hi)
    if method == "periodic":
        level = np.sqrt(np.maximum(puu, 0.0))
        ref = level[band].max() if band.any() else 0.0
        band &= level >= min_input_level * ref
    if not band.any() or not np.any(puu[band] > 0):
        raise TuningInputError(
            f"no excitation: input {input_name!r} has no power between {f_lo:g} and {f_hi:g} Hz"
        )
    f = f[band]
    h = puy[:, band] / puu[band][None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = np.abs(puy[:, band]) ** 2 / (puu[band][None, :] * pyy[:, band])
    coh = np.where(np.isfinite(coh), np.clip(coh, 0.0, 1.0), 0.0)
    frd = control.frd(
        h[:, None, :],
        2 * math.pi * f,
        inputs=[input_name],
        outputs=list(names),
        name=f"frf_{input_name}",
    )
    return FrfEstimate(frd, coh[:, None, :], f, n_avg, method)


def _line_keys(freq_hz: np.ndarray) -> np.ndarray:
    """Frequencies rounded to 1 uHz, to compare the lines of two estimates exactly."""
    return np.round(np.asarray(freq_hz, dtype=float) * 1e6).astype(np.int64)


def _common_lines(grids: Sequence[np.ndarray]) -> np.ndarray:
    """The frequency lines every grid has (ascending); raise if they share fewer than two."""
    common = _line_keys(grids[0])
    for grid in grids[1:]:
        common = np.intersect1d(common, _line_keys(grid))
    if common.size < 2:
        raise TuningInputError(
            "estimates share no frequency lines: use the same period (or segment) length "
            "for every input"
        )
    first = np.asarray(grids[0], dtype=float)
    return first[np.isin(_line_keys(first), common)]


def assemble_frd(
    estimates: Sequence[FrfEstimate] | Mapping[str, FrfEstimate],
    *,
    inputs: Sequence[str] = INPUT_NAMES,
    require_all: bool = True,
    name: str = "frf",
) -> FrfEstimate:
    """Join per-input estimates (one record per excited input) into one multi-input FRD.

    Parameters
    ----------
    estimates : sequence or mapping of FrfEstimate
        One estimate per excited input, with the same outputs.  Chirps of one period length
        put their estimates on the same frequency lines; where their bands differ (an F chirp
        to 200 Hz, a V1a chirp to 950 Hz) the joined FRD keeps the lines every estimate has.
    inputs : sequence of str
        Column order (default ``M, F, V1a, V2a``).
    require_all : bool
        Raise if an input has no estimate (otherwise its column is NaN).

    Returns
    -------
    FrfEstimate
        ``frd`` (n_out x len(inputs)) and coherence (n_out, n_in, n_freq).
    """
    ests = list(estimates.values()) if isinstance(estimates, Mapping) else list(estimates)
    if not ests:
        raise TuningInputError("assemble_frd needs at least one estimate")
    by_input: dict[str, tuple[FrfEstimate, int]] = {}
    for e in ests:
        for j, name_i in enumerate(e.input_names):
            if name_i in by_input:
                raise TuningInputError(f"two estimates for input {name_i!r}")
            by_input[name_i] = (e, j)
    missing = [i for i in inputs if i not in by_input]
    if missing and require_all:
        raise TuningInputError(
            f"the full {len(OUTPUT_NAMES)}x{len(inputs)} response needs one identification per "
            f"input ({', '.join(inputs)}); missing: {', '.join(missing)}"
        )
    outs = ests[0].output_names
    for e in ests[1:]:
        if e.output_names != outs:
            raise TuningInputError(f"estimates have different outputs: {outs} vs {e.output_names}")
    f = _common_lines([e.freq_hz for e in ests])
    data = np.full((len(outs), len(inputs), f.size), np.nan + 0j)
    coh = np.full((len(outs), len(inputs), f.size), np.nan)
    for j, name_i in enumerate(inputs):
        if name_i in by_input:
            e, k = by_input[name_i]
            keep = np.isin(_line_keys(e.freq_hz), _line_keys(f))
            data[:, j] = np.asarray(e.frd.frdata)[:, k][:, keep]
            coh[:, j] = e.coherence[:, k][:, keep]
    frd = control.frd(data, 2 * math.pi * f, inputs=list(inputs), outputs=list(outs), name=name)
    n_avg = min(e.n_averages for e in ests)
    methods = {e.method for e in ests}
    return FrfEstimate(frd, coh, f.copy(), n_avg, methods.pop() if len(methods) == 1 else "mixed")


def save_frf_set(path: Any, estimates: Mapping[float, Any]) -> None:
    """Save FRF data per deflection (FrfEstimate or FrequencyResponseData) to one ``.npz``."""
    arrays: dict[str, Any] = {"deflections": np.array([float(k) for k in estimates])}
    for j, (deg, est) in enumerate(estimates.items()):
        frd = est.frd if isinstance(est, FrfEstimate) else est
        if not isinstance(frd, control.FrequencyResponseData):
            raise TuningInputError(
                f"FRF data at {deg} deg must be FrfEstimate or "
                f"FrequencyResponseData, got {type(est).__name__}"
            )
        data = np.asarray(frd.frdata)
        arrays[f"d{j}_freq_hz"] = np.asarray(frd.omega) / (2 * math.pi)
        arrays[f"d{j}_data"] = data
        arrays[f"d{j}_coherence"] = (
            est.coherence if isinstance(est, FrfEstimate) else np.full(data.shape, np.nan)
        )
        arrays[f"d{j}_inputs"] = np.array(list(frd.input_labels))
        arrays[f"d{j}_outputs"] = np.array(list(frd.output_labels))
        arrays[f"d{j}_n_averages"] = np.array(est.n_averages if isinstance(est, FrfEstimate) else 0)
    np.savez_compressed(path, **arrays)


def load_frf_set(path: Any) -> dict[float, FrfEstimate]:
    """Load what :func:`save_frf_set` wrote: deflection (deg) -> FrfEstimate."""
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise TuningInputError(f"cannot read FRF file {path}: {exc}") from exc
    if "deflections" not in z:
        raise TuningInputError(f"{path} is not an FRF set (no 'deflections' array)")
    out = {}
    for j, deg in enumerate(z["deflections"]):
        f = z[f"d{j}_freq_hz"]
        frd = control.frd(
            z[f"d{j}_data"],
            2 * math.pi * f,
            inputs=[str(v) for v in z[f"d{j}_inputs"]],
            outputs=[str(v) for v in z[f"d{j}_outputs"]],
        )
        out[float(deg)] = FrfEstimate(
            frd, z[f"d{j}_coherence"], f, int(z[f"d{j}_n_averages"]), "loaded"
        )
    return out
