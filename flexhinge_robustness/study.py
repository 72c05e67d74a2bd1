"""The Monte Carlo robustness study of the damper settings (compute only; no rclpy, no plotting).

Method:

* **Settings.** Per law, the tuner's optimum on the nominal calibration
  (:func:`flexhinge_tuning.tune`), or normalised settings given by the caller, turned into
  absolute settings per deflection with the *nominal* ``gm`` and ``omega_par``: the damper does
  not know the perturbation, as a rig tuned on a model does not know the structure's error.
  A rolled-off law (``rfc_lp``) is tuned as it is used: at each deflection on its own, its
  corner searched (:func:`flexhinge_tuning.rolloff.tune_rolloff`); its absolute corner
  ``omega_lp`` is held fixed like ``omega_c``.
* **Samples.** Perturbed calibrations (:mod:`.perturb`), drawn on the client from one seed.
* **Figures per sample, law and deflection.** :func:`flexhinge_tuning.evaluate` on the perturbed
  plant with the absolute settings held fixed: the tuner's own closed loop (both dampers, the law
  of :mod:`flexhinge_control.resonant`), stability from the closed-loop poles, the H2 and peak
  reductions of F -> z1 and ``1/Ms``, exactly as the tuner computes them.  ``evaluate`` takes
  normalised parameters; it is given ``gm = 1`` and ``K`` itself, and the frequency ratios with
  respect to the perturbed ``omega_par`` that keep ``omega_c`` (and ``omega_lp``) at their
  nominal values.
* **Distribution.** Chunks of samples are mapped over a ``dask.distributed`` client
  (:mod:`.cluster`) and gathered in order; every number depends only on the seed, never on the
  number of workers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.stats

from flexhinge_control.resonant import DEFAULT_LP_RATIO, LAWS, ROLLED_OFF_LAWS
from flexhinge_plant.calibration import Calibration, load_calibration
from flexhinge_plant.modal_model import DeflectionModel
from flexhinge_robustness.perturb import PlantSamples, draw_samples, perturbed_calibration
from flexhinge_robustness.uncertainty import Uncertainty, load_uncertainty
from flexhinge_tuning import ModelSource, evaluate, tune
from flexhinge_tuning.rolloff import tune_rolloff
from flexhinge_tuning.thesis import DEFLECTIONS_DEG

__all__ = [
    "DAMPING_LAWS",
    "DamperSetting",
    "LawSettings",
    "RobustnessResult",
    "evaluate_samples",
    "robustness_response",
    "tuned_settings",
]

DAMPING_LAWS: tuple[str, ...] = tuple(law for law in LAWS if law != "off")
"""The laws a study covers by default: every law of :mod:`flexhinge_control.resonant` but off."""

SAMPLES_PER_TASK = 8
"""Most samples one task evaluates (seconds of work: scheduling stays negligible)."""

TASKS_PER_WORKER = 4
"""Fewest tasks per worker thread a study is split into (so that no worker idles at the end)."""


@dataclass(frozen=True)
class DamperSetting:
    """The absolute setting of a law at one deflection and the nominal plant it was set on.

    Attributes
    ----------
    deflection_deg : float
        Deflection.
    gain, zeta_c, omega_c_hz : float
        Absolute law parameters (V/V, -, Hz).
    freq_ratio : float
        ``omega_c / omega_par`` on the nominal plant.
    omega_par_hz, gm : float
        Nominal parasitic frequency and gain margin the setting was normalised with.
    nominal_stable : bool
        Closed loop on the nominal plant stable.
    nominal_peak_reduction_db, nominal_h2_reduction, nominal_inv_ms : float
        The tuner's figures on the nominal plant.
    lp_ratio, omega_lp_hz : float or None
        Roll-off corner of a rolled-off law, ``omega_lp / omega_par`` on the nominal plant and
        absolute (Hz); None for the others.
    """

    deflection_deg: float
    gain: float
    zeta_c: float
    omega_c_hz: float
    freq_ratio: float
    omega_par_hz: float
    gm: float
    nominal_stable: bool
    nominal_peak_reduction_db: float
    nominal_h2_reduction: float
    nominal_inv_ms: float
    lp_ratio: float | None = None
    omega_lp_hz: float | None = None


@dataclass(frozen=True)
class LawSettings:
    """The settings of one law: its normalised optimum and the absolute setting per deflection.

    ``normalised`` is None when the law was tuned at each deflection on its own (a rolled-off
    law); its per-deflection points are then in ``per_deflection``.
    """

    law: str
    normalised: tuple[float, float, float] | None
    per_deflection: tuple[DamperSetting, ...]
    source: str

    def at(self, deflection_deg: float) -> DamperSetting:
        """The setting at a deflection."""
        for s in self.per_deflection:
            if abs(s.deflection_deg - deflection_deg) < 1e-9:
                return s
        raise KeyError(f"no setting at {deflection_deg:g} deg")


def _setting(e, ms_loop: str) -> DamperSetting:
    """The absolute setting of an evaluated point, with the tuner's nominal figures."""
    omega_lp_hz = None if e.lp_ratio is None else e.lp_ratio * e.omega_par_hz
    return DamperSetting(
        e.deflection_deg,
        e.gain,
        e.zeta,
        e.omega_c_hz,
        e.freq_ratio,
        e.omega_par_hz,
        e.gm,
        bool(e.stable),
        e.peak_reduction_db,
        e.h2_reduction,
        e.inv_ms[ms_loop],
        e.lp_ratio,
        omega_lp_hz,
    )


