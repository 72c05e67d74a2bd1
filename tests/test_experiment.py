"""The thesis experiment end to end on the emulated rig (short chirps, coarse grid)."""

from __future__ import annotations

import json
import re
import threading
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexhinge_bringup.experiment import identify, run_experiment
from flexhinge_bringup.rig_session import RigSession

RIG_PARASITIC_HZ = {"0": 56.4, "2.8": 45.6, "5.7": 36.7, "8.5": 30.1}


@pytest.mark.timeout(1800)
def test_experiment_identifies_tunes_applies_and_reports(tmp_path):
    run_experiment(
        tmp_path, period_s=1.0, n_periods=3, settle_s=1.5, grid=9, log=print, robustness_samples=8
    )
    report = json.loads((tmp_path / "report.json").read_text())
    experiment = report["experiment"]
    # plant properties measured from the identification bags land on the rig calibration
    for deg, props in experiment["plant_properties"].items():
        assert props["omega_par_hz"] == pytest.approx(RIG_PARASITIC_HZ[deg], rel=0.01)
        assert 45.0 < props["gm_ppf"] < 58.0
    # as on the thesis' hardware: PPF works at every deflection, RFC trips the rig
    assert all(experiment["stable_on_rig"]["ppf"].values())
    assert not any(experiment["stable_on_rig"]["rfc"].values())
    ppf_rows = [row for row in report["table_5"] if row["law"] == "ppf"]
    reductions = {row["deflection_deg"]: row["peak_reduction_db"] for row in ppf_rows}
    assert reductions[0.0] > 3.0 and all(reductions[d] > 10.0 for d in (2.8, 5.7, 8.5))
    rfc_rows = [row for row in report["table_5"] if row["law"] == "rfc"]
    assert len(rfc_rows) == 4 and all(row["stable"] is False for row in rfc_rows)
    assert all(row["peak_reduction_db"] is None and row["thesis"] is None for row in rfc_rows)
    md = (tmp_path / "report.md").read_text()
    assert "Table 1" in md
    table_5 = md.split("## Table 5", 1)[1].split("\n## ", 1)[0]
    assert table_5.count("| RFC |") == 4 and table_5.count("UNSTABLE (rig tripped: ") == 4
    assert "cause unknown" not in table_5
    assert all(row["trip_cause"] for row in rfc_rows)
    assert table_5.count("| PPF |") == 4
    assert (tmp_path / "bags" / "open_loop_F" / "metadata.yaml").is_file()
    assert any(p.suffix == ".png" for p in tmp_path.iterdir())
    _check_beyond_the_thesis(report, md, tmp_path)
    _check_robustness(report, md, tmp_path)


def _check_robustness(report: dict, md: str, folder) -> None:
    """The tuned settings' robustness over the shipped uncertainty, as numbers and a plot."""
    study = report["robustness"]
    assert study["n_samples"] == 8 and set(study["laws"]) == {"ppf", "rfc"}
    tuned = {r["law"]: r["optimum"] for r in report["table_1"]}
    for law, entry in study["laws"].items():
        assert len(entry["stable"]) == 8
        assert 0.0 <= entry["probability_stable"] <= 1.0
        assert entry["settings"]["normalised"] == pytest.approx(tuned[law])
    assert "## Robustness of the damper settings" in md and "not comparisons with the thesis" in md
    assert (folder / "robustness.png").stat().st_size > 10_000


def _check_beyond_the_thesis(report: dict, md: str, folder) -> None:
    """Per-leafspring and scheduled PPF and the rolled-off RFC measured on the emulated rig, in
    JSON and Markdown."""
    beyond = report["beyond_thesis"]
    for name in ("ppf_per_leafspring", "ppf_scheduled"):
        rows = beyond[name]["deflections"]
        assert [r["deflection_deg"] for r in rows] == [0.0, 2.8, 5.7, 8.5]
        assert all(r["stable"] for r in rows), name
        reductions = {r["deflection_deg"]: r["measured_peak_reduction_db"] for r in rows}
        assert reductions[0.0] > 3.0 and all(reductions[d] > 10.0 for d in (2.8, 5.7, 8.5))
        for r in rows:  # the scheduled dampers reach what per-deflection settings reach
            assert r["measured_peak_reduction_db"] > r["identical_ppf_db"] - 1.5, (name, r)
    # the rolled-off RFC, tuned on this run's bags, holds on the rig where plain RFC trips, and
    # the rig measures what the bags predicted
    rows = beyond["rfc_rolloff"]["deflections"]
    assert [r["deflection_deg"] for r in rows] == [0.0, 2.8, 5.7, 8.5]
    assert all(r["stable"] for r in rows), rows
    for r in rows:
        assert abs(r["measured_peak_reduction_db"] - r["predicted_peak_reduction_db"]) < 1.0, r
    assert all(r["measured_peak_reduction_db"] >= 12.0 for r in rows[1:]), rows
    tuned = beyond["rfc_rolloff"]["parameters"]["per_deflection"]
    assert all(t["inv_ms"]["mimo"] >= 0.3 and 1.0 <= t["lp_ratio"] <= 6.0 for t in tuned.values())
    a, b = (beyond["ppf_per_leafspring"]["parameters"][x] for x in "ab")
    assert a != b and 0.3 <= a["gain_ratio"] < 1 and 0.3 <= b["gain_ratio"] < 1
    section = md.split("## Beyond the thesis", 1)[1]
    assert section.count("\n| ") >= 5 and "UNSTABLE" not in section.split("![")[0]
    for png in ("beyond_F_z1.png", "beyond_scheduled_run.png"):
        assert (folder / png).stat().st_size > 10_000
    assert json.loads((folder / "schedule_a.json").read_text())["source"] == "bags:open_loop"


