"""The identification run as a state machine over plant samples (pure Python, no rclpy).

For each deflection in turn: move the nominal holder's setpoint, wait until the stage has settled
(``settle_s`` of rig time, and ``|theta - setpoint| <= settle_tolerance_deg`` unless that is 0;
after ``settle_timeout_s`` the chirp starts anyway and the segment is marked not settled), then
play the periodic chirp: its fixed ``n_periods`` (``drop_periods`` of them the transient), or, in
*measured* mode (a `QualityTarget` given), period after period until an
`flexhinge_ident.excitation_quality.ExcitationJudge` finds the response settled and the
coherence of the claimed channels met, raising the amplitude when more periods do not help.
`IdentSequence.on_sample` is called once per plant sample ``k``
and says what to answer: the excitation value for step ``k``, and whether the setpoint must move
first (the node applies it before answering ``k``, so in lockstep the move lands between samples
``k`` and ``k + 1`` and the run is repeatable).  Time is counted in plant steps, never wall time.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from flexhinge_ident.chirp import ChirpSpec
from flexhinge_ident.excitation_quality import ExcitationJudge, QualityTarget
from flexhinge_plant.calibration import OUTPUT_NAMES

__all__ = ["Decision", "IdentSequence", "Segment"]


@dataclass
class Segment:
    """One deflection of the run.

    ``start_step``, ``n_periods``, ``drop_periods`` and ``amplitude`` describe the chirp as it
    was played last: after a raise of the amplitude (measured mode) the excitation restarts at
    the new amplitude, and what was played before is listed in ``earlier``.
    """

    index: int
    deflection_deg: float
    move_step: int
    start_step: int | None = None
    end_step: int | None = None  # exclusive: first step after the chirp
    settled: bool = False
    settle_time_s: float = math.nan
    settle_error_deg: float = math.nan
    amplitude: float = math.nan
    n_periods: int = 0
    drop_periods: int = 0
    earlier: list[dict[str, Any]] = field(default_factory=list)
    quality: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (NaN -> None)."""
        return {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in asdict(self).items()
        }


@dataclass(frozen=True)
class Decision:
    """What to answer a sample with."""

    excitation: float
    move_to_deg: float | None = None
    started: Segment | None = None
    completed: Segment | None = None
    finished: bool = False

    @property
    def defined(self) -> Segment | None:
        """The segment whose excitation definition just became final: a fixed chirp's when it
        starts, a measured one's when the judge has stopped it."""
        if self.started is not None and self.started.n_periods:
            return self.started
        if self.completed is not None and self.completed.quality is not None:
            return self.completed
        return None


