"""Model updating from bags, validated where the truth is known: identification bags of the
emulated rig (the ``rig`` calibration, real graph) -> ``flexhinge-fit`` -> a calibration whose
parasitic frequencies, F -> z1 peaks, gain margins and damped-loop predictions match the rig's."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rig_bags import DEFLECTIONS_DEG

PPF_POINT = (0.51, 0.12, 1.30)
RFC_POINT = (0.67, 0.09, 1.25)


def _run_fit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flexhinge_fit.cli", *args],
        capture_output=True,
        text=True,
        timeout=900,
    )


@pytest.fixture(scope="session")
def fitted_path(rig_bags, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("fitted") / "fitted.toml"
    done = _run_fit(*map(str, rig_bags), "-o", str(path))
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "ERROR" not in done.stderr
    return path


@pytest.mark.timeout(1800)
def test_fitted_calibration_recovers_the_rig(fitted_path):
    from flexhinge_fit.prediction import plant_figures
    from flexhinge_plant.calibration import load_calibration
    from flexhinge_plant.plant_model import load_model

    calibration = load_calibration(fitted_path)  # the plant's own loader and validator
    assert calibration.deflection_deg == DEFLECTIONS_DEG
    assert calibration.meta.parasitic_mode in calibration.mode_names
    fitted, rig = load_model(fitted_path), load_model("rig")
    for deg in DEFLECTIONS_DEG:
        got, truth = plant_figures(fitted, deg), plant_figures(rig, deg)
        assert got.omega_par_hz == pytest.approx(truth.omega_par_hz, rel=0.01)
        assert abs(got.peak_f_z1_db - truth.peak_f_z1_db) < 1.0
        assert got.gm_ppf == pytest.approx(truth.gm_ppf, rel=0.05)
        assert got.gm_rfc == pytest.approx(truth.gm_rfc, rel=0.05)
    # the fitted delays of the piezo channels are the rig's 0.15 ms (its F channel is an 800 Hz
    # low-pass, to first order a delay of 1 / (2 pi 800 Hz) = 0.2 ms)
    for channel in calibration.actuators[2:]:
        assert channel.delay_s == pytest.approx(0.15e-3, rel=0.05)
    assert 0.1e-3 < calibration.actuators[1].delay_s < 0.3e-3


@pytest.mark.timeout(1800)
def test_fitted_model_predicts_the_damped_rig(fitted_path):
    """PPF and RFC closed with the fitted model's gm and omega_par, predicted on the fitted
    model and evaluated on the rig calibration (the emulated hardware) by the same sampled-loop
    computation: the same verdict, peak reductions within 1 dB.  The measurement on the running
    graph is checked at one deflection in the next test."""
    from flexhinge_fit.prediction import absolute_law, sampled_loop
    from flexhinge_plant.plant_model import load_model

    fitted, rig = load_model(fitted_path), load_model("rig")
    for deg in DEFLECTIONS_DEG:
        for law, point in (("ppf", PPF_POINT), ("rfc", RFC_POINT)):
            gains = absolute_law(fitted, deg, law, point)
            predicted = sampled_loop(fitted, deg, law, *gains)
            actual = sampled_loop(rig, deg, law, *gains)
            assert predicted.stable == actual.stable, (deg, law)
            if actual.stable:
                assert abs(predicted.peak_reduction_db - actual.peak_reduction_db) < 1.0
    # as on the thesis' hardware: PPF damps, RFC is unstable on the sampled rig
    assert sampled_loop(rig, 5.7, "ppf", *absolute_law(fitted, 5.7, "ppf", PPF_POINT)).stable
    assert not sampled_loop(rig, 5.7, "rfc", *absolute_law(fitted, 5.7, "rfc", RFC_POINT)).stable


@pytest.mark.timeout(1800)
def test_fitted_model_predicts_what_the_running_rig_measures(fitted_path, rig_bags, tmp_path):
    """The prediction checked against a measurement: the dampers set from the fitted model run
    on the emulated rig (real graph), F -> z1 identified in closed loop at 5.7 deg with the
    chirp of the open-loop bag.  PPF: the measured peak reduction within 1 dB of the fitted
    model's prediction; RFC: predicted unstable, and the rig trips."""
    from rig_bags import measure_damped_rig

    from flexhinge_bringup.beyond import measured_peak_reduction_db
    from flexhinge_fit.prediction import absolute_law, sampled_loop
    from flexhinge_plant.plant_model import load_model
    from flexhinge_tuning.bag_frd import frf_at_each_deflection, read_ident_bag

    deg = 5.7
    fitted = load_model(fitted_path)
    gains = {
        law: absolute_law(fitted, deg, law, p)
        for law, p in (("ppf", PPF_POINT), ("rfc", RFC_POINT))
    }
    predicted = {law: sampled_loop(fitted, deg, law, *g) for law, g in gains.items()}
    assert predicted["ppf"].stable and not predicted["rfc"].stable
    closed = measure_damped_rig(tmp_path, deg, gains)
    assert closed["rfc"] is None  # tripped, as predicted
    open_f = frf_at_each_deflection(read_ident_bag(rig_bags[0]), 2000.0)[deg]
    f_par = fitted.parasitic_frequency_hz(deg)
    measured_db = measured_peak_reduction_db(open_f, closed["ppf"], f_par)
    print(
        f"PPF at {deg} deg: predicted {predicted['ppf'].peak_reduction_db:.2f} dB, "
        f"measured {measured_db:.2f} dB"
    )
    assert abs(predicted["ppf"].peak_reduction_db - measured_db) < 1.0


