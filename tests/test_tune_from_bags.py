"""``flexhinge-tune --bags``: the thesis' tuning on FRFs measured in identification bags.

Three identifications (F, V1a and V2a at 0, 5.7 and 8.5 deg, the session's ``rig_bags``) are
recorded on the emulated rig ('rig' calibration) by the identification node; the command then
tunes PPF at 8.5 deg on those bags alone.  The parasitic frequency it finds in the measured data
is checked against the rig model's own.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from flexhinge_plant.plant_model import load_model

DEG = 8.5


@pytest.fixture(scope="module")
def bag_folder(rig_bags: list[Path]) -> Path:
    """The folder of the session's open-loop bags of the emulated rig (conftest ``rig_bags``)."""
    return rig_bags[0].parent


def _tune(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(Path(sys.executable).parent / "flexhinge-tune"), *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_tune_from_a_folder_of_bags(bag_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "tuning"
    done = _tune(
        "--bags",
        str(bag_folder),
        "--deflections",
        str(DEG),
        "--law",
        "ppf",
        "--grid",
        "7",
        "--no-plots",
        "--out",
        str(out),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    line = next(x for x in done.stdout.splitlines() if x.strip().startswith(f"{DEG:.1f} deg"))
    omega_par = float(re.search(r"omega_par\s+([\d.]+) Hz", line).group(1))
    expected = load_model("rig").parasitic_frequency_hz(DEG)
    assert abs(omega_par - expected) < 1.5, (omega_par, expected)
    h2_reduction = float(re.search(r"H2 -\s*([\d.]+) %", line).group(1))
    assert h2_reduction > 5.0  # PPF tuned on the measured loop damps the measured F -> z1
    report = json.loads((out / "report.json").read_text())
    assert "bags" in json.dumps(report)


def test_tune_from_bags_named_one_by_one(bag_folder: Path, tmp_path: Path) -> None:
    bags = [str(bag_folder / f"open_{n}") for n in ("F", "V1a", "V2a")]
    done = _tune(
        "--bags",
        *bags,
        "--deflections",
        str(DEG),
        "--law",
        "ppf",
        "--grid",
        "5",
        "--no-plots",
        "--out",
        str(tmp_path),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "PPF on 'bags'" in done.stdout


def test_bags_without_an_input_get_one_line(bag_folder: Path, tmp_path: Path) -> None:
    done = _tune(
        "--bags",
        str(bag_folder / "open_F"),
        "--deflections",
        str(DEG),
        "--law",
        "ppf",
        "--out",
        str(tmp_path),
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        f"flexhinge-tune: {DEG:g} deg: no bag excites V1a, V2a (tuning needs F, V1a, V2a)"
    )


def test_rolled_off_rfc_with_its_corner_searched_on_the_bags(
    rig_bags: list[Path], tmp_path: Path
) -> None:
    """``--law rfc_lp --lp-ratio ...`` with the V1a / V2a bags (10-950 Hz) as the loops: the
    corner search writes rolloff.json, with gm from the wide loops and the rig's loop delay;
    a point the Nyquist check calls stable is stable on the sampled rig (pole test)."""
    from flexhinge_fit.prediction import sampled_loop

    out = tmp_path / "tuning"
    done = _tune(
        "--bags",
        *map(str, rig_bags),
        "--loop-bags",
        *map(str, rig_bags[1:]),
        "--deflections",
        str(DEG),
        "--law",
        "rfc_lp",
        "--lp-ratio",
        "2",
        "3",
        "--ms-loop",
        "mimo",
        "--grid",
        "7",
        "--out",
        str(out),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    (line,) = [x for x in done.stdout.splitlines() if x.startswith("RFC_LP at 8.5 deg")]
    chosen = json.loads((out / "rolloff.json").read_text())["8.5"]
    assert [c["lp_ratio"] for c in chosen["candidates"]] == [2.0, 3.0]
    assert f"lp_ratio {chosen['lp_ratio']:g}" in line and "UNSTABLE" not in line
    assert chosen["gm"] > 1.0 and chosen["inv_ms"]["mimo"] >= 0.3
    assert "Nyquist criterion" in done.stdout and "lines 1 Hz apart" in done.stdout
    verdict = sampled_loop(
        load_model("rig"),
        DEG,
        "rfc_lp",
        chosen["gain_ratio"] * chosen["gm"],
        chosen["zeta_c"],
        chosen["freq_ratio"] * chosen["omega_par_hz"],
        omega_lp_hz=chosen["lp_ratio"] * chosen["omega_par_hz"],
    )
    assert verdict.stable
    bad = _tune("--loop-bags", str(rig_bags[1]), "--law", "rfc_lp")
    assert (
        bad.returncode == 2 and bad.stderr.strip() == "flexhinge-tune: --loop-bags goes with --bags"
    )