class IdentSequence:
    """Sequencer of one identification run.

    Parameters
    ----------
    chirp : ChirpSpec
        The excitation played at every deflection (its sample rate is the plant's).
    deflections_deg : sequence of float
        Deflections, in order.
    settle_s : float
        Minimum rig time between a move and the chirp.
    settle_tolerance_deg : float
        Required ``|theta - setpoint|`` before the chirp (0 = time only).
    settle_timeout_s : float
        Start the chirp anyway after this long.
    quality : QualityTarget, optional
        Measured mode: play periods until this target says stop (``chirp.n_periods`` and
        ``drop_periods`` are then only the progress estimate).  Its channels are output names
        (`flexhinge_plant.calibration.OUTPUT_NAMES`).
    """

    def __init__(
        self,
        chirp: ChirpSpec,
        deflections_deg: tuple[float, ...],
        settle_s: float,
        settle_tolerance_deg: float,
        settle_timeout_s: float,
        quality: QualityTarget | None = None,
    ) -> None:
        if not deflections_deg:
            raise ValueError("no deflection to identify at")
        self.chirp = chirp
        self.deflections_deg = tuple(float(d) for d in deflections_deg)
        self.fs = chirp.sample_rate_hz
        self.settle_steps = round(settle_s * self.fs)
        self.timeout_steps = max(self.settle_steps, round(settle_timeout_s * self.fs))
        self.tolerance_deg = float(settle_tolerance_deg)
        self._period = chirp.period().tolist()
        self._n = chirp.period_samples
        self._total = chirp.total_samples
        self.quality = quality
        self._claimed = [OUTPUT_NAMES.index(name) for name in quality.channels] if quality else []
        self._judge: ExcitationJudge | None = None
        self._u: list[float] = []
        self._y: list[list[float]] = []
        self.segments: list[Segment] = []
        self.phase = "idle"  # idle -> settle -> excite -> ... -> done
        self.step = -1
        self.last_error_deg = math.nan

    @property
    def current(self) -> Segment | None:
        """The segment in progress."""
        return self.segments[-1] if self.segments and self.phase != "done" else None

    @property
    def done(self) -> bool:
        """Whether every deflection has been excited."""
        return self.phase == "done"

    def _move(self, step: int) -> Decision:
        index = len(self.segments)
        target = self.deflections_deg[index]
        self.segments.append(Segment(index, target, step))
        self.phase = "settle"
        return Decision(0.0, move_to_deg=target)

    def on_sample(
        self, step: int, theta_rad: float, outputs: tuple[float, ...] | None = None
    ) -> Decision:
        """Decide the answer to plant sample ``step`` (each step once, increasing).

        ``outputs`` are the sample's five outputs (`OUTPUT_NAMES` order; needed in measured
        mode: sample ``k`` is the response to the answer of step ``k - 1``).
        """
        self.step = step
        if self.phase == "idle":
            return self._move(step)
        if self.phase == "done":
            return Decision(0.0, finished=True)
        segment = self.segments[-1]
        if self.phase == "settle":
            waited = step - segment.move_step
            error = abs(math.degrees(theta_rad) - segment.deflection_deg)
            self.last_error_deg = error
            close = self.tolerance_deg == 0 or error <= self.tolerance_deg
            if (waited >= self.settle_steps and close) or waited >= self.timeout_steps:
                segment.start_step = step
                segment.settled = bool(close)
                segment.settle_time_s = waited / self.fs
                segment.settle_error_deg = error
                self.phase = "excite"
                segment.amplitude = self.chirp.amplitude
                if self.quality is not None:
                    self._judge = ExcitationJudge(self.quality, self._n, self.fs)
                    self._u, self._y = [], []
                else:
                    segment.n_periods = self.chirp.n_periods
                    segment.drop_periods = self.chirp.drop_periods
                return Decision(self._period[0], started=segment)
            return Decision(0.0)
        if self.quality is not None:
            return self._excite_measured(step, segment, outputs)
        j = step - segment.start_step
        if j < self._total:
            return Decision(self._period[j % self._n])
        return self._complete(step, segment)

    def _complete(self, step: int, segment: Segment) -> Decision:
        """The segment's chirp is over: move to the next deflection or finish."""
        segment.end_step = step
        if len(self.segments) < len(self.deflections_deg):
            decision = self._move(step)
            return Decision(0.0, move_to_deg=decision.move_to_deg, completed=segment)
        self.phase = "done"
        return Decision(0.0, completed=segment, finished=True)

    def _excite_measured(
        self, step: int, segment: Segment, outputs: tuple[float, ...] | None
    ) -> Decision:
        if outputs is None:
            raise ValueError("measured mode needs the sample's outputs")
        judge = self._judge
        factor = judge.amplitude_factor
        j = step - segment.start_step
        if j > 0:
            self._y.append([outputs[i] for i in self._claimed])
        if j > 0 and j % self._n == 0:
            action = judge.on_period(np.asarray(self._u), np.asarray(self._y))
            self._u, self._y = [], []
            if action.kind == "stop":
                verdict = judge.verdict
                segment.n_periods = j // self._n
                segment.drop_periods = verdict.dropped_periods
                segment.quality = verdict.as_dict()
                return self._complete(step, segment)
            if action.amplitude_factor != factor:
                segment.earlier.append(
                    {
                        "start_step": segment.start_step,
                        "amplitude": segment.amplitude,
                        "periods": j // self._n,
                    }
                )
                segment.start_step = step
                segment.amplitude = self.chirp.amplitude * action.amplitude_factor
                j, factor = 0, action.amplitude_factor
        value = self._period[j % self._n] * factor
        self._u.append(value)
        return Decision(value)

    # -- progress ----------------------------------------------------------------------------

    def expected_steps(self) -> int:
        """Steps of the whole run if every deflection settles in the minimum time."""
        return len(self.deflections_deg) * (self.settle_steps + self._total)

    def progress(self) -> tuple[float, str]:
        """Fraction done (0..1) and a line saying what the run is doing."""
        per = self.settle_steps + self._total
        count = len(self.deflections_deg)
        if self.phase == "idle":
            return 0.0, "waiting for the first sample"
        if self.phase == "done":
            return 1.0, f"done: {count} deflection(s) excited"
        segment = self.segments[-1]
        head = f"deflection {segment.index + 1}/{count} ({segment.deflection_deg:g} deg)"
        if self.phase == "settle":
            waited = self.step - segment.move_step
            within = min(waited, self.settle_steps)
            fraction = (segment.index * per + within) / (count * per)
            err = self.last_error_deg
            err_text = f", |theta - setpoint| {err:.3f} deg" if not math.isnan(err) else ""
            return fraction, (
                f"{head}: settling {waited / self.fs:.2f}/{self.settle_steps / self.fs:.2f} s"
                f"{err_text}"
            )
        j = self.step - segment.start_step
        fraction = (segment.index * per + self.settle_steps + min(j, self._total)) / (count * per)
        if self._judge is not None:
            return min(fraction, 1.0), (
                f"{head}: exciting {self.chirp.input}, period {j // self._n + 1} (measured, "
                f"{self._judge.amplitude_factor:g} x amplitude), {j / self.fs:.2f} s"
            )
        period = min(j // self._n + 1, self.chirp.n_periods)
        kind = "transient" if period <= self.chirp.drop_periods else "kept"
        return fraction, (
            f"{head}: exciting {self.chirp.input}, period {period}/{self.chirp.n_periods} "
            f"({kind}), {j / self.fs:.2f}/{self._total / self.fs:.2f} s"
        )
