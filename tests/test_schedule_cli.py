"""``flexhinge-schedule``: schedule tables from a model, and its one-line errors."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flexhinge_control.schedule import load_schedule
from flexhinge_plant.plant_model import load_model

REPO = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["flexhinge-schedule", *args], capture_output=True, text=True, timeout=120, cwd=REPO
    )


def test_model_table_holds_the_models_mode_and_gain_margins(tmp_path):
    out = tmp_path / "b.json"
    done = _run("--model", "rig", "--leafspring", "b", "--deflections", "0,2.8,8.5", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "3 deflections" in done.stdout
    table = load_schedule(out)
    model = load_model("rig")
    assert table.leafspring == "b" and table.laws() == ("ppf", "rfc")
    for d, w, g in zip(table.deflection_deg, table.omega_par_hz, table.gm["ppf"], strict=True):
        assert w == pytest.approx(model.parasitic_frequency_hz(d), rel=1e-12)
        # PPF: the negative-imaginary bound 1/G(0) of the V2a -> V2b pair
        assert g == pytest.approx(1.0 / model.dc_gain(d)[4, 3], rel=1e-9)
    # RFC's margin is set at high frequency by the actuator channel: finite and different
    assert all(np.isfinite(table.gm["rfc"])) and table.gm["rfc"] != table.gm["ppf"]
    assert json.loads(out.read_text())["law_parameters"]["rfc"] == {
        "zeta_c": 0.255,
        "freq_ratio": 2.0,
    }


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--bags", "bags/example_ident"), "no chirp on V1a"),
        (("--bags", "/nonexistent_bag"), "/nonexistent_bag"),
        (("--model", "/nonexistent.toml"), "/nonexistent.toml"),
        (("--model", "rig", "--deflections", "1,x"), "--deflections"),
    ],
)
def test_bad_input_gets_one_line(tmp_path, args, words):
    out = tmp_path / "t.json"
    done = _run(*args, "-o", str(out))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines and words in lines[-1] and "Traceback" not in done.stderr, done.stderr
    assert not out.exists()
