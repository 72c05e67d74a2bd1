"""Measured excitation: the settling test, the band coherence and the judge's decisions, on
synthetic responses of lightly damped modes (exact ZOH discretisation by scipy)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from flexhinge_ident.chirp import ChirpSpec
from flexhinge_ident.excitation_quality import (
    ExcitationJudge,
    QualityTarget,
    band_coherence,
    excited_bins,
    period_change,
    remaining_transient,
)

FS = 2000.0
ZETA = 0.005  # the rig's modal damping


def _modes(freqs_hz: tuple[float, ...], zeta: float = ZETA) -> scipy.signal.dlti:
    """Sum of unit-static-gain second-order modes (state space), ZOH-discretised."""
    n = len(freqs_hz)
    a, b, c = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, 1)), np.zeros((1, 2 * n))
    for i, f in enumerate(freqs_hz):
        w = 2 * np.pi * f
        a[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[0.0, 1.0], [-(w**2), -2 * zeta * w]]
        b[2 * i + 1, 0] = w**2
        c[0, 2 * i] = 1.0
    ad, bd, cd, dd, _ = scipy.signal.cont2discrete((a, b, c, np.zeros((1, 1))), 1 / FS, "zoh")
    return scipy.signal.dlti(ad, bd, cd, dd, dt=1 / FS)


def _respond(system: scipy.signal.dlti, u: np.ndarray) -> np.ndarray:
    return scipy.signal.dlsim(system, u)[1][:, 0]


CHIRP = ChirpSpec(amplitude=1.0, f0_hz=10.0, f1_hz=200.0, period_s=1.0, sample_rate_hz=FS)
P = CHIRP.period_samples


@pytest.fixture(scope="module")
def lightly_damped() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """40 periods from rest of a 12 Hz + 150 Hz plant with 0.5 % damping, and its steady state
    (12 Hz: time constant 2.7 s, i.e. 0.69 of the transient left after each 1 s period)."""
    system = _modes((12.0, 150.0))
    u = np.tile(CHIRP.period(), 40)
    y = _respond(system, u)
    steady = y[-P:]
    return u, y, steady


def _rest(y_period: np.ndarray, steady: np.ndarray, bins: np.ndarray) -> float:
    """What is left of the transient in a period, relative (the measure the judge estimates)."""
    return float(period_change(steady[:, None], y_period[:, None], bins)[0])


def test_one_dropped_period_leaves_a_transient_far_above_the_tolerance(lightly_damped):
    u, y, steady = lightly_damped
    bins = excited_bins(CHIRP.period(), FS, (10.0, 200.0), 1e-2)
    assert _rest(y[P : 2 * P], steady, bins) > 0.3  # today's default: drop one 1 s period
    assert _rest(y[-2 * P : -P], steady, bins) < 1e-6  # the reference really is steady


def test_the_settling_test_keeps_only_periods_whose_rest_is_within_the_tolerance(lightly_damped):
    u, y, steady = lightly_damped
    bins = excited_bins(CHIRP.period(), FS, (10.0, 200.0), 1e-2)
    for tolerance in (0.05, 0.02, 0.005):
        changes: list[float] = []
        for k in range(1, 40):
            change = period_change(y[(k - 1) * P : k * P, None], y[k * P : (k + 1) * P, None], bins)
            changes.append(float(change[0]))
            if remaining_transient(changes) <= tolerance:
                break
        else:
            pytest.fail(f"never settled to {tolerance}")
        # period k is the last one judged; the kept ones start at k + 1 (the judge's rule)
        assert _rest(y[(k + 1) * P : (k + 2) * P], steady, bins) <= tolerance
        # ... and the plain period-to-period change alone would have stopped too early
        plain = next(i for i, d in enumerate(changes, start=1) if d <= tolerance)
        assert plain < k
        assert _rest(y[(plain + 1) * P : (plain + 2) * P], steady, bins) > tolerance


def test_remaining_transient_needs_two_changes_and_falls_back_at_the_noise_floor():
    assert remaining_transient([0.1]) == np.inf
    assert remaining_transient([0.2, 0.1]) == pytest.approx(0.1)  # r = 0.5: 0.1 * 0.5 / 0.5
    assert remaining_transient([0.01, 0.012]) == pytest.approx(0.012)  # not falling: d itself


def test_band_coherence_is_scipys_over_whole_periods_on_the_excited_bins():
    rng = np.random.default_rng(1)
    system = _modes((40.0,))
    u = np.tile(CHIRP.period(), 16)
    y = _respond(system, u)[8 * P :]
    y_noisy = y + 0.05 * rng.standard_normal(y.size)
    freq, coh = band_coherence(u[8 * P :], y_noisy[:, None], P, FS, (10.0, 200.0))
    assert freq.min() >= 10.0 and freq.max() <= 200.0
    assert np.allclose(np.diff(freq), 1.0)  # 1 s period: 1 Hz bins, every one excited
    f_ref, c_ref = scipy.signal.coherence(
        u[8 * P :], y_noisy, fs=FS, window="boxcar", nperseg=P, noverlap=0, detrend=False
    )
    assert np.allclose(coh[0], c_ref[np.isin(f_ref, freq)])
    # noise-free and steady: coherence 1 everywhere
    _, clean = band_coherence(u[8 * P :], y[:, None], P, FS, (10.0, 200.0))
    assert clean.min() > 0.9999


def _judge_run(system, target, noise_std, seed=0, max_periods=200):
    """Drive a judge with a simulated plant, period by period, until it stops."""
    rng = np.random.default_rng(seed)
    judge = ExcitationJudge(target, P, FS)
    x = np.zeros(system.A.shape[0])
    factors = []
    for _ in range(max_periods):
        factors.append(judge.amplitude_factor)
        u = CHIRP.period() * judge.amplitude_factor
        _, y, states = scipy.signal.dlsim(system, np.append(u, 0.0), x0=x)
        x = states[-1]
        y = y[:-1, 0] + noise_std * rng.standard_normal(P)
        if judge.on_period(u, y[:, None]).kind == "stop":
            break
    return judge, factors


def test_the_judge_drops_the_transient_and_meets_the_target_in_the_fewest_periods():
    target = QualityTarget(coherence_min=0.95, channels=("y",), kept_periods=4)
    judge, factors = _judge_run(_modes((12.0, 150.0)), target, noise_std=1e-4)
    v = judge.verdict
    assert v.met and v.settled and v.reason == "coherence target met"
    assert v.kept_periods == 4 and v.dropped_periods >= 5  # far more than today's one period
    assert len(factors) == v.dropped_periods + v.kept_periods
    assert v.coherence_min_by_channel["y"] >= 0.95
    assert v.worst_bins == []
    assert set(factors) == {1.0}


NOISY = 5e-2


def test_an_snr_limited_channel_raises_the_amplitude_then_says_honestly_what_it_missed():
    system = _modes((40.0,))
    # the response falls as 1/f^2 above 40 Hz: with this noise the top of the band is lost
    target = QualityTarget(
        coherence_min=0.95,
        channels=("y",),
        kept_periods=4,
        max_transient_periods=6,
        max_amplitude_factor=4.0,
    )
    judge, factors = _judge_run(system, target, noise_std=NOISY)
    v = judge.verdict
    assert not v.met
    assert sorted(set(factors)) == [1.0, 2.0, 4.0]  # raised twice, up to the maximum
    assert v.amplitude_factor == 4.0
    assert "maximum" in v.reason
    assert 0 < len(v.worst_bins) <= 5
    worst = [b["coherence"] for b in v.worst_bins]
    assert worst == sorted(worst) and worst[0] < 0.95
    assert all(b["channel"] == "y" and b["freq_hz"] > 100 for b in v.worst_bins)
    assert v.coherence_min_by_channel["y"] == pytest.approx(worst[0])
    d = v.as_dict()
    assert d["coherence_met"] is False and d["claimed"]["band_hz"] == [10.0, 200.0]
    # the same plant with four times the amplitude from the start and enough budget meets it
    # only if the SNR allows: more amplitude helps exactly as much as the noise is to blame
    loud, _ = _judge_run(system, target, noise_std=NOISY / 16)
    assert loud.verdict.met


def test_the_target_refuses_settings_that_make_coherence_meaningless():
    with pytest.raises(ValueError, match="kept_periods must be >= 3"):
        QualityTarget(kept_periods=2)
    with pytest.raises(ValueError, match="coherence_min"):
        QualityTarget(coherence_min=1.0)
    with pytest.raises(ValueError, match="max_amplitude_factor"):
        QualityTarget(max_amplitude_factor=0.5)


def test_the_sequence_in_measured_mode_plays_until_the_judge_stops_and_describes_what_it_played():
    """IdentSequence with a target: the chirp goes on period after period, a raise restarts the
    segment at the new amplitude, and the definition is final when the segment completes."""
    from flexhinge_ident.ident_sequence import IdentSequence

    chirp = ChirpSpec(amplitude=1.0, f0_hz=10.0, f1_hz=200.0, period_s=1.0, sample_rate_hz=FS)
    target = QualityTarget(
        coherence_min=0.95,
        channels=("z1",),
        kept_periods=3,
        max_transient_periods=4,
        max_amplitude_factor=2.0,
    )
    sequence = IdentSequence(chirp, (0.0,), 0.1, 0.0, 1.0, quality=target)
    system = _modes((40.0,))
    rng = np.random.default_rng(3)
    x = np.zeros(system.A.shape[0])
    answers, defined, step, last = {}, [], 0, 0.0
    while not sequence.done and step < 200 * P:
        y = float((system.C @ x)[0]) + 0.05 * rng.standard_normal()  # noisy: needs the raise
        decision = sequence.on_sample(step, 0.0, (0.0, y, 0.0, 0.0, 0.0))
        if decision.defined is not None:
            defined.append(decision.defined)
        answers[step] = last = decision.excitation
        x = system.A @ x + system.B[:, 0] * last
        step += 1
    (segment,) = sequence.segments
    assert defined == [segment]
    assert segment.quality is not None and segment.quality["amplitude_factor"] == 2.0
    (before,) = segment.earlier  # the periods at the nominal amplitude, before the raise
    assert before["amplitude"] == 1.0 and before["start_step"] + before["periods"] * P == (
        segment.start_step
    )
    assert segment.amplitude == 2.0
    assert segment.end_step == segment.start_step + segment.n_periods * P
    played = np.array([answers[k] for k in range(segment.start_step, segment.end_step)])
    assert np.array_equal(played, np.tile(2.0 * chirp.period(), segment.n_periods))
    assert segment.n_periods - segment.drop_periods == 3


@pytest.mark.parametrize(
    ("option", "field"),
    [
        (["--kept", "2"], "kept_periods"),
        (["--coherence", "1.0"], "coherence_target"),
        (["--max-amplitude", "0.5"], "max_amplitude_factor"),
        (["--sweep-margin", "-0.1"], "sweep_margin"),
    ],
)
def test_the_measured_mode_options_refuse_bad_values_in_one_line(option, field, tmp_path):
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-m", "flexhinge_ident.ident_cli", *option, "-o", str(tmp_path / "b")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2, run.stderr
    assert field in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "b").exists()