def _law_settings(source: ModelSource, law, normalised, deflections, ms_loop, ms_min, origin):
    evaluations = [
        evaluate(source, law, normalised, deg, ms_loop=ms_loop, ms_min=ms_min)
        for deg in deflections
    ]
    return LawSettings(
        law,
        tuple(float(v) for v in normalised),
        tuple(_setting(e, ms_loop) for e in evaluations),
        origin,
    )


def _rolled_off_settings(source: ModelSource, law, deflections, grid, ms_loop, ms_min, origin):
    """Per deflection, the corner search's optimum (a rolled-off law is tuned as it is used)."""
    settings = []
    for deg in deflections:
        tuning = tune_rolloff(source, deg, grid=grid, ms_loop=ms_loop, ms_min=ms_min)
        e = evaluate(
            source, law, tuning.optimum, deg, ms_loop=ms_loop, ms_min=ms_min,
            lp_ratio=tuning.lp_ratio,
        )  # fmt: skip
        settings.append(_setting(e, ms_loop))
    return LawSettings(law, None, tuple(settings), origin)


def tuned_settings(
    calibration: Calibration,
    law: str,
    deflections: Sequence[float] = DEFLECTIONS_DEG,
    *,
    grid: int = 21,
    normalised: Sequence[float] | None = None,
    ms_loop: str = "a",
    ms_min: float = 0.3,
) -> LawSettings:
    """The settings of one law on the nominal calibration.

    Parameters
    ----------
    calibration : Calibration
        The nominal calibration.
    law : str
        A law of :data:`DAMPING_LAWS`.
    deflections : sequence of float
        Deflections (deg).
    grid : int
        Points per axis of the tuner's grid search (used when ``normalised`` is not given).
    normalised : sequence of 3 float, optional
        ``(K/gm, zeta_c, omega_c/omega_par)`` to use instead of tuning (a rolled-off law then
        keeps :data:`~flexhinge_control.resonant.DEFAULT_LP_RATIO`).
    ms_loop, ms_min : str, float
        The tuner's sensitivity constraint.

    Returns
    -------
    LawSettings
        Normalised optimum and the absolute settings with the tuner's nominal figures.
    """
    source = ModelSource(DeflectionModel(calibration))
    if normalised is None and law in ROLLED_OFF_LAWS:
        origin = (
            f"tuned per deflection on '{calibration.meta.name}' ({grid}^3 grid, "
            "roll-off corner searched)"
        )
        return _rolled_off_settings(source, law, deflections, grid, ms_loop, ms_min, origin)
    if normalised is None:
        result = tune(source, law, deflections, grid, ms_loop=ms_loop, ms_min=ms_min)
        normalised, origin = result.optimum, f"tuned on '{calibration.meta.name}' ({grid}^3 grid)"
    else:
        origin = "given" if law not in ROLLED_OFF_LAWS else f"given, lp_ratio {DEFAULT_LP_RATIO:g}"
    return _law_settings(source, law, normalised, deflections, ms_loop, ms_min, origin)


