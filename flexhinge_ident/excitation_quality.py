"""Measured excitation: how long to let a chirp settle, how many periods to keep, how loud to play.

Pure numpy / scipy (no rclpy).  In *measured* mode the identification does not play a fixed
number of periods; after every complete period of the periodic chirp it asks an
`ExcitationJudge` what to do next:

1. **Settling.**  The response to a periodic input is periodic once the transient has gone.  The
   judge compares the spectrum of each period with the previous one over the claimed band,
   ``d_k = ||Y_k - Y_{k-1}|| / ||Y_k||`` (the worst claimed channel).  A lightly damped mode decays
   by a factor ``r`` per period, so what is left of the transient after period ``k`` is about
   ``d_k r / (1 - r)`` with ``r = d_k / d_{k-1}`` (`remaining_transient`): with 0.5 % damping at
   10 Hz, ``r`` is 0.73 for a 1 s period and the plain change ``d_k`` would understate the rest
   threefold.  The periods up to the first one whose estimated rest is below
   ``settle_tolerance``, or the first whose change is no smaller than the one before (the
   transient is then below the noise and the coherence test takes over), are dropped; after
   ``max_transient_periods`` the judge keeps anyway.
2. **Coherence.**  Over the last ``kept_periods`` periods (segment = one period, rectangular
   window: leakage free in steady state) the H1 coherence between the excitation as played and
   every claimed channel (`COHERENCE_REFERENCE`, named in the verdict) must reach
   ``coherence_min`` on every excited bin of the band (`band_coherence`; bins whose input level
   is below ``min_input_level`` of the largest are not excited and not judged).  H1 coherence from
   one average is 1 whatever the data, and from two it is strongly biased upwards, so the judge
   never decides on fewer than ``kept_periods`` >= 3 averages.
3. **More periods, then more amplitude.**  If the coherence is short, the window slides on by one
   period (a transient that outlived the settling test leaves it) until the transient budget is
   used; then the amplitude is raised by ``amplitude_step`` up to ``max_amplitude_factor`` times
   the nominal one and settling starts again (the change of amplitude is a new transient).  A
   window of wholly new periods that does no better than the one before it (``STALL_GAIN``)
   means the shortfall is noise, and the amplitude is raised at once.  When
   nothing is left to try, the judge stops and says the target was not met, with the worst bins.

The verdict (`Verdict`) is what the identification writes into the bag's excitation definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Action",
    "ExcitationJudge",
    "QualityTarget",
    "Verdict",
    "band_coherence",
    "excited_bins",
    "period_change",
    "remaining_transient",
]

#: Least rise of the worst coherence from one window to the next disjoint one that counts as
#: progress (below it, more periods at the same amplitude are not tried).
STALL_GAIN = 0.01
#: Bins named in a verdict that misses its target (the lowest coherence first).
WORST_BINS_LISTED = 5
#: What the claimed coherence is between: the excitation as played (``/rig/excitation``) and
#: each claimed output.  An H1 estimate from the applied input (``/rig/applied``: the excitation
#: plus the holders' commands, what `flexhinge_tuning.bag_frd` estimates from) has a coherence
#: within about 1e-3 of it on the rig's partially open loops, on either side.
COHERENCE_REFERENCE = "excitation"


@dataclass(frozen=True)
class QualityTarget:
    """What a measured excitation must achieve and what it may spend.

    Parameters
    ----------
    coherence_min : float
        Least H1 coherence on every excited bin of the band, every claimed channel.
    band_hz : tuple of float
        The claimed band ``(f_lo, f_hi)``.
    channels : tuple of str
        Names of the claimed outputs (for the verdict).
    kept_periods : int
        Periods averaged for the estimate (>= 3: see the module docstring).
    settle_tolerance : float
        Largest estimated rest of the transient, relative to the response, to call a period
        settled.
    max_transient_periods : int
        Periods that may be dropped at one amplitude (settling plus sliding the window).
    max_amplitude_factor : float
        Largest amplitude, as a multiple of the nominal one (1 = never raise).
    amplitude_step : float
        Factor by which the amplitude is raised.
    min_input_level : float
        Bins whose input amplitude is below this fraction of the band's largest are not excited.
    """

    coherence_min: float = 0.95
    band_hz: tuple[float, float] = (10.0, 200.0)
    channels: tuple[str, ...] = ("z1",)
    kept_periods: int = 4
    settle_tolerance: float = 0.02
    max_transient_periods: int = 20
    max_amplitude_factor: float = 1.0
    amplitude_step: float = 2.0
    min_input_level: float = 1e-2

    def __post_init__(self) -> None:
        """Validate (ValueError naming the field)."""
        if not 0.0 < self.coherence_min < 1.0:
            raise ValueError(f"coherence_min must be in (0, 1), got {self.coherence_min!r}")
        lo, hi = self.band_hz
        if not 0.0 < lo < hi:
            raise ValueError(f"band_hz must satisfy 0 < f_lo < f_hi, got {self.band_hz!r}")
        if not self.channels:
            raise ValueError("channels must name at least one claimed output")
        if self.kept_periods < 3:
            raise ValueError(
                f"kept_periods must be >= 3 (coherence from fewer averages is biased towards 1), "
                f"got {self.kept_periods}"
            )
        if not self.settle_tolerance > 0.0:
            raise ValueError(f"settle_tolerance must be > 0, got {self.settle_tolerance!r}")
        if self.max_transient_periods < 1:
            raise ValueError(
                f"max_transient_periods must be >= 1, got {self.max_transient_periods}"
            )
        if not self.max_amplitude_factor >= 1.0:
            raise ValueError(
                f"max_amplitude_factor must be >= 1, got {self.max_amplitude_factor!r}"
            )
        if not self.amplitude_step > 1.0:
            raise ValueError(f"amplitude_step must be > 1, got {self.amplitude_step!r}")


def excited_bins(
    u_period: np.ndarray, sample_rate_hz: float, band_hz: tuple[float, float], min_level: float
) -> np.ndarray:
    """Boolean mask over the ``rfft`` bins of one period: inside the band and excited.

    Parameters
    ----------
    u_period : numpy.ndarray
        (P,) one period of the input.
    sample_rate_hz : float
        Sample rate.
    band_hz : tuple of float
        ``(f_lo, f_hi)``.
    min_level : float
        Fraction of the largest in-band input amplitude below which a bin is not excited.

    Returns
    -------
    numpy.ndarray
        (P // 2 + 1,) bool.
    """
    u = np.asarray(u_period, dtype=float)
    f = np.fft.rfftfreq(u.size, 1.0 / sample_rate_hz)
    level = np.abs(np.fft.rfft(u))
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    if not band.any():
        return band
    return band & (level >= min_level * level[band].max())


def period_change(previous: np.ndarray, current: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """Relative change of the response from one period to the next, per channel.

    Parameters
    ----------
    previous, current : numpy.ndarray
        (P, n_channels) two consecutive periods of the response.
    bins : numpy.ndarray
        (P // 2 + 1,) bool: the bins compared (`excited_bins`).

    Returns
    -------
    numpy.ndarray
        (n_channels,) ``||Y_k - Y_{k-1}|| / ||Y_k||`` over ``bins`` (inf where the response is 0).
    """
    y_prev = np.fft.rfft(np.asarray(previous, dtype=float), axis=0)[bins]
    y_cur = np.fft.rfft(np.asarray(current, dtype=float), axis=0)[bins]
    size = np.linalg.norm(y_cur, axis=0)
    diff = np.linalg.norm(y_cur - y_prev, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(size > 0, diff / size, np.inf)


def remaining_transient(changes: list[float]) -> float:
    """What is left of a geometrically decaying transient, from the last period-to-period changes.

    Parameters
    ----------
    changes : list of float
        ``d_1, d_2, ...`` (`period_change`, worst channel) in order.

    Returns
    -------
    float
        ``d_k r / (1 - r)`` with ``r = d_k / d_{k-1}`` (the sum of the changes still to come if
        the decay goes on at that rate), or ``d_k`` itself when the changes no longer fall
        (``r >= 1``: at the noise floor, where the coherence test takes over), or inf with
        fewer than two changes.
    """
    if len(changes) < 2:
        return math.inf
    d_prev, d = changes[-2], changes[-1]
    if not (math.isfinite(d) and math.isfinite(d_prev)) or d_prev <= 0:
        return math.inf
    r = d / d_prev
    return d * r / (1.0 - r) if r < 1.0 else d


def band_coherence(
    u_periods: np.ndarray,
    y_periods: np.ndarray,
    period_samples: int,
    sample_rate_hz: float,
    band_hz: tuple[float, float],
    min_input_level: float = 1e-2,
) -> tuple[np.ndarray, np.ndarray]:
    """H1 coherence over whole periods, on the excited bins of a band.

    ``scipy.signal.coherence`` with segment = period, rectangular window, no overlap and no
    detrending: the estimator `flexhinge_tuning.frf` uses on the bag.

    Parameters
    ----------
    u_periods : numpy.ndarray
        (n_periods * P,) the input over the averaged periods.
    y_periods : numpy.ndarray
        (n_periods * P, n_channels) the response over the same periods.
    period_samples : int
        P.
    sample_rate_hz : float
        Sample rate.
    band_hz : tuple of float
        ``(f_lo, f_hi)``.
    min_input_level : float
        See `excited_bins`.

    Returns
    -------
    freq_hz : numpy.ndarray
        (n_bins,) the judged bins.
    coherence : numpy.ndarray
        (n_channels, n_bins).
    """
    u = np.asarray(u_periods, dtype=float)
    y = np.asarray(y_periods, dtype=float).reshape(u.size, -1)
    if u.size < 2 * period_samples:
        raise ValueError(f"coherence needs >= 2 periods of {period_samples} samples, got {u.size}")
    import scipy.signal  # lazily: 0.9 s of the recorder's and ident node's start-up

    f, coh = scipy.signal.coherence(
        u[None, :],
        y.T,
        fs=sample_rate_hz,
        window="boxcar",
        nperseg=period_samples,
        noverlap=0,
        detrend=False,
    )
    mask = excited_bins(u[:period_samples], sample_rate_hz, band_hz, min_input_level)
    coh = np.where(np.isfinite(coh), np.clip(coh, 0.0, 1.0), 0.0)
    return f[mask], coh[:, mask]


@dataclass
class Verdict:
    """What a measured excitation claims and whether it achieved it (JSON-able via `as_dict`)."""

    target: QualityTarget
    met: bool = False
    amplitude_factor: float = 1.0
    dropped_periods: int = 0
    kept_periods: int = 0
    settled: bool = False
    coherence_min_by_channel: dict[str, float] = field(default_factory=dict)
    worst_bins: list[dict[str, float | str]] = field(default_factory=list)
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        """The ``quality`` entry of an excitation definition."""
        t = self.target
        return {
            "claimed": {
                "channels": list(t.channels),
                "band_hz": list(t.band_hz),
                "coherence_min": t.coherence_min,
                "reference": COHERENCE_REFERENCE,
            },
            "coherence_met": self.met,
            "coherence_min_by_channel": self.coherence_min_by_channel,
            "worst_bins": self.worst_bins,
            "settled": self.settled,
            "dropped_periods": self.dropped_periods,
            "kept_periods": self.kept_periods,
            "amplitude_factor": self.amplitude_factor,
            "max_amplitude_factor": t.max_amplitude_factor,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class Action:
    """What to do after a period: ``"continue"`` (play another period at ``amplitude_factor``;
    after a raise it differs from the last) or ``"stop"`` (the verdict is final)."""

    kind: str
    amplitude_factor: float


class ExcitationJudge:
    """Decides, period by period, between settling, keeping, raising the amplitude and stopping.

    Parameters
    ----------
    target : QualityTarget
        Claims and budget.
    period_samples : int
        Samples per period.
    sample_rate_hz : float
        Sample rate.

    Notes
    -----
    `on_period` is called with each complete period of the input (as played) and of the claimed
    responses; the periods since the last change of amplitude are kept, so ``dropped_periods``
    and ``kept_periods`` of the verdict count periods at the final amplitude.
    """

    def __init__(self, target: QualityTarget, period_samples: int, sample_rate_hz: float) -> None:
        self.target = target
        self.period_samples = int(period_samples)
        self.fs = float(sample_rate_hz)
        self.verdict = Verdict(target)
        self._u: list[np.ndarray] = []
        self._y: list[np.ndarray] = []
        self._changes: list[float] = []
        self._worst: list[float] = []  # least coherence of each judged window
        self._settled_at: int | None = None

    @property
    def amplitude_factor(self) -> float:
        """The amplitude now played, as a multiple of the nominal one."""
        return self.verdict.amplitude_factor

    def on_period(self, u_period: np.ndarray, y_period: np.ndarray) -> Action:
        """Judge one more period.

        Parameters
        ----------
        u_period : numpy.ndarray
            (P,) the input of the period.
        y_period : numpy.ndarray
            (P, n_channels) the claimed responses over the period.

        Returns
        -------
        Action
            The next step.
        """
        t = self.target
        self._u.append(np.asarray(u_period, dtype=float))
        self._y.append(np.asarray(y_period, dtype=float).reshape(self.period_samples, -1))
        n = len(self._u)
        if self._settled_at is None and n >= 2:
            bins = excited_bins(self._u[-1], self.fs, t.band_hz, t.min_input_level)
            change = period_change(self._y[-2], self._y[-1], bins)
            self._changes.append(float(np.max(change)))
            rest = remaining_transient(self._changes)
            at_floor = len(self._changes) >= 2 and self._changes[-1] >= self._changes[-2]
            if rest <= t.settle_tolerance or at_floor:
                self._settled_at = n  # periods 0 .. n-1 are the transient
                self.verdict.settled = True
        first = self._settled_at if self._settled_at is not None else n
        budget_left = n < t.max_transient_periods + t.kept_periods
        if self._settled_at is None and n >= t.max_transient_periods:
            self._settled_at = first = n  # keep from here whatever the settling test says
        if n - first < t.kept_periods:
            return Action("continue", self.amplitude_factor)
        start = n - t.kept_periods
        freq, coh = band_coherence(
            np.concatenate(self._u[start:]),
            np.concatenate(self._y[start:]),
            self.period_samples,
            self.fs,
            t.band_hz,
            t.min_input_level,
        )
        self._record(freq, coh, start)
        self._worst.append(float(coh.min()) if coh.size else 0.0)
        if self.verdict.met:
            self.verdict.reason = "coherence target met"
            return Action("stop", self.amplitude_factor)
        if budget_left and not self._stalled():
            return Action("continue", self.amplitude_factor)  # slide the window by one period
        if self.amplitude_factor < t.max_amplitude_factor:
            self._raise()
            return Action("continue", self.amplitude_factor)
        self.verdict.reason = (
            f"coherence below {t.coherence_min:g} after {n} periods at "
            f"{self.amplitude_factor:g} x the nominal amplitude (the maximum)"
        )
        return Action("stop", self.amplitude_factor)

    def _record(self, freq: np.ndarray, coh: np.ndarray, start: int) -> None:
        t, v = self.target, self.verdict
        v.dropped_periods = start
        v.kept_periods = t.kept_periods
        v.coherence_min_by_channel = {
            name: float(coh[i].min()) if coh.shape[1] else math.nan
            for i, name in enumerate(t.channels)
        }
        v.met = bool(coh.size) and bool(np.all(coh >= t.coherence_min))
        rows, cols = np.nonzero(coh < t.coherence_min)
        bad = [(float(coh[i, j]), i, j) for i, j in zip(rows, cols, strict=True)]
        v.worst_bins = [
            {"channel": t.channels[i], "freq_hz": float(freq[j]), "coherence": c}
            for c, i, j in sorted(bad)[:WORST_BINS_LISTED]
        ]

    def _stalled(self) -> bool:
        """Whether a window of wholly new periods did no better than the one before it: what is
        short is then noise, which more periods at this amplitude do not remove."""
        k = self.target.kept_periods
        return len(self._worst) > k and self._worst[-1] <= self._worst[-1 - k] + STALL_GAIN

    def _raise(self) -> None:
        t, v = self.target, self.verdict
        v.amplitude_factor = min(t.max_amplitude_factor, v.amplitude_factor * t.amplitude_step)
        v.settled = False
        self._u.clear()
        self._y.clear()
        self._changes.clear()
        self._worst.clear()
        self._settled_at = None
