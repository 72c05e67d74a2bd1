"""The report: tables (Markdown + JSON), grid arrays and PNG figures from result objects; the
console command; bad tuning input gets one clear error."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from flexhinge_tuning.closed_loop import closed_loop_f_z1
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.report import MeasuredDeflection, measured_table, write_report
from flexhinge_tuning.thesis import TABLE_1, TABLE_5
from flexhinge_tuning.tuning import Grid, ModelSource, evaluate, tune
from flexhinge_tuning.verification.simulate import model_frd


@pytest.fixture(scope="module")
def src() -> ModelSource:
    return ModelSource("model")


@pytest.fixture(scope="module")
def small(src: ModelSource):
    grid = Grid(n=7)
    return [tune(src, law, (5.7, 8.5), grid) for law in ("ppf", "rfc")]


def _measured(deg: float, law: str, params):
    """'Measured' open and closed loop on the rig calibration (exact continuous response)."""
    rig = ModelSource("rig")
    f = np.arange(10.0, 200.0, 0.25)
    ol = model_frd(rig.model, deg, f)
    props = rig.properties(deg, law)
    g = rig.response(deg, f)
    k, z, w = params[0] * props.gm.value, params[1], params[2] * 2 * math.pi * props.omega_par_hz
    h = closed_loop_f_z1(g, f, law, np.array([k]), np.array([z]), np.array([w]))[0]
    import control

    cl = control.frd(h[None, None, :], 2 * math.pi * f, inputs=["F"], outputs=["z1"])
    return MeasuredDeflection(deg, ol, cl, law, tuple(params)), rig, h, f


def test_write_report(small, tmp_path) -> None:
    meas = [_measured(deg, "ppf", TABLE_1["ppf"])[0] for deg in (2.8, 8.5)]
    rep = write_report(tmp_path, small, measured=meas)
    names = {p.split("/")[-1] for p in rep["files"]}
    for n in (
        "report.md",
        "report.json",
        "sensitivity_ppf_model_8.5deg.png",
        "sensitivity_rfc_model_5.7deg.png",
        "bode_F_z1_model_8.5deg.png",
        "variations_ppf_model_5.7deg.png",
        "measured_F_z1.png",
        "measured_V1a_V1b.png",
        "measured_damped_F_z1.png",
        "grid_ppf_model_8.5deg.npz",
    ):
        assert n in names, n
        assert (tmp_path / n).stat().st_size > 1000
    md = (tmp_path / "report.md").read_text()
    for heading in ("Table 1", "Table 2", "Table 4", "Table 5", "Cross-checks"):
        assert f"## {heading}" in md
    data = json.loads((tmp_path / "report.json").read_text())
    # the JSON holds the result objects' numbers
    t1 = {(x["law"], x["source"]): x for x in data["table_1"]}
    assert t1[("ppf", "model")]["optimum"] == pytest.approx(list(small[0].optimum))
    assert t1[("rfc", "model")]["thesis"] == list(TABLE_1["rfc"])
    t2 = [x for x in data["table_2"] if x["law"] == "ppf" and x["deflection_deg"] == 8.5][0]
    e = small[0].evaluations[1]
    assert t2["h2_reduction_pct"] == pytest.approx(100 * e.h2_reduction)
    assert t2["peak_reduction_db"] == pytest.approx(e.peak_reduction_db)
    assert t2["thesis"]["h2_reduction_pct"] == 21.0
    assert t2["absolute"]["gain"] == pytest.approx(e.gain)
    assert len(data["table_4"]) == 2 * 4 * 2
    assert len(data["crosschecks"]["ppf_model"]) == 2
    assert all(abs(c["h2_rel_diff_lyap"]) < 1e-8 for c in data["crosschecks"]["ppf_model"])
    t5 = data["table_5"]
    assert [x["deflection_deg"] for x in t5] == [2.8, 8.5]
    assert t5[1]["thesis"] == TABLE_5[8.5]
    grid = np.load(tmp_path / "grid_ppf_model_8.5deg.npz")
    assert grid["h2"].shape == (7, 7, 7)


def test_measured_table_numbers() -> None:
    """Table 5 from measured records (0.25 Hz bins): omega_par and the open-loop peak from the
    F -> z1 data (one-mode fit at the peak), the peak reduction of the closed-loop data, equal
    to the exact (model, dense) figures within 0.1 Hz / 0.1 dB / 0.3 dB."""
    m, rig, h, f = _measured(8.5, "ppf", TABLE_1["ppf"])
    row = measured_table([m])[0]
    exact = evaluate(rig, "ppf", TABLE_1["ppf"], 8.5)
    assert row["omega_par_hz"] == pytest.approx(30.1, abs=0.01)
    assert row["open_loop_db"] == pytest.approx(-85.2, abs=0.01)
    assert row["open_loop_db"] == pytest.approx(exact.peak_open_db, abs=0.1)
    assert row["peak_reduction_db"] == pytest.approx(exact.peak_reduction_db, abs=0.3)
    assert row["predicted_reduction_db"] is not None  # the open-loop data hold the 3x3
    assert row["predicted_reduction_db"] == pytest.approx(row["peak_reduction_db"], abs=0.5)


def test_console_command(tmp_path, capsys) -> None:
    from flexhinge_tuning.cli import main

    assert (
        main(
            [
                "--grid",
                "5",
                "--law",
                "ppf",
                "--deflections",
                "8.5",
                "--out",
                str(tmp_path),
                "--no-plots",
                "--quiet",
                "--no-crosscheck",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "PPF on 'model'" in out and "report:" in out
    assert (tmp_path / "report.json").exists()
    assert main(["--model", "nonexistent.toml", "--quiet", "--out", str(tmp_path)]) == 2
    assert "flexhinge-tune:" in capsys.readouterr().err


def test_bad_tuning_input_gets_one_clear_error(src: ModelSource) -> None:
    cases = [
        (lambda: Grid(n=(5, 0, 5)), "empty grid window: zeta has 0 points"),
        (lambda: Grid(gain_ratio=(1.0, 0.3)), r"empty grid window: gain_ratio = \(1, 0.3\)"),
        (lambda: Grid(n=1, zeta=(0.1, 0.2)), "1 point but a window"),
        (lambda: Grid(freq_ratio=(0.0, 3.0)), "must be > 0"),
        (lambda: tune(src, "lqr", (8.5,), 3), "law must be one of 'ppf', 'rfc'"),
        (lambda: tune(src, "ppf", (8.5,), 3, ms_loop="b"), "ms_loop must be one of"),
        (lambda: tune(src, "ppf", (), 3), "at least one deflection"),
        (lambda: tune(src, "ppf", (12.0,), 3), r"outside the model's range \[-8.5, 8.5\]"),
        (
            lambda: tune(src, "ppf", (8.5,), Grid(n=3, gain_ratio=(1.0, 1.2))),
            "no grid point satisfies the constraints for PPF at 8.5 deg",
        ),
        (lambda: tune(src, "ppf", (8.5,), 3, ms_min=1.5), r"ms_min must be in \[0, 1\)"),
    ]
    for fn, match in cases:
        with pytest.raises(TuningInputError, match=match) as info:
            fn()
        assert "\n" not in str(info.value)
    with pytest.raises(TuningInputError, match="at least one TuningResult"):
        write_report("/nonexistent-never-written", [])


def test_the_calibration_targets_are_the_figures_the_calibration_reproduces(src) -> None:
    """Every figure `thesis.basis` calls fitted is met by the shipped calibration to rounding
    (it was solved for); RFC's reductions, called predicted, are not targets and differ."""
    from flexhinge_tuning.thesis import CALIBRATION_TARGETS, TABLE_2, basis

    quantities = ("omega_par_hz", "open_loop_db", "h2_reduction_pct", "peak_reduction_db")
    for law in ("ppf", "rfc"):
        for deg, thesis in TABLE_2[law].items():
            ev = evaluate(src, law, TABLE_1[law], deg)
            ours = dict(
                zip(
                    quantities,
                    (ev.omega_par_hz, ev.peak_open_db, 100 * ev.h2_reduction, ev.peak_reduction_db),
                    strict=True,
                )
            )
            for q in quantities:
                if basis("table_2", law, q, "model") == "fitted":
                    assert ours[q] == pytest.approx(thesis[q], abs=0.01), (law, deg, q)
            if law == "rfc":
                assert abs(ours["h2_reduction_pct"] - thesis["h2_reduction_pct"]) > 0.05
    assert ("table_2", "rfc", "peak_reduction_db") not in CALIBRATION_TARGETS["model"]
    assert basis("table_5", "ppf", "peak_reduction_db", "my_lab.toml") == "predicted"