def evaluate_samples(
    calibration: Calibration,
    samples: PlantSamples,
    settings: Sequence[LawSettings],
    *,
    ms_loop: str = "a",
    ms_min: float = 0.3,
) -> dict[str, np.ndarray]:
    """Evaluate every law's settings on every sample (the work of one task).

    Parameters
    ----------
    calibration : Calibration
        The nominal calibration.
    samples : PlantSamples
        The perturbations to evaluate.
    settings : sequence of LawSettings
        One per law, all with the same deflections.
    ms_loop, ms_min : str, float
        Which loop's ``1/Ms`` is recorded (and the tuner's bound, for completeness).

    Returns
    -------
    dict of numpy.ndarray
        ``stable``, ``max_pole_real``, ``peak_reduction_db``, ``h2_reduction``, ``inv_ms``:
        (n_laws, n, n_deflections); ``peak_open_db``, ``h2_open``, ``omega_par_hz``:
        (n, n_deflections).  Reductions are NaN where the closed loop is unstable.
    """
    n, n_laws = len(samples), len(settings)
    degs = [s.deflection_deg for s in settings[0].per_deflection]
    shape = (n_laws, n, len(degs))
    out = {name: np.full(shape, math.nan) for name in _LAW_ARRAYS}
    out["stable"] = np.zeros(shape, dtype=bool)
    for name in _PLANT_ARRAYS:
        out[name] = np.full((n, len(degs)), math.nan)
    for i in range(n):
        model = DeflectionModel(perturbed_calibration(calibration, samples, i))
        source = ModelSource(model, gm=1.0)
        for j, deg in enumerate(degs):
            omega_par = model.parasitic_frequency_hz(deg)
            out["omega_par_hz"][i, j] = omega_par
            for k, law_settings in enumerate(settings):
                s = law_settings.at(deg)
                ratio = s.freq_ratio * (s.omega_par_hz / omega_par)
                lp = None if s.omega_lp_hz is None else s.omega_lp_hz / omega_par
                e = evaluate(
                    source, law_settings.law, (s.gain, s.zeta_c, ratio), deg,
                    ms_loop=ms_loop, ms_min=ms_min, lp_ratio=lp,
                )  # fmt: skip
                out["peak_open_db"][i, j] = e.peak_open_db
                out["h2_open"][i, j] = e.h2_open
                out["stable"][k, i, j] = bool(e.stable)
                out["max_pole_real"][k, i, j] = e.max_pole_real
                out["inv_ms"][k, i, j] = e.inv_ms[ms_loop]
                if e.stable:
                    out["peak_reduction_db"][k, i, j] = e.peak_reduction_db
                    out["h2_reduction"][k, i, j] = e.h2_reduction
    return out


_LAW_ARRAYS = ("max_pole_real", "peak_reduction_db", "h2_reduction", "inv_ms")
_PLANT_ARRAYS = ("peak_open_db", "h2_open", "omega_par_hz")


