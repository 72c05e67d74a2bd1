"""Deflection scheduling of a damper (flexhinge_control.schedule), without ROS."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.interpolate

from flexhinge_control import damper_params
from flexhinge_control.damper import Damper
from flexhinge_control.schedule import (
    ScheduledDamper,
    ScheduleError,
    ScheduleTable,
    load_schedule,
    validate_scheduled,
    write_schedule,
)
from flexhinge_runtime.params import ParameterError

FS = 2000.0
DEG = (0.0, 2.8, 5.7, 8.5)
W = (91.5, 74.0, 54.0, 41.0)  # the 'model' calibration's parasitic mode, Hz
GM = (52.0, 50.0, 49.0, 48.4)
PPF = dict(law="ppf", parameterisation="normalised", gain_ratio=0.51, zeta_c=0.12, freq_ratio=1.3)


@pytest.fixture
def table_file(tmp_path):
    return write_schedule(tmp_path / "table.json", ScheduleTable(DEG, W, {"ppf": GM}))


def test_table_interpolates_with_pchip_in_the_angle_magnitude_and_clamps():
    table = ScheduleTable(DEG, W, {"ppf": GM})
    for d, w, g in zip(DEG, W, GM, strict=True):
        assert table.at(d, "ppf") == pytest.approx((w, g), rel=1e-12)
        assert table.at(-d, "ppf") == table.at(d, "ppf")  # the hinge is symmetric
    ref = scipy.interpolate.PchipInterpolator(DEG, W)(4.0)
    assert table.at(4.0, "ppf")[0] == pytest.approx(float(ref), rel=1e-12)
    assert table.at(9.7, "ppf") == pytest.approx((W[-1], GM[-1]))  # no extrapolation


def test_file_round_trip_and_one_line_errors(tmp_path, table_file):
    assert load_schedule(table_file) == ScheduleTable(DEG, W, {"ppf": GM})
    bad = json.loads(table_file.read_text())
    bad["omega_par_hz"][2] = -1.0
    (tmp_path / "neg.json").write_text(json.dumps(bad))
    bad.pop("gm")
    (tmp_path / "nogm.json").write_text(json.dumps(bad))
    (tmp_path / "text.json").write_text("deflection_deg = 1")
    cases = {
        "neg.json": "omega_par_hz must be finite and > 0",
        "nogm.json": "the field 'gm' is missing",
        "text.json": "not a JSON schedule file",
        "missing.json": "cannot read",
    }
    for name, words in cases.items():
        with pytest.raises(ScheduleError) as err:
            load_schedule(tmp_path / name)
        message = str(err.value)
        assert message.startswith(str(tmp_path / name)) and words in message, message
        assert "\n" not in message


def test_validation_fills_omega_par_and_gm_from_the_table_at_the_angle(table_file):
    s = validate_scheduled({**PPF, "schedule": str(table_file)}, FS, math.radians(5.7))
    assert (s.settings.omega_par_hz, s.settings.gm) == pytest.approx((54.0, 49.0))
    assert s.settings.effective_omega_c_hz == pytest.approx(1.3 * 54.0)
    rules = {
        "absolute": ({"parameterisation": "absolute"}, "needs parameterisation 'normalised'"),
        "law": ({"law": "rfc"}, "has no gm for law 'rfc'"),
        "file": ({"schedule": "/nonexistent.json"}, "cannot read"),
    }
    for change, words in rules.values():
        with pytest.raises(ParameterError) as err:
            validate_scheduled({**PPF, "schedule": str(table_file), **change}, FS)
        assert err.value.name == "schedule" and words in err.value.reason
    # unscheduled: exactly the damper's own validation
    assert validate_scheduled({**PPF, "gm": 48.4, "omega_par_hz": 41.0}, FS).table is None


def _run(table_file, theta_deg: np.ndarray, u: np.ndarray, **extra):
    scheduled = ScheduledDamper(
        validate_scheduled(
            {**PPF, "schedule": str(table_file), **extra}, FS, math.radians(theta_deg[0])
        )
    )
    y = np.array([scheduled.step(ui, math.radians(t)) for ui, t in zip(u, theta_deg, strict=True)])
    return scheduled, y


def test_a_stroke_is_followed_rate_limited_and_ends_in_the_tuned_damper(table_file):
    n = int(3 * FS)
    k = np.arange(n)
    rng = np.random.default_rng(1)
    u = np.sin(2 * np.pi * 50.0 * k / FS) + 0.2 * rng.standard_normal(n)
    theta = np.where(k < FS / 2, 0.0, 8.5)  # worst case: the angle jumps over the stroke
    scheduled, y = _run(table_file, theta, u)
    assert scheduled.settings.omega_par_hz == pytest.approx(41.0, rel=1e-3)
    assert scheduled.settings.gm == pytest.approx(48.4, rel=1e-3)
    # rate limit 2/s: ln(91.5/41) / 2 = 0.40 s for the whole stroke, in 0.02 s updates
    assert 0.40 * FS / 40 - 1 <= scheduled.update_count <= 0.40 * FS / 40 + 2
    # once there, the output is the damper tuned at 8.5 deg (warm start: same input history)
    fixed = Damper(damper_params.validate({**PPF, "gm": 48.4, "omega_par_hz": 41.0}, FS))
    y_fixed = np.array([fixed.step(ui) for ui in u])
    tail = slice(int(1.5 * FS), n)
    np.testing.assert_allclose(y[tail], y_fixed[tail], rtol=0, atol=2e-3 * np.abs(y_fixed).max())
    # no output step beyond the switching bound: 1.5x the normal sample-to-sample change of the
    # law before and after (the output's size follows the law: PPF gains more at 50 Hz when
    # omega_c comes down from 119 to 53 Hz)
    du = np.abs(np.diff(y))
    steady = max(du[int(0.1 * FS) : int(0.5 * FS)].max(), du[tail].max())
    during = du[int(0.5 * FS) : int(1.2 * FS)].max()
    print(f"during the stroke {during:.3f} V/sample, steady {steady:.3f}")
    assert during <= 1.5 * steady


def test_a_still_stage_causes_no_updates_and_off_is_never_scheduled(table_file):
    n = int(FS)
    rng = np.random.default_rng(2)
    theta = 5.7 + 6e-4 * rng.standard_normal(n)  # encoder-sized noise
    scheduled, _ = _run(table_file, theta, rng.standard_normal(n))
    assert scheduled.update_count <= 1  # the first update may move within the deadband edge
    off, y = _run(table_file, np.linspace(0, 8.5, n), rng.standard_normal(n), law="off")
    assert off.update_count == 0 and off.table is None and not np.any(y)
