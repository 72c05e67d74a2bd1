"""The support-compliance frequency law: against the thesis' simulated frequencies and numpy."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flexhinge_plant.calibration import ModelFileError, load_calibration
from flexhinge_plant.interpolation import DeflectionTable, SupportComplianceTable
from flexhinge_plant.modal_model import DeflectionModel
from tests.test_plant_calibration import small_toml


def _parasitic(name: str) -> tuple[np.ndarray, np.ndarray]:
    cal = load_calibration(name)
    i = cal.mode_names.index(cal.meta.parasitic_mode)
    degs = np.array(cal.deflection_deg)
    return degs, np.array([d.modes[i].frequency_hz for d in cal.deflections])


def test_two_points_give_the_series_compliance_law() -> None:
    table = SupportComplianceTable([1.0, 9.0], np.array([[60.0], [35.0]]), "t")
    s2 = np.sin(np.radians([1.0, 9.0])) ** 2
    beta, inv0 = np.polyfit(s2, 1.0 / np.array([60.0, 35.0]) ** 2, 1)
    for deg in (0.0, 1.0, 3.3, 6.1, 9.0, -4.0):
        expected = 1.0 / math.sqrt(inv0 + beta * math.sin(math.radians(deg)) ** 2)
        assert table(deg)[0] == pytest.approx(expected, rel=1e-12)
    assert table(-4.0)[0] == table(4.0)[0]
    with pytest.raises(ValueError, match=r"\[-9, 9\] deg"):
        table(9.5)


def test_it_passes_every_tabulated_point_and_stays_between_neighbours() -> None:
    degs, f = _parasitic("rig")
    table = SupportComplianceTable(degs, f[:, None], "rig")
    assert [table(d)[0] for d in degs] == pytest.approx(list(f), rel=1e-12)
    dense = np.array([table(d)[0] for d in np.linspace(0.0, degs[-1], 200)])
    assert np.all(np.diff(dense) <= 1e-9)  # the rig's frequencies fall monotonically


def test_it_predicts_the_thesis_simulated_frequency_that_pchip_misses() -> None:
    """Table 2 of the thesis (its simulation, in the 'model' calibration): 74 / 54 / 41 Hz at
    2.8 / 5.7 / 8.5 deg. From 2.8 and 8.5 deg alone the law predicts 5.7 deg within 0.5 %; the
    plant's PCHIP in the deflection misses by more than 10 %."""
    degs, f = _parasitic("model")
    keep = [list(degs).index(2.8), list(degs).index(8.5)]
    at = list(degs).index(5.7)
    law = SupportComplianceTable(degs[keep], f[keep, None], "model")(5.7)[0]
    pchip = DeflectionTable(degs[keep], f[keep], True, "model")(5.7)
    print(f"5.7 deg: simulated {f[at]} Hz, law {law:.2f} Hz, pchip {pchip:.2f} Hz")
    assert law == pytest.approx(f[at], rel=0.005)
    assert abs(pchip / f[at] - 1) > 0.10


def test_a_calibration_names_its_frequency_law_and_the_model_uses_it(tmp_path: Path) -> None:
    plain = tmp_path / "plain.toml"
    plain.write_text(small_toml())
    law = tmp_path / "law.toml"
    law.write_text(
        small_toml().replace(
            "symmetric = true", 'symmetric = true\nfrequency_law = "support_compliance"'
        )
    )
    assert load_calibration(plain).meta.frequency_law == "pchip"
    a, b = DeflectionModel.from_file(plain), DeflectionModel.from_file(law)
    for deg in (0.0, 2.5, 5.0):  # the tabulated points agree
        assert b.parasitic_frequency_hz(deg) == pytest.approx(a.parasitic_frequency_hz(deg))
    degs, f = (
        (0.0, 2.5, 5.0),
        np.array([[m.frequency_hz for m in d.modes] for d in b.calibration.deflections]),
    )
    expected = SupportComplianceTable(degs, f, "law")(3.7)
    assert b.modes_at(3.7).frequency_hz == pytest.approx(expected, rel=1e-12)
    assert b.modes_at(3.7).b == pytest.approx(a.modes_at(3.7).b)  # only the frequencies change
    assert b.parasitic_frequency_hz(3.7) != pytest.approx(a.parasitic_frequency_hz(3.7), rel=1e-6)


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        ('frequency_law = "cubic"', "must be one of pchip, support_compliance, got 'cubic'"),
        ("frequency_law = 3", "must be a string, got 3"),
    ],
)
def test_a_bad_frequency_law_gets_one_line(tmp_path: Path, change: str, problem: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(small_toml().replace("symmetric = true", f"symmetric = true\n{change}"))
    with pytest.raises(ModelFileError) as info:
        load_calibration(path)
    assert (info.value.field, info.value.problem) == ("meta.frequency_law", problem)


def test_the_law_needs_a_symmetric_calibration(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(
        small_toml().replace(
            "symmetric = true", 'symmetric = false\nfrequency_law = "support_compliance"'
        )
    )
    with pytest.raises(ModelFileError) as info:
        load_calibration(path)
    assert info.value.field == "meta.frequency_law"
    assert "meta.symmetric = true" in info.value.problem