@dataclass
class RobustnessResult:
    """The outcome of :func:`robustness_response`.

    Arrays of the laws are (n_laws, n_samples, n_deflections), in the order of :attr:`laws`
    and :attr:`deflections_deg`; the plant's own arrays are (n_samples, n_deflections).

    Attributes
    ----------
    calibration : str
        Name of the nominal calibration.
    uncertainty : Uncertainty
        The distributions sampled.
    laws : tuple of str
        Laws studied.
    deflections_deg : tuple of float
        Deflections evaluated.
    seed : int
        Seed of the draws.
    settings : tuple of LawSettings
        Per law, the settings held fixed over the samples.
    samples : PlantSamples
        The drawn perturbations.
    stable : numpy.ndarray
        Closed loop stable (all closed-loop poles in the open left half plane).
    max_pole_real : numpy.ndarray
        Largest real part of the closed-loop poles (rad/s).
    peak_reduction_db, h2_reduction : numpy.ndarray
        F -> z1 peak reduction (dB) and H2 reduction (fraction); NaN where unstable.
    inv_ms : numpy.ndarray
        ``1/Ms`` on :attr:`ms_loop`.
    peak_open_db, h2_open, omega_par_hz : numpy.ndarray
        The perturbed plant's open-loop F -> z1 peak, H2 norm and parasitic frequency.
    ms_loop : str
        Loop of ``inv_ms``.
    n_workers : int
        Workers of the cluster that ran the study (information only).
    elapsed_s : float
        Wall time of the sample evaluation (settings excluded).
    """

    calibration: str
    uncertainty: Uncertainty
    laws: tuple[str, ...]
    deflections_deg: tuple[float, ...]
    seed: int
    settings: tuple[LawSettings, ...]
    samples: PlantSamples
    stable: np.ndarray
    max_pole_real: np.ndarray
    peak_reduction_db: np.ndarray
    h2_reduction: np.ndarray
    inv_ms: np.ndarray
    peak_open_db: np.ndarray
    h2_open: np.ndarray
    omega_par_hz: np.ndarray
    ms_loop: str = "a"
    n_workers: int = 0
    elapsed_s: float = math.nan
    scheduler: str = field(default="", repr=False)

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return len(self.samples)

    def law_index(self, law: str) -> int:
        """Index of a law in the arrays."""
        return self.laws.index(law)

    def stable_everywhere(self, law: str) -> np.ndarray:
        """(n_samples,) closed loop stable at every deflection."""
        return self.stable[self.law_index(law)].all(axis=1)

    def probability_stable(self, law: str, confidence: float = 0.95) -> tuple[float, float, float]:
        """Probability that the closed loop is stable at every deflection, with the Wilson
        score interval (``scipy.stats.binomtest``).

        Returns
        -------
        p, lo, hi : float
            Estimate and interval.
        """
        ok = self.stable_everywhere(law)
        ci = scipy.stats.binomtest(int(ok.sum()), ok.size).proportion_ci(confidence, "wilson")
        return float(ok.mean()), float(ci.low), float(ci.high)

    def quantiles(self, law: str, what: str, q: Sequence[float] = (0.05, 0.5, 0.95)) -> list:
        """Quantiles of ``'peak_reduction_db'`` or ``'h2_reduction'`` over the stable samples
        (all deflections pooled); NaN if none is stable."""
        values = getattr(self, what)[self.law_index(law)]
        values = values[np.isfinite(values)]
        if not values.size:
            return [math.nan for _ in q]
        return [float(v) for v in np.quantile(values, q)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (NaN as None)."""

        def arr(a: np.ndarray) -> list:
            return np.where(np.isfinite(a), a, None).tolist() if a.dtype.kind == "f" else a.tolist()

        laws = {}
        for law in self.laws:
            k = self.law_index(law)
            p, lo, hi = self.probability_stable(law)
            laws[law] = {
                "settings": _settings_dict(self.settings[k]),
                "probability_stable": p,
                "probability_stable_ci95": [lo, hi],
                "probability_stable_per_deflection": self.stable[k].mean(axis=0).tolist(),
                "peak_reduction_db_quantiles_5_50_95": self.quantiles(law, "peak_reduction_db"),
                "h2_reduction_quantiles_5_50_95": self.quantiles(law, "h2_reduction"),
                "stable": self.stable[k].tolist(),
                "max_pole_real": arr(self.max_pole_real[k]),
                "peak_reduction_db": arr(self.peak_reduction_db[k]),
                "h2_reduction": arr(self.h2_reduction[k]),
                "inv_ms": arr(self.inv_ms[k]),
            }
        return {
            "calibration": self.calibration,
            "uncertainty_file": self.uncertainty.file,
            "uncertainty": self.uncertainty.to_dict(),
            "seed": self.seed,
            "n_samples": self.n_samples,
            "deflections_deg": list(self.deflections_deg),
            "ms_loop": self.ms_loop,
            "laws": laws,
            "plant": {
                "peak_open_db": arr(self.peak_open_db),
                "h2_open": arr(self.h2_open),
                "omega_par_hz": arr(self.omega_par_hz),
            },
            "samples": self.samples.to_dict(),
            "n_workers": self.n_workers,
            "scheduler": self.scheduler,
            "elapsed_s": self.elapsed_s,
        }


def _settings_dict(settings: LawSettings) -> dict[str, Any]:
    return {
        "normalised": None if settings.normalised is None else list(settings.normalised),
        "source": settings.source,
        "per_deflection": [s.__dict__ for s in settings.per_deflection],
    }


def robustness_response(
    client: Any,
    calibration: str | Calibration = "model",
    laws: Sequence[str] | None = None,
    n_samples: int = 1000,
    uncertainty: str | Uncertainty | None = None,
    *,
    seed: int = 0,
    deflections: Sequence[float] = DEFLECTIONS_DEG,
    grid: int = 21,
    settings: Mapping[str, Sequence[float]] | None = None,
    ms_loop: str = "a",
    ms_min: float = 0.3,
    samples_per_task: int | None = None,
) -> RobustnessResult:
    """Run the Monte Carlo study on a ``dask.distributed`` client.

    Parameters
    ----------
    client : distributed.Client
        Where the work runs (see :func:`flexhinge_robustness.cluster.study_client`).
    calibration : str or Calibration
        Nominal calibration: ``'model'``, ``'rig'``, a ``.toml`` file or a loaded one.
    laws : sequence of str, optional
        Laws to study (default :data:`DAMPING_LAWS`).
    n_samples : int
        Number of perturbed plants.
    uncertainty : str, pathlib.Path or Uncertainty, optional
        The distributions (default: the shipped ``uncertainty.toml``).
    seed : int
        Seed of the draws.
    deflections : sequence of float
        Deflections evaluated (and tuned on).
    grid : int
        Tuner grid points per axis for the settings.
    settings : mapping, optional
        Law -> ``(K/gm, zeta_c, omega_c/omega_par)`` to use instead of tuning.
    ms_loop, ms_min : str, float
        The tuner's sensitivity constraint (``ms_loop`` is also the loop whose ``1/Ms`` is
        recorded).
    samples_per_task : int, optional
        Samples per task (default: at most :data:`SAMPLES_PER_TASK`, and at least
        :data:`TASKS_PER_WORKER` tasks per worker thread).  The numbers do not depend on it.

    Returns
    -------
    RobustnessResult
        Settings, samples and the per-sample figures.
    """
    laws = tuple(DAMPING_LAWS if laws is None else laws)
    unknown = [law for law in laws if law not in DAMPING_LAWS]
    if unknown or not laws:
        raise ValueError(f"laws must be some of {', '.join(DAMPING_LAWS)}, got {list(laws)}")
    if n_samples < 1:
        raise ValueError(f"samples must be >= 1, got {n_samples}")
    cal = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    unc = uncertainty if isinstance(uncertainty, Uncertainty) else load_uncertainty(uncertainty)
    degs = tuple(float(d) for d in deflections)
    given = dict(settings or {})
    setting_futures = [
        client.submit(
            tuned_settings,
            cal,
            law,
            degs,
            grid=grid,
            normalised=given.get(law),
            ms_loop=ms_loop,
            ms_min=ms_min,
            pure=False,
        )  # fmt: skip
        for law in laws
    ]
    samples = draw_samples(unc, len(cal.mode_names), n_samples, seed)
    law_settings = tuple(client.gather(setting_futures))
    t0 = time.perf_counter()
    if samples_per_task is None:
        threads = max(1, sum(client.nthreads().values()))
        samples_per_task = min(
            SAMPLES_PER_TASK, math.ceil(n_samples / (TASKS_PER_WORKER * threads))
        )
    starts = range(0, n_samples, samples_per_task)
    bounds = [(lo, min(lo + samples_per_task, n_samples)) for lo in starts]
    futures = client.map(
        evaluate_samples,
        [cal] * len(bounds),
        [samples.take(lo, hi) for lo, hi in bounds],
        settings=law_settings,
        ms_loop=ms_loop,
        ms_min=ms_min,
        pure=False,
    )
    chunks = client.gather(futures)
    elapsed = time.perf_counter() - t0
    sample_axis = {name: 1 for name in (*_LAW_ARRAYS, "stable")}
    joined = {
        name: np.concatenate([c[name] for c in chunks], axis=sample_axis.get(name, 0))
        for name in chunks[0]
    }
    return RobustnessResult(
        cal.meta.name,
        unc,
        laws,
        degs,
        seed,
        law_settings,
        samples,
        joined["stable"],
        joined["max_pole_real"],
        joined["peak_reduction_db"],
        joined["h2_reduction"],
        joined["inv_ms"],
        joined["peak_open_db"],
        joined["h2_open"],
        joined["omega_par_hz"],
        ms_loop,
        len(client.nthreads()),
        elapsed,
        str(getattr(client, "scheduler", None) and client.scheduler.address),
    )