def test_every_thesis_comparison_says_whether_it_was_fitted(small, tmp_path) -> None:
    from flexhinge_tuning.report import BASIS_LEGEND

    meas = [dataclasses.replace(_measured(8.5, "ppf", TABLE_1["ppf"])[0], plant="rig")]
    write_report(tmp_path, small, measured=meas, plots=False)
    tables = json.loads((tmp_path / "report.json").read_text())
    for entry in tables["table_1"]:
        assert set(entry["basis"].values()) == {"predicted"}
    by_law = {(r["law"], r["deflection_deg"]): r["basis"] for r in tables["table_2"]}
    assert by_law[("ppf", 8.5)]["peak_reduction_db"] == "fitted"
    assert by_law[("ppf", 8.5)]["h2_reduction_pct"] == "fitted"
    assert by_law[("rfc", 8.5)]["peak_reduction_db"] == "predicted"
    assert by_law[("rfc", 8.5)]["omega_par_hz"] == "fitted"
    (row5,) = tables["table_5"]
    assert row5["basis"]["peak_reduction_db"] == "fitted"  # rig: fitted to Table 5's PPF
    md = (tmp_path / "report.md").read_text()
    assert BASIS_LEGEND in md
    assert "(15.3*)" in md and "(14.8)" in md  # PPF fitted, RFC predicted at 8.5 deg


