"""A deflection-scheduled damper on the rig graph (composed, lockstep, 'rig' calibration).

The nominal stage moves 0 -> 8.5 deg and back while a periodic chirp excites F.  At each
deflection the F -> z1 peak (measured: the z1 sensor against the applied force, whole chirp
periods) with the scheduled dampers is compared with dampers tuned for that deflection (the
thesis' Table 1 PPF parameters with that deflection's omega_par and gm) and with fixed dampers
tuned at 8.5 deg.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rig_harness import ComposedRig

from flexhinge_bringup.schedule_cli import table_from_model
from flexhinge_control.schedule import write_schedule
from flexhinge_ident.chirp import ChirpSpec
from flexhinge_plant.plant_model import load_model
from flexhinge_tuning.gain_margin import loop_gain_margin

FS = 2000.0
UP = (0.0, 2.8, 5.7, 8.5)
STROKE = UP + (5.7, 2.8, 0.0)
SETTLE_S, PERIODS = 1.5, 2
CHIRP = ChirpSpec(0.463, "F", "log", 10.0, 200.0, 1.0, 1, 0, FS).period()
PPF = dict(law="ppf", parameterisation="normalised", gain_ratio=0.51, zeta_c=0.12, freq_ratio=1.3)
RIG = [
    "plant:model:=rig",
    "nominal_holder:calibration:=rig",
    "shaker_holder:calibration:=rig",
]


def _excitation(step: int):
    return (0.0, float(CHIRP[step % CHIRP.size]), 0.0, 0.0)


def _peak_db(rig: ComposedRig, start: int, f_par: float) -> float:
    """F -> z1 peak near f_par over the whole chirp periods from ``start``."""
    n = PERIODS * CHIRP.size
    samples = rig.recorder.sample_array()
    applied = rig.recorder.command_array("applied")
    z1 = samples[(samples[:, 0] > start) & (samples[:, 0] <= start + n), 3]
    force = applied[(applied[:, 0] >= start) & (applied[:, 0] < start + n), 2]
    assert z1.size == force.size == n
    spectra = [
        np.fft.rfft(z1.reshape(PERIODS, -1), axis=1),
        np.fft.rfft(force.reshape(PERIODS, -1), axis=1),
    ]
    frf = np.abs(spectra[0].mean(axis=0) / spectra[1].mean(axis=0))
    freq = np.fft.rfftfreq(CHIRP.size, 1 / FS)
    band = (freq > 0.7 * f_par) & (freq < 1.4 * f_par)
    return 20 * math.log10(frf[band].max())


def _stroke(rig: ComposedRig, deflections, per_deflection=None) -> list[float]:
    model = load_model("rig")
    peaks = []
    for deg in deflections:
        rig.set("nominal_holder", deflection_deg=deg)
        if per_deflection:
            for damper in ("damper_a", "damper_b"):
                rig.set(damper, **per_deflection(deg, damper))
        start = rig.plant.step + round(SETTLE_S * FS)
        rig.run_to(start + PERIODS * CHIRP.size + 1)
        assert not rig.plant.fault
        peaks.append(_peak_db(rig, start, model.parasitic_frequency_hz(deg)))
    return peaks


@pytest.mark.timeout(600)
def test_scheduled_damper_follows_the_stroke_as_well_as_dampers_tuned_per_deflection(tmp_path):
    # schedules on the default 0.5 deg grid: 2.8 and 5.7 deg are interpolated
    tables = {
        d: write_schedule(
            tmp_path / f"{d}.json", table_from_model("rig", leafspring=d[-1], laws=("ppf",))
        )
        for d in ("damper_a", "damper_b")
    }
    model = load_model("rig")
    channel = {"damper_a": (3, 2), "damper_b": (4, 3)}

    def tuned_at(deg: float, damper: str) -> dict:
        """Table 1 PPF with omega_par and gm of the model at the deflection."""
        f_par = model.parasitic_frequency_hz(deg)
        out, inp = channel[damper]
        gm, _ = loop_gain_margin(
            lambda f: model.frequency_response(deg, f)[out, inp], "ppf", 0.12, 1.3 * f_par
        )
        return {**PPF, "omega_par_hz": f_par, "gm": float(gm)}

    with ComposedRig(RIG, excitation=_excitation) as rig:
        rig.run_for(0.5)
        tuned = _stroke(rig, UP, tuned_at)  # re-tuned at each deflection
        for damper in ("damper_a", "damper_b"):
            rig.set(damper, **tuned_at(8.5, damper))
        fixed = _stroke(rig, UP[::-1])[::-1]  # tuned at 8.5 deg, kept
        for damper in ("damper_a", "damper_b"):
            rig.set(damper, **PPF, schedule=str(tables[damper]))
        scheduled = _stroke(rig, STROKE)
        updates = rig.node("damper_a").scheduled.update_count
        running = rig.node("damper_a").damper.settings
        v1a = rig.recorder.command_array("v1a")
    print("tuned", tuned, "fixed", fixed, "scheduled", scheduled, "updates", updates)
    # back at 0 deg the running law is the one tuned there
    assert running.omega_par_hz == pytest.approx(model.parasitic_frequency_hz(0.0), rel=2e-3)
    assert updates > 10
    for i, deg in enumerate(UP):
        back = STROKE.index(deg, 3) if deg != 8.5 else i
        for peak in (scheduled[i], scheduled[back]):
            assert abs(peak - tuned[i]) <= 0.5, (deg, peak, tuned[i])
        if deg < 8.5:
            assert scheduled[i] < fixed[i] - 1.0, (deg, scheduled[i], fixed[i])
    assert np.all(np.isfinite(v1a[:, 1]))