@pytest.mark.timeout(1800)
def test_holdout_check_predicts_the_middle_deflection(rig_bags, tmp_path):
    from flexhinge_fit import holdout_check, load_measurements

    measurements = load_measurements(rig_bags)
    pchip = holdout_check(measurements, [0.0, 8.5], frequency_law="pchip").to_dict()
    assert pchip["frequency_law"] == "pchip"
    (tmp_path / "report.md").write_text("# a report\n")
    (tmp_path / "report.json").write_text('{"table_1": []}')
    done = _run_fit(
        *map(str, rig_bags),
        "--hold-out",
        "5.7",
        "--hold-out",
        "0",
        "--json",
        str(tmp_path / "h.json"),
        "--report",
        str(tmp_path),
    )
    assert done.returncode == 0, done.stderr
    assert "held-out check: fitted at 0, 8.5 deg, predicted at 5.7 deg" in done.stdout
    assert "held-out check: fitted at 5.7, 8.5 deg, predicted at 0 deg" in done.stdout
    checks = json.loads((tmp_path / "h.json").read_text())
    assert [c["predicted_deflections_deg"] for c in checks] == [[5.7], [0.0]]
    law = checks[0]
    assert law["fit_deflections_deg"] == [0.0, 8.5] and law["frequency_law"] == "support_compliance"
    for check in (pchip, law):
        quantities = {row["quantity"]: row for row in check["rows"]}
        assert set(quantities) == {
            "omega_par_hz",
            "peak_f_z1_db",
            "gm_ppf",
            "ppf_peak_reduction_db",
        }
        for row in check["rows"]:
            assert math.isfinite(row["predicted"]) and math.isfinite(row["measured"])
            assert row["error"] == pytest.approx(row["predicted"] - row["measured"])
        # measured at 5.7 deg: the rig's 36.7 Hz
        assert quantities["omega_par_hz"]["measured"] == pytest.approx(36.7, rel=0.01)
        print(
            check["frequency_law"], [(r["quantity"], round(r["error"], 3)) for r in check["rows"]]
        )
    # the support-compliance law predicts the rig's parasitic frequency between 0 and 8.5 deg
    # better than a cubic in the deflection (measured: +5 % against +21 %)
    errors = [
        abs(next(r for r in c["rows"] if r["quantity"] == "omega_par_hz")["relative_error"])
        for c in (law, pchip)
    ]
    assert errors[0] < errors[1] / 2
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["table_1"] == []
    assert [c["rows"] for c in report["model_update"]["holdout"]] == [c["rows"] for c in checks]
    md = (tmp_path / "report.md").read_text()
    assert md.startswith("# a report\n") and "## A model from the bags: held-out check" in md
    assert md.count("| 5.7 | ") == 4 and md.count("| 0 | ") == 4


@pytest.mark.timeout(1800)
def test_bags_that_cannot_support_a_fit_get_one_line(rig_bags, tmp_path):
    out = tmp_path / "never.toml"
    missing = _run_fit(str(rig_bags[0]), str(rig_bags[1]), "-o", str(out))
    assert missing.returncode == 2
    lines = missing.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in missing.stderr
    assert "V2a -> V2b" in lines[0] and "missing" in lines[0] and "Hz" in lines[0]
    strict = _run_fit(*map(str, rig_bags), "-o", str(out), "--min-coherence", "0.99999")
    assert strict.returncode == 2
    (line,) = strict.stderr.strip().splitlines()
    assert "coherence" in line and "->" in line and " Hz" in line
    assert not out.exists()


def test_vector_fitting_recovers_the_sampled_rig_poles():
    """On exact sampled-rig responses the z-domain fit finds every mode the channels see."""
    from flexhinge_fit.vector_fit import starting_poles, vector_fit
    from flexhinge_plant.plant_model import load_model
    from flexhinge_tuning.verification.simulate import sampled_response

    model, fs = load_model("rig"), 2000.0
    f = np.arange(10.0, 951.0, 2.0)
    data = np.vstack([sampled_response(model, 5.7, name, f, fs)[[3, 4]] for name in ("V1a", "V2a")])
    fit = vector_fit(np.exp(2j * np.pi * f / fs), data, 1 / np.abs(data), starting_poles(f, fs, 12))
    s = np.log(fit.poles[fit.poles.imag > 0]) * fs
    found = np.abs(s) / (2 * np.pi)
    for truth in (36.7, 146.0, 210.0, 290.0, 345.0, 750.0):
        assert np.min(np.abs(found / truth - 1)) < 1e-4, truth
    assert fit.rms_error < 1e-6