def test_table_5_names_the_trip_cause_next_to_unstable(small, tmp_path) -> None:
    tripped = dataclasses.replace(
        _measured(5.7, "rfc", TABLE_1["rfc"])[0],
        closed_loop=None,
        stable=False,
        plant="rig",
        trip_cause="V1b ADC over range",
    )
    write_report(tmp_path, small, measured=[tripped], plots=False)
    (row,) = json.loads((tmp_path / "report.json").read_text())["table_5"]
    assert row["stable"] is False and row["trip_cause"] == "V1b ADC over range"
    md = (tmp_path / "report.md").read_text()
    assert "UNSTABLE (rig tripped: V1b ADC over range)" in md


def test_a_rolled_off_rfc_reports_without_thesis_rows_and_cross_checks(src, tmp_path) -> None:
    """``rfc_lp`` (not in the thesis) gets Tables 1 and 2 without thesis figures; its optimum is
    re-evaluated by python-control with the roll-off written out independently."""
    result = tune(src, "rfc_lp", (2.8, 8.5), Grid(n=5))
    write_report(tmp_path, [result], plots=True)
    report = json.loads((tmp_path / "report.json").read_text())
    (entry,) = report["table_1"]
    assert entry["law"] == "rfc_lp" and entry["thesis"] is None
    assert all(row["thesis"] is None for row in report["table_2"])
    assert not report["table_4"]
    md = (tmp_path / "report.md").read_text()
    assert md.count("(not in the thesis)") == 3
    checks = {c["deflection_deg"]: c for c in report["crosschecks"]["rfc_lp_model"]}
    assert set(checks) == {2.8, 8.5}
    for e in result.evaluations:
        c = checks[e.deflection_deg]
        assert c["stable_batch"] is c["stable_python_control"] is True
        assert c["h2_python_control_lyap_balanced"] == pytest.approx(e.h2, rel=1e-6)
        assert c["inv_ms_stability_margins"] == pytest.approx(e.inv_ms["a"], rel=1e-3)