def test_frfs_from_the_example_bag_and_clear_errors_for_bags_that_lack_topics(tmp_path):
    from pathlib import Path

    from flexhinge_bringup.experiment import frf_at_each_deflection, read_ident_bag
    from flexhinge_tuning.errors import TuningInputError

    example = Path(__file__).resolve().parent.parent / "bags" / "example_ident"
    record = read_ident_bag(example)
    (estimate,) = frf_at_each_deflection(record, 2000.0).values()
    z1 = abs(estimate.response("z1", "F"))
    band = (estimate.freq_hz > 20.0) & (estimate.freq_hz < 200.0) & np.isfinite(z1)
    peak_hz = estimate.freq_hz[band][z1[band].argmax()]
    assert 39.0 < peak_hz < 44.0  # the 'model' parasitic mode at 8.5 deg (41 Hz)

    record.applied.clear()
    with pytest.raises(TuningInputError, match="lacks /rig/applied"):
        frf_at_each_deflection(record, 2000.0)
    record.definitions.clear()
    with pytest.raises(TuningInputError, match="not an identification bag"):
        frf_at_each_deflection(record, 2000.0)


def test_the_command_identifies_its_open_loop_in_measured_mode_by_default():
    from flexhinge_bringup.experiment import MEASURED, build_parser

    assert build_parser().parse_args([]).coherence == MEASURED["coherence_target"] == 0.95
    assert build_parser().parse_args(["--coherence", "0"]).coherence == 0.0


def test_a_run_the_plant_drops_is_repeated_once_and_its_first_bag_kept(tmp_path, capfd):
    """The plant drops the running identification from its lockstep once (as it drops a
    participant it has not heard in time): the run fails as unheard and is repeated."""
    lines: list[str] = []
    result: dict = {}
    with RigSession(["-p", "plant:max_steps:=0"], program="test-repeat") as session:
        session.spin_in_background()
        plant = session.plant

        def run() -> None:
            result["record"] = identify(
                session,
                "ident_repeat",
                tmp_path / "repeat",
                input_name="F",
                deflections=(0.0,),
                loop="partially_open",
                period_s=0.5,
                n_periods=3,
                settle_s=0.2,
                log=lines.append,
            )

        thread = threading.Thread(target=run)
        thread.start()
        deadline = time.monotonic() + 60.0
        while getattr(session.nodes.get("ident_repeat"), "state", "") != "run":
            assert time.monotonic() < deadline, "the first run never started"
            time.sleep(0.01)
        session.set("plant", required_commands="torque,force,v1a,v2a")  # the drop
        thread.join(timeout=120.0)
        session.stop_background()
    assert not thread.is_alive() and "record" in result, lines
    err = capfd.readouterr().err
    assert not re.search(r"FATAL|Traceback|Exception", err), err
    # the one ERROR is the dropped run's own line
    errors = [line for line in err.splitlines() if "ERROR" in line]
    assert len(errors) == 1 and "the plant stopped waiting for this node" in errors[0], errors
    assert any("repeating the run once" in line for line in lines), lines
    with AnyReader(
        [tmp_path / "repeat_unheard"], default_typestore=get_typestore(Stores.EMPTY)
    ) as first:
        custom = dict(first.readers[0].storage.metadata.custom or {})
    assert custom["failure"].startswith("the plant stopped waiting for this node"), custom
    record = result["record"]
    (definition,) = record.definitions
    start, period = definition["start_step"], definition["period_samples"]
    force = [record.applied[k][1] for k in range(start, start + 3 * period)]
    assert np.ptp(force) > 0.5 * definition["amplitude"]  # the repeated run excited the rig
    assert plant.settings.required_commands == ("torque", "force", "v1a", "v2a")