def _measured_like(model, deflections_deg, seed: int | None, fs: float = 2000.0):
    """Sampled responses of ``model`` in the shape of the main job's identification bags (F
    15-150 Hz, the other inputs 10-200 Hz, at 1 Hz), each bin with the complex Gaussian error of
    an H1 estimate at coherence 0.99 over 4 averages (relative standard deviation
    ``sqrt((1 - g2) / (2 n g2))``, 3.6 %); exact with ``seed=None``."""
    from flexhinge_fit.measurements import Measurements
    from flexhinge_fit.modal_fit import ChannelData
    from flexhinge_tuning.verification.simulate import sampled_response

    g2, n_avg = 0.99, 4
    sigma_rel = math.sqrt((1 - g2) / (2 * n_avg * g2)) if seed is not None else 0.0
    rng = np.random.default_rng(seed)
    outputs = ("theta", "z1", "z2", "V1b", "V2b")
    seen = {"M": ("theta",), "F": ("z1", "z2", "V1b", "V2b"), "V1a": ("V1b",), "V2a": ("V2b",)}
    channels = {}
    for deg in deflections_deg:
        channels[deg] = []
        for name, outs in seen.items():
            f = np.arange(15.0, 151.0) if name == "F" else np.arange(10.0, 201.0)
            response = sampled_response(model, deg, name, f, fs)
            for out in outs:
                noise = rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)
                h = response[outputs.index(out)] * (1 + sigma_rel / math.sqrt(2) * noise)
                channels[deg].append(ChannelData(name, out, f, h, np.full(f.size, g2), n_avg))
    return Measurements(fs, channels, {}, [])


@pytest.mark.parametrize("seed", [0, 1])
def test_modes_only_one_input_excites_are_fitted(seed):
    """The holder's M -> theta modes of the ``rig`` calibration (17, 29 and 46 Hz, 1 %) reach no
    other channel.  Fitted together with the F and piezo channels they are found at every
    deflection and M -> theta is reproduced (a joint vector fitting of all channels gave its
    poles to the other inputs and missed them: 6.3-8.0 dB off on these data).  The parasitic
    mode, which passes the 29 Hz mode between 0 and 8.5 deg, keeps its frequency and peak."""
    from flexhinge_fit import fit_calibration
    from flexhinge_fit.prediction import plant_figures
    from flexhinge_plant.plant_model import load_model

    rig = load_model("rig")
    measured = _measured_like(rig, (0.0, 8.5), seed)
    result = fit_calibration(measured, prior="rig", name="measured_like")
    fitted = result.model()
    f = np.geomspace(12.0, 190.0, 300)
    for deg in (0.0, 8.5):
        found = [m.frequency_hz for m in result.fits[deg].modes]
        for truth_hz in (17.0, 29.0, 46.0):
            assert min(abs(x / truth_hz - 1) for x in found) < 0.005, (deg, truth_hz, found)
        got, truth = fitted.frequency_response(deg, f), rig.frequency_response(deg, f)
        theta_error_db = 20 * np.log10(np.abs(got[0, 0] / truth[0, 0]))
        assert np.max(np.abs(theta_error_db)) < 1.5, (deg, np.max(np.abs(theta_error_db)))
        fit_point, truth_point = plant_figures(fitted, deg), plant_figures(rig, deg)
        assert fit_point.omega_par_hz == pytest.approx(truth_point.omega_par_hz, rel=0.01)
        assert abs(fit_point.peak_f_z1_db - truth_point.peak_f_z1_db) < 0.5


def test_modes_are_matched_by_how_much_of_each_channel_they_explain():
    """On exact responses of the ``rig`` calibration the hinge mode (153 Hz at 0 deg, 141 Hz at
    8.5 deg) is one mode, not the 153 Hz one and the leaf mode (204 Hz at 8.5 deg): both explain
    all of the piezo pairs' response, but the 204 Hz one only a third of it, and the ``F -> z2``
    residue of a fitting artefact no longer sets that channel's scale (it did: V1a -> V1b 13.7 dB
    off at 140 Hz)."""
    from flexhinge_fit import fit_calibration
    from flexhinge_plant.plant_model import load_model

    rig = load_model("rig")
    result = fit_calibration(_measured_like(rig, (0.0, 8.5), None), prior="rig", name="exact")
    assert [round(m.frequency_hz) for m in result.fits[8.5].modes][-1] == 141
    f = np.geomspace(12.0, 190.0, 300)
    got, truth = result.model().frequency_response(8.5, f), rig.frequency_response(8.5, f)
    error_db = 20 * np.log10(np.abs(got[3, 2] / truth[3, 2]))
    assert np.max(np.abs(error_db)) < 2.0
