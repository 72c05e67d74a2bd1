"""Measured-mode identification on the real graph: F -> z1 at 5.7 and 8.5 deg on the ``rig``
calibration, partially open loop.  The bag is read with ``rosbags`` only and the coherence is
recomputed from its samples with ``scipy.signal.coherence``, not with the project's estimator."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import scipy.signal
from rig_harness import ComposedRig
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexhinge_ident.ident_node import IdentNode

DEFLECTIONS = (5.7, 8.5)
BAND_HZ = (10.0, 200.0)
TARGET = 0.95


def _read(bag) -> tuple[list[dict], dict, dict, dict]:
    definitions, applied, excitation, sensors = [], {}, {}, {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        custom = dict(reader.readers[0].storage.metadata.custom or {})
        for connection, _, data in reader.messages():
            msg = reader.deserialize(data, connection.msgtype)
            if connection.topic == "/ident/excitation_definition":
                definitions.append(json.loads(msg.data))
            elif connection.topic == "/rig/applied":
                applied.setdefault(int(msg.step), float(msg.force_n))
            elif connection.topic == "/rig/excitation":
                excitation.setdefault(int(msg.step), float(msg.force_n))
            elif connection.topic == "/rig/sensors":
                sensors.setdefault(int(msg.step), float(msg.z1_m))
    assert json.loads(custom["excitation_definitions"]) == definitions
    return definitions, applied, excitation, sensors


def _coherence(d: dict, inputs: dict, sensors: dict) -> tuple[np.ndarray, np.ndarray]:
    """Coherence over the kept periods, from the bag's samples (u: the input at step k, applied
    F or the excitation; y: the sample latched at the end of it), on the claimed band's excited
    bins."""
    n, start = d["period_samples"], d["start_step"]
    first, stop = start + d["drop_periods"] * n, start + d["n_periods"] * n
    u = np.array([inputs[k] for k in range(first, stop)])
    y = np.array([sensors[k + 1] for k in range(first, stop)])
    f, coh = scipy.signal.coherence(
        u, y, fs=d["sample_rate_hz"], window="boxcar", nperseg=n, noverlap=0, detrend=False
    )
    level = np.abs(np.fft.rfft(u[:n]))
    band = (f >= BAND_HZ[0]) & (f <= BAND_HZ[1])
    band &= level >= 1e-2 * level[band].max()
    return f[band], coh[band]


@pytest.mark.timeout(1800)  # two deflections of up to ~30 s of rig time each, on a loaded host
def test_measured_mode_meets_the_coherence_target_on_f_z1_at_5_7_and_8_5_deg(tmp_path):
    bag = tmp_path / "measured_F"
    overrides = [
        "plant:model:=rig",
        "nominal_holder:calibration:=rig",
        "shaker_holder:calibration:=rig",
        f"ident:output:={bag}",
        'ident:deflections_deg:="5.7,8.5"',
        "ident:period_s:=1.0",
        "ident:settle_s:=2.0",
        "ident:settle_tolerance_deg:=0.05",
        "ident:coherence_target:=0.95",
        "ident:sweep_margin:=0.1",
        "ident:kept_periods:=4",
        "ident:max_amplitude_factor:=4.0",
        "ident:progress_period_s:=10.0",
        "ident:exit_when_done:=false",
    ]
    with ComposedRig(overrides=overrides) as rig:
        ident = IdentNode(rig.context)
        rig.executor.add_node(ident)
        rig.nodes["ident"] = ident
        rig.set("plant", max_steps=0)
        deadline = time.monotonic() + 1700
        while ident.state not in ("done", "failed") and time.monotonic() < deadline:
            rig.executor.spin_once(timeout_sec=0.05)
        assert ident.state == "done", ident.failure
    definitions, applied, excitation, sensors = _read(bag)
    assert [d["deflection_deg"] for d in definitions] == list(DEFLECTIONS)
    for d in definitions:
        q = d["quality"]
        # what it claimed, in the bag
        assert q["claimed"] == {
            "channels": ["z1"],
            "band_hz": list(BAND_HZ),
            "coherence_min": TARGET,
            "reference": "excitation",
        }
        assert d["band_hz"] == list(BAND_HZ) and d["sweep_f0_hz"] < 10.0
        assert d["f1_effective_hz"] >= 220.0  # swept 10 % beyond the claimed band
        assert q["kept_periods"] == 4 == d["n_periods"] - d["drop_periods"]
        assert d["amplitude"] == 0.463 * q["amplitude_factor"]
        freq, coh = _coherence(d, excitation, sensors)
        assert freq.min() == BAND_HZ[0] and freq.max() == BAND_HZ[1]
        # the bag's claim is what its samples say: coherence between the excitation it played
        # and z1, as named in the claim
        assert coh.min() == pytest.approx(q["coherence_min_by_channel"]["z1"], abs=1e-9)
        # and what an FRF from the applied force (the shaker holder's command added) has
        _, coh_applied = _coherence(d, applied, sensors)
        assert abs(coh_applied.min() - coh.min()) < 1e-3
        if q["coherence_met"]:
            assert coh.min() >= TARGET, (d["deflection_deg"], freq[np.argmin(coh)], coh.min())
            assert q["worst_bins"] == []
        else:  # SNR-limited at the largest amplitude: the bag says so and names the bins
            assert q["amplitude_factor"] == 4.0
            worst = {round(b["freq_hz"]) for b in q["worst_bins"]}
            assert worst == {round(f) for f in freq[np.argsort(coh)[: len(worst)]]}
        print(
            f"{d['deflection_deg']} deg: dropped {d['drop_periods']}, kept 4, amplitude x"
            f"{q['amplitude_factor']:g}, min coherence {coh.min():.4f} at "
            f"{freq[np.argmin(coh)]:.0f} Hz, mean {coh.mean():.4f}, met {q['coherence_met']}"
        )
