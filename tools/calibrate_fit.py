#!/usr/bin/env python3
"""Fit the shipped hinge calibrations and write them as commented TOML files.

The calibrations ``flexhinge_plant/calibrations/model.toml`` and ``rig.toml`` are data files a user
can copy and edit; this script is how their numbers were obtained, so they can be regenerated
after changing a design choice below. Per tabulated deflection it solves (1-D root finding, a few
Gauss-Seidel sweeps):

* the F->z1 residue of the parasitic mode so that the peak of the *full* F->z1 response at the
  parasitic resonance equals the thesis figure (Table 2 / Table 5, dB re 1 m/N);
* the strength of the parasitic mode in the piezo pairs so that PPF at the thesis' Table 1 values
  (K = 0.51 gm, zeta_c = 0.12, omega_c = 1.30 omega_par, positive feedback on both leafsprings)
  lowers that peak by the thesis figure: Table 2 (continuous time) for "model", Table 5
  (sampled at 2 kHz, ZOH, one sample computation delay, Tustin controller) for "rig";
* ("model" only) the F->z1 residues of the 0.8 Hz and 8 Hz modes so that the same PPF lowers the
  H2 norm of F->z1 by the Table 2 figure ("rig" reuses the model's low-mode residues: the low-
  frequency F->z1 behaviour of simulation and measurement is alike, thesis figure 18).

The loop analysis is the project's own (the tuner's closed loop and H2, the damper's discrete
law, the gain margin); ``tools/calibrate_check.py`` repeats it independently with python-control.
Everything else (mode set, couplings to the other channels, feed-through, actuator delays) is a
design choice written down in ``DESIGNS`` with its reason. Run::

    .venv/bin/python tools/calibrate_fit.py            # rewrite both files
    .venv/bin/python tools/calibrate_fit.py --dry-run  # print the fitted figures only

then ``tools/calibrate_check.py`` to verify the files independently with python-control.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
from scipy.linalg import eigvals
from scipy.optimize import brentq, minimize_scalar

from flexhinge_control.resonant import discretise, unit_response
from flexhinge_plant.calibration import parse_calibration
from flexhinge_plant.discretise import zoh_state_space
from flexhinge_plant.modal_model import DeflectionModel
from flexhinge_tuning.closed_loop import closed_loop_batch, h2_lyapunov, loop_distance, sub_plant
from flexhinge_tuning.gain_margin import loop_gain_margin
from flexhinge_tuning.verification.crosscheck import damper_block

ROOT = Path(__file__).resolve().parents[1]

ZETA = 0.005  # thesis: 0.5 % modal damping
J_STAGE = 0.05  # kg*m^2, nominal stage + 1 kg brass end mass at ~0.2 m: holding 8.5 deg ~ 0.19 N*m
M_SHAKER = 0.6  # kg, shaker moving mass (thesis appendix A.3)
T_RIG = 1 / 2000  # s, sample period of the rig
PPF = (0.51, 0.12, 1.30)  # thesis Table 1
RFC = (0.67, 0.09, 1.25)

# ------------------------------------------------------------------------------------------------
# Design choices. "g" = the mode's static (DC) contribution to V1a->V1b in V/V; its b*c sign is
# the sign of g (g < 0: non-collocated). "beta" = the mode shape at leafspring B relative to A
# (applied to both b and c, so V2a->V2b sees beta^2 and the cross terms beta).
# ------------------------------------------------------------------------------------------------
DESIGNS: dict[str, dict[str, Any]] = {
    "model": dict(
        description=(
            "The thesis' simulated (SPACAR) hinge with shaker: 5x4 modal model, 0.5 % modal "
            "damping, parasitic z mode 74 / 54 / 41 Hz at 2.8 / 5.7 / 8.5 deg."
        ),
        source=(
            "Thesis Table 2 (parasitic frequency, F->z1 peak, PPF peak and H2 reductions), "
            "figures 2 and 4, appendix A (shaker); undeflected state extrapolated. Fitted by "
            "tools/calibrate_fit.py."
        ),
        deg=[0.0, 2.8, 5.7, 8.5],
        notes=[
            "extrapolated: not published in the thesis; the rig's 0 -> 2.8 deg ratios "
            "(56.4/45.6 Hz, +7.9 dB) applied to the model give 91.5 Hz and -96.4 dB",
            "thesis Table 2",
            "thesis Table 2",
            "thesis Table 2 and figure 4",
        ],
        fpar=[91.5, 74.0, 54.0, 41.0],
        peak=[-96.4, -88.5, -78.2, -72.8],
        ppf_red=[15.5, 16.5, 16.0, 15.3],  # 0 deg: not published, assumed like the others
        h2_red=[0.22, 0.241, 0.251, 0.21],
        sampled_fit=False,
        fnom=[0.80, 0.80, 0.79, 0.78],
        fsh=8.5,  # appendix A: ~8.5 Hz when mounted on the stage (figure 4 reads ~8 Hz)
        nom_share=[0.0, 0.3, 0.45, 0.5],  # share of the 0.8 Hz mode in the low-mode F->z1 H2
        feedthrough=0.02,
        # Piezo sensor / actuator participation ratio c[V1b] / b[V1a], the same transducers for
        # every mode. With the V1a->V1b strength fixed it splits the parasitic mode's cross terms:
        # V1a->z1 ~ 1e-8 m/V static (1.6e-6 m/V at resonance, 8.5 deg) and F->V1b ~ 0.05 V/N
        # static (a few V/N at resonance): sensor volts for shaker newtons, microns for 100 V.
        rho=3e6,
        beta=0.7,
        high=[
            dict(
                name="hinge_torsion",
                f=[168.0, 165.0, 161.0, 156.0],
                g=3e-4,
                doc="torsion of the stacked cross hinges, strained at the piezo bases "
                "(collocated in both pairs)",
            ),
            dict(
                name="leaf_bending",
                f=[245.0, 240.0, 234.0, 228.0],
                g=2e-4,
                doc="second bending of the leafsprings (collocated)",
            ),
            dict(
                name="frame",
                f=380.0,
                g=-2e-4,
                cz1=2e-3,
                doc="frame / base mode seen with opposite sign by the sensor patch "
                "(non-collocated: b*c < 0 in V1a->V1b)",
            ),
        ],
        common=[],
        actuators={
            "M": dict(
                lowpass_hz=1000.0, doc="Escon 50/5 current loop driving the Tecnotion UM3 (~1 kHz)"
            ),
            "F": dict(
                lowpass_hz=1000.0,
                doc="current loop driving the Akribis AVM30-15 voice coil (~1 kHz)",
            ),
            "V1a": dict(
                delay_s=60e-6,
                pade_order=2,
                doc="piezo amplifier and conditioning lag the thesis' simulations "
                "accounted for (60 us, 2nd-order Pade)",
            ),
            "V2a": dict(delay_s=60e-6, pade_order=2, doc="as V1a"),
        },
    ),
    "rig": dict(
        description=(
            "The thesis' hardware as measured: parasitic z mode 56.4 / 45.6 / 36.7 / 30.1 Hz at "
            "0 / 2.8 / 5.7 / 8.5 deg, plus the dynamics the rig showed and the model did not."
        ),
        source=(
            "Thesis Table 5 (parasitic frequency, F->z1 peak, PPF peak reduction on the rig), "
            "figures 11-13 and 15; low-frequency F->z1 residues taken from the 'model' "
            "calibration. Fitted by tools/calibrate_fit.py."
        ),
        deg=[0.0, 2.8, 5.7, 8.5],
        notes=["thesis Table 5"] * 4,
        fpar=[56.4, 45.6, 36.7, 30.1],
        peak=[-102.0, -94.1, -90.7, -85.2],
        ppf_red=[6.0, 13.9, 15.3, 16.8],  # Table 5, on the sampled rig
        h2_red=None,
        sampled_fit=True,
        fnom=[0.80, 0.80, 0.79, 0.78],
        fsh=8.0,  # thesis figure 12: shaker peak at 8 Hz at every deflection
        nom_share=[0.0, 0.3, 0.45, 0.5],
        feedthrough=0.02,
        rho=3e6,
        beta=0.7,
        high=[
            dict(
                name="hinge_torsion",
                f=[153.0, 150.0, 146.0, 141.0],
                g=8e-4,
                doc="as in 'model' but lower and coupling more strongly into the piezo pairs",
            ),
            dict(
                name="leaf_bending",
                f=[219.0, 215.0, 210.0, 204.0],
                g=5e-4,
                doc="as in 'model', stronger",
            ),
            dict(name="frame", f=345.0, g=-3e-4, cz1=2e-3, doc="as in 'model' (non-collocated)"),
        ],
        common=[
            dict(
                name="rig_theta_17hz",
                frequency_hz=17.0,
                damping=0.01,
                b={"M": 0.775},
                c={"theta": 0.775},
                doc="collocated peak in M->theta at 17 Hz (figure 11), independent of the "
                "angle, outside the thesis model (unknown dynamics): M and theta only",
            ),
            dict(
                name="rig_theta_29hz",
                frequency_hz=29.0,
                damping=0.01,
                b={"M": 0.775},
                c={"theta": 0.775},
                doc="as above, 29 Hz",
            ),
            dict(
                name="rig_theta_46hz",
                frequency_hz=46.0,
                damping=0.01,
                b={"M": 0.775},
                c={"theta": 0.775},
                doc="as above, 46 Hz",
            ),
            dict(
                name="piezo_nc_290hz",
                f=290.0,
                g=-6e-4,
                beta=0.4,
                doc="unmodelled non-collocated piezo dynamics (figure 13 / 15 differ from "
                "the simulation at high frequency), stronger in V1a->V1b than V2a->V2b",
            ),
            dict(
                name="piezo_nc_750hz",
                f=750.0,
                g=-1.2e-3,
                beta=0.4,
                doc="as above, 750 Hz: with the sampled rig's extra lag its resonance circle "
                "points at -1 in an RFC loop",
            ),
        ],
        actuators={
            "M": dict(lowpass_hz=800.0, doc="current loop of the UM3 drive (~800 Hz)"),
            "F": dict(lowpass_hz=800.0, doc="current loop of the voice-coil drive (~800 Hz)"),
            "V1a": dict(
                delay_s=150e-6,
                pade_order=2,
                doc="piezo amplifier lag, more than the simulation assumed (thesis: "
                "'more delay present than accounted for'); the 2 kHz sampling and "
                "the one-sample computation delay come on top (plant settings)",
            ),
            "V2a": dict(delay_s=150e-6, pade_order=2, doc="as V1a"),
        },
    ),
}


# ------------------------------------------------------------------------------------------------
# Building the calibration document from the design and the fitted per-deflection values.
# ------------------------------------------------------------------------------------------------
def _piezo_pair(g: float, w: float, rho: float) -> tuple[float, float]:
    """Actuator and sensor participation of a mode with static V1a->V1b gain ``g``.

    Both follow the modal strain at the patch, scaled by the same transducer constants for every
    mode (``c / b = rho`` for collocated modes, ``-rho`` for non-collocated ones).
    """
    b = math.sqrt(abs(g) * w**2 / rho)
    return b, math.copysign(rho * b, g)


def _piezo_mode(hm: dict[str, Any], i: int, rho: float) -> dict[str, Any]:
    f = hm["f"][i] if isinstance(hm["f"], list) else hm["f"]
    b_a, c_a = _piezo_pair(hm["g"], 2 * math.pi * f, rho)
    beta = hm.get("beta", 0.7)
    return dict(
        name=hm["name"],
        frequency_hz=f,
        b={"F": 0.0, "V1a": b_a, "V2a": beta * b_a},
        c={"z1": hm.get("cz1", 0.0), "V1b": c_a, "V2b": beta * c_a},
    )


def _modes(d: dict[str, Any], i: int, x: dict[str, float]) -> list[dict[str, Any]]:
    wp = 2 * math.pi * d["fpar"][i]
    r_f, g = x["rF"], x["gpar"]
    c_z1 = b_f = math.sqrt(r_f)
    b_a, c_a = _piezo_pair(g, wp, d["rho"])
    beta = d["beta"]
    r_nom, r_sh = x["r_nom"], x["r_sh"]
    modes = [
        dict(
            name="nominal",
            frequency_hz=d["fnom"][i],
            b={"M": 1 / math.sqrt(J_STAGE), "F": math.sqrt(r_nom)},
            c={"theta": 1 / math.sqrt(J_STAGE), "z1": math.sqrt(r_nom)},
        ),
        dict(
            name="shaker",
            frequency_hz=d["fsh"],
            b={"F": 1 / math.sqrt(M_SHAKER)},
            c={"z1": r_sh * math.sqrt(M_SHAKER), "z2": 1 / math.sqrt(M_SHAKER)},
        ),
        dict(
            name="parasitic_z",
            frequency_hz=d["fpar"][i],
            b={"F": b_f, "V1a": b_a, "V2a": beta * b_a},
            c={"z1": c_z1, "z2": -0.05 * c_z1, "V1b": c_a, "V2b": beta * c_a},
        ),
    ]
    modes += [_piezo_mode(hm, i, d["rho"]) for hm in d["high"]]
    return modes


def _common(d: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for cm in d["common"]:
        if "g" in cm:
            out.append(_piezo_mode(cm, 0, d["rho"]))
        else:
            out.append({k: v for k, v in cm.items() if k != "doc"})
    return out


def document(d: dict[str, Any], name: str, xs: Any, only: int | None = None) -> dict[str, Any]:
    """The calibration as a TOML-like dict (``only``: a single deflection, for fitting)."""
    idx = range(len(d["deg"])) if only is None else [only]
    defl = [
        dict(
            deflection_deg=d["deg"][i],
            mode=_modes(d, i, xs[i]),
            feedthrough={"V1b": {"V1a": d["feedthrough"]}, "V2b": {"V2a": d["feedthrough"]}},
        )
        for i in idx
    ]
    act = {k: {kk: vv for kk, vv in v.items() if kk != "doc"} for k, v in d["actuators"].items()}
    return {
        "meta": dict(name=name, modal_damping=ZETA, symmetric=True, parasitic_mode="parasitic_z"),
        "actuator": act,
        "common_mode": _common(d),
        "deflection": defl,
    }


def build(d: dict[str, Any], name: str, xs: Any, only: int | None = None) -> DeflectionModel:
    return DeflectionModel(parse_calibration(document(d, name, xs, only), f"<{name}>"))


# ------------------------------------------------------------------------------------------------
# Loop analysis: the project's own closed loop (flexhinge_tuning.closed_loop), H2, gain margin and
# the damper's discrete law (flexhinge_control.resonant.discretise, the section the damper runs);
# tools/calibrate_check.py repeats it independently with python-control.
# ------------------------------------------------------------------------------------------------
LoopMatrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def continuous_closed_loop(
    model: DeflectionModel, deg: float, law: str, gain: float, zc: float, wc: float
) -> LoopMatrices:
    """F->z1 with identical dampers on both leafsprings, continuous time: (A, B, C, D).

    ``gain = 0`` gives the open loop (the plant plus decoupled controller states).
    """
    sp = sub_plant(*model.matrices(deg))
    a, b, c, d, _ok = closed_loop_batch(sp, law, np.array([gain]), np.array([zc]), np.array([wc]))
    return a[0], b[0][:, None], c[0][None, :], np.array([[d[0]]])


def sampled_closed_loop(
    model: DeflectionModel, deg: float, law: str | None, gain: float, zc: float, wc: float
) -> LoopMatrices:
    """F->z1 of the 2 kHz rig: plant ZOH, the damper's Tustin section (pre-warped at ``wc``)
    followed by one sample of computation delay, on both leafsprings; ``law=None``: open loop."""
    plant = zoh_state_space(model.state_space(deg), T_RIG)
    if law is None:
        sys = plant
    else:
        section = discretise(law, gain, zc, wc / (2 * math.pi), 1 / T_RIG)  # signed: u = C_s y
        ctrl = ct.ss(section.to_control() * ct.tf([1.0], [1.0, 0.0], T_RIG))
        sys = ct.feedback(plant, damper_block(ctrl), sign=+1)
    return sys.A, sys.B[:, [1]], sys.C[[1], :], sys.D[[1], :][:, [1]]


def response(sys4, f, dt=None):
    acl, bcl, ccl, dcl = sys4
    x = np.exp(2j * np.pi * np.asarray(f) * dt) if dt else 2j * np.pi * np.asarray(f)
    ev, v = np.linalg.eig(acl)
    vi = np.linalg.solve(v, bcl)
    cv = ccl @ v
    return np.einsum("k,kn->n", cv[0] * vi[:, 0], 1 / (x[None, :] - ev[:, None])) + dcl[0, 0]


def peak_db(sys4, f0, dt=None, lo=0.5, hi=2.0) -> float:
    f = np.geomspace(lo * f0, hi * f0, 3000)
    mag = np.abs(response(sys4, f, dt))
    i = int(np.argmax(mag))
    res = minimize_scalar(
        lambda x: -abs(response(sys4, [x], dt)[0]),
        bounds=(f[max(i - 1, 0)], f[min(i + 1, len(f) - 1)]),
        method="bounded",
        options={"xatol": 1e-7 * f0},
    )
    return 20 * math.log10(-res.fun)


def h2(sys4) -> float:
    acl, bcl, ccl, _ = sys4
    return h2_lyapunov(acl, bcl[:, 0], ccl[0])


def ppf_figures(model: DeflectionModel, deg: float, sampled: bool) -> tuple[float, float, float]:
    """Open-loop peak (dB), PPF peak reduction (dB), PPF H2 reduction (continuous only)."""
    fp = model.parasitic_frequency_hz(deg)
    wc = PPF[2] * 2 * math.pi * fp
    gm = 1 / model.dc_gain(deg)[3, 2]  # the PPF gain margin (flexhinge_tuning.gain_margin)
    ol = continuous_closed_loop(model, deg, "ppf", 0.0, 0.1, wc)
    pk = peak_db(ol, fp)
    if not sampled:
        cl = continuous_closed_loop(model, deg, "ppf", PPF[0] * gm, PPF[1], wc)
        if np.max(eigvals(cl[0]).real) >= 0:
            raise RuntimeError("PPF closed loop unstable")
        return pk, pk - peak_db(cl, fp), 1 - h2(cl) / h2(ol)
    old = sampled_closed_loop(model, deg, None, 0.0, 0.1, wc)
    cld = sampled_closed_loop(model, deg, "ppf", PPF[0] * gm, PPF[1], wc)
    if np.max(np.abs(eigvals(cld[0]))) >= 1:
        raise RuntimeError("sampled PPF closed loop unstable")
    return pk, peak_db(old, fp, T_RIG) - peak_db(cld, fp, T_RIG), float("nan")


def rfc_gain_margin(model: DeflectionModel, deg: float) -> float:
    """Gain margin of the leafspring-A loop with the RFC shape (flexhinge_tuning.gain_margin)."""
    wc_hz = RFC[2] * model.parasitic_frequency_hz(deg)
    return loop_gain_margin(
        lambda f: model.frequency_response(deg, f)[3, 2],
        "rfc",
        RFC[1],
        wc_hz,
        f_max_hz=2e5,
        n_points=400_000,
    )[0]


def loop_summary(model: DeflectionModel, deg: float) -> dict[str, float]:
    """PPF and RFC at Table 1 values: continuous and sampled (2 kHz, ZOH, 1 sample delay)."""
    fp = model.parasitic_frequency_hz(deg)
    wp = 2 * math.pi * fp
    out: dict[str, float] = {
        "gm": 1 / model.dc_gain(deg)[3, 2],
        "gm_rfc": rfc_gain_margin(model, deg),
    }
    ol = continuous_closed_loop(model, deg, "ppf", 0.0, 0.1, wp)
    pk = peak_db(ol, fp)
    f = np.geomspace(1.0, 2e4, 40_000)
    g11 = model.frequency_response(deg, f)[3, 2]
    for law, par, gm in (("ppf", PPF, out["gm"]), ("rfc", RFC, out["gm_rfc"])):
        wc = par[2] * wp
        cl = continuous_closed_loop(model, deg, law, par[0] * gm, par[1], wc)
        out[f"{law}_cont_max_re"] = float(np.max(eigvals(cl[0]).real))
        # 1/Ms of the leafspring-A loop alone (the law's sign folded in: S = 1/(1 - C_s G))
        cs = par[0] * gm * unit_response(law, par[1], wc, 2 * np.pi * f)
        out[f"{law}_inv_ms"] = float(np.min(loop_distance("a", cs, g11, 0, 0, 0)))
        if out[f"{law}_cont_max_re"] < 0:
            out[f"{law}_red_db"] = pk - peak_db(cl, fp)
            out[f"{law}_h2_red"] = 1 - h2(cl) / h2(ol)
        cld = sampled_closed_loop(model, deg, law, par[0] * gm, par[1], wc)
        out[f"{law}_samp_max_abs_z"] = float(np.max(np.abs(eigvals(cld[0]))))
    return out


def fit(
    d: dict[str, Any], name: str, low_from: list[tuple[float, float]] | None = None, sweeps: int = 5
) -> list[dict[str, float]]:
    xs = []
    for i, deg in enumerate(d["deg"]):
        wp = 2 * math.pi * d["fpar"][i]
        r0 = 10 ** (d["peak"][i] / 20) * 2 * ZETA * wp**2  # single-mode estimate
        x = dict(rF=r0, gpar=5e-4, slow=1.0, r_nom=0.0, r_sh=0.0)

        def figures(upd, i=i, deg=deg, x=x):
            xx = {**x, **upd}
            _set_low(d, i, xx, low_from)
            return ppf_figures(build(d, name, {i: xx}, only=i), deg, d["sampled_fit"])

        for _ in range(sweeps):
            x["rF"] = brentq(
                lambda r, i=i: figures({"rF": r})[0] - d["peak"][i],
                x["rF"] * 0.2,
                x["rF"] * 5,
                xtol=1e-9,
            )
            x["gpar"] = brentq(
                lambda g, i=i: figures({"gpar": g})[1] - d["ppf_red"][i], 1e-5, 2e-2, xtol=1e-10
            )
            if low_from is None:
                x["slow"] = brentq(
                    lambda s, i=i: figures({"slow": s})[2] - d["h2_red"][i], 0.0, 20.0, xtol=1e-8
                )
        _set_low(d, i, x, low_from)
        xs.append(x)
        print(f"  {name} {deg:4} deg: {figures({})}", flush=True)
    return xs


def _set_low(d, i, x, low_from) -> None:
    """Low-mode F->z1 residues: from the H2 share 'slow' (model) or copied (rig)."""
    if low_from is not None:
        x["r_nom"], x["r_sh"] = low_from[i]
        return
    wp = 2 * math.pi * d["fpar"][i]
    h2par2 = x["rF"] ** 2 / (4 * ZETA * wp**3)  # H2^2 of the parasitic mode alone
    share = d["nom_share"][i]
    wn, ws = 2 * math.pi * d["fnom"][i], 2 * math.pi * d["fsh"]
    s = max(x["slow"], 0.0)
    x["r_nom"] = math.sqrt(s * share * h2par2 * 4 * ZETA * wn**3)
    x["r_sh"] = math.sqrt(s * (1 - share) * h2par2 * 4 * ZETA * ws**3)


# ------------------------------------------------------------------------------------------------
# Writing the TOML file with physical-meaning comments.
# ------------------------------------------------------------------------------------------------
HEADER = """\
# flexhinge calibration "{name}".
{description}
#
# Generated by tools/calibrate_fit.py from the design choices written there; copy and edit freely
# (flexhinge_plant.calibration validates every field and names the one that is wrong).
# Check the figures with: .venv/bin/python tools/calibrate_check.py {name}
#
# Source:
{source}
#
# Units. Inputs: M = torque on the nominal stage [N*m], F = shaker force [N], V1a / V2a = piezo
# actuator voltages on leafspring A / B [V]. Outputs: theta = nominal angle [rad], z1 = end
# effector out-of-plane displacement [m], z2 = shaker moving mass [m], V1b / V2b = piezo sensor
# voltages [V].
#
# Model. At each tabulated deflection every mode contributes  c b^T / (s^2 + 2 zeta w s + w^2),
# w = 2 pi frequency_hz, to the 5x4 transfer matrix; b (one gain per input) and c (one per output)
# are mass-normalised modal participations, so b[F]*c[z1]/w^2 is the mode's static F->z1
# compliance (m/N) and b[V1a]*c[V1b]/w^2 its static V1a->V1b gain (V/V). A gain left out is 0.
# "feedthrough" is the direct term D (the piezo pairs' electrical/strain feed-through, V/V).
# Every input then passes through its actuator channel (low-pass and Pade delay, [actuator.*]).
# Between tabulated deflections every parameter is interpolated with PCHIP in the deflection;
# symmetric = true mirrors the table (the model at -theta equals the model at +theta, an even
# function, smooth through 0). The mode set and order must be the same at every deflection.
#
# Physical scale: stage inertia {J:g} kg*m^2 (1 kg brass end mass at ~0.2 m plus the shuttle), so
# holding 8.5 deg needs ~{hold:.2f} N*m; shaker moving mass {m2:g} kg (appendix A.3).
#
{figures}
"""


def _num(v: float) -> str:
    if v == 0:
        return "0.0"
    txt = f"{v:.6g}"
    return txt if any(ch in txt for ch in ".einf") else txt + ".0"


def _inline(tab: dict[str, float]) -> str:
    return "{ " + ", ".join(f"{k} = {_num(v)}" for k, v in tab.items() if v != 0.0) + " }"


def _mode_lines(mode: dict[str, Any], doc: str | None, header: str) -> list[str]:
    lines = [""]
    if doc:
        lines += [f"# {line}" for line in _wrap(doc)]
    lines.append(header)
    lines.append(f'name = "{mode["name"]}"')
    lines.append(f"frequency_hz = {_num(mode['frequency_hz'])}")
    if "damping" in mode:
        lines.append(f"damping = {_num(mode['damping'])}")
    lines.append(f"b = {_inline(mode['b'])}")
    lines.append(f"c = {_inline(mode['c'])}")
    return lines


def _wrap(text: str, width: int = 96) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width)


MODE_DOCS = {
    "nominal": "Nominal rotation of the hinge (~0.8 Hz, thesis figure 4): M->theta dominant. "
    "Deflected, the end effector also moves in z, so it appears in F->z1 "
    "(b[F]*c[z1] grows with the deflection; 0 when undeflected). No piezo coupling "
    "(the patches sit where the nominal strain is low).",
    "shaker": "Shaker guide (two-leaf straight guide, appendix A): F->z2 dominant "
    "(b[F] = c[z2] = 1/sqrt(0.6 kg)); its reaction on the stage puts it in F->z1.",
    "parasitic_z": "The parasitic out-of-plane z translation of the end effector (thesis "
    "figure 3), the mode of interest: F->z1 peak at the Table value; seen by both "
    "piezo pairs, by leafspring B less than A (mode shape 0.7 of A's at B: "
    "V2a->V2b about half of V1a->V1b); not observable in M->theta.",
}


def write_toml(d: dict[str, Any], name: str, xs: list[dict[str, float]], figures: str) -> str:
    doc = document(d, name, xs)
    hold = (8.5 * math.pi / 180) * J_STAGE * (2 * math.pi * d["fnom"][-1]) ** 2
    wrapped = {k: "\n".join("# " + ln for ln in _wrap(d[k])) for k in ("description", "source")}
    out = [
        HEADER.format(
            name=name, **wrapped, J=J_STAGE, hold=hold, m2=M_SHAKER, figures=figures
        ).rstrip("\n")
    ]
    out += [
        "",
        "[meta]",
        f'name = "{name}"',
        f'description = "{d["description"]}"',
        f'source = "{d["source"]}"',
        "modal_damping = 0.005  # default damping ratio of every mode (thesis: 0.5 %)",
        "symmetric = true  # the model at -theta equals the model at +theta",
        'parasitic_mode = "parasitic_z"  # the mode of interest (omega_par)',
        "",
    ]
    out += [
        "# " + ln
        for ln in _wrap(
            "Actuator channels: command -> what reaches the structure. lowpass_hz (0 = none), "
            "lowpass_order 1|2, lowpass_damping (order 2), delay_s (0 = none) approximated by a "
            "Pade of pade_order. Some lag is needed: without it an RFC loop on a collocated pair "
            "has an infinite gain margin."
        )
    ]
    for inp, ch in d["actuators"].items():
        out += [f"# {ln}" for ln in _wrap(f"{inp}: {ch['doc']}")]
        out.append(f"[actuator.{inp}]")
        for k, v in ch.items():
            if k != "doc":
                out.append(f"{k} = {v if isinstance(v, int) else _num(v)}")
    docs = dict(MODE_DOCS)
    for hm in d["high"] + d["common"]:
        docs[hm["name"]] = hm["doc"]
    if doc["common_mode"]:
        out += [
            "",
            "# Modes that do not depend on the deflection (appended after each "
            "deflection's own modes).",
        ]
        for cm in doc["common_mode"]:
            out += _mode_lines(cm, docs.get(cm["name"]), "[[common_mode]]")
    for i, defl in enumerate(doc["deflection"]):
        out += [
            "",
            "# " + "=" * 94,
            "[[deflection]]",
            f"deflection_deg = {_num(defl['deflection_deg'])}",
            f'note = "{d["notes"][i]}"',
            "# Direct feed-through D (output = { input = gain }), V/V.",
            "[deflection.feedthrough]",
        ]
        for o, row in defl["feedthrough"].items():
            out.append(f"{o} = {_inline(row)}")
        for mode in defl["mode"]:
            out += _mode_lines(
                mode, docs.get(mode["name"]) if i == 0 else None, "[[deflection.mode]]"
            )
    return "\n".join(out) + "\n"


def _loop_line(label: str, sm: dict[str, float], law: str) -> str:
    cont = (
        f"peak -{sm[law + '_red_db']:.1f} dB, H2 -{100 * sm[law + '_h2_red']:.1f} %, "
        f"1/Ms(A) {sm[law + '_inv_ms']:.2f}"
        if sm[law + "_cont_max_re"] < 0
        else "UNSTABLE"
    )
    zmax = sm[law + "_samp_max_abs_z"]
    samp = "stable" if zmax < 1 else f"UNSTABLE (max |z| = {zmax:.4f})"
    return f"#     {label}: cont. {cont}; sampled {samp}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dry-run", action="store_true", help="fit and print, write nothing")
    ap.add_argument("--out", type=Path, default=ROOT / "flexhinge_plant" / "calibrations")
    args = ap.parse_args(argv)
    results = {}
    print("fitting 'model' (continuous-time targets, thesis Table 2)")
    results["model"] = fit(DESIGNS["model"], "model")
    low = [(x["r_nom"], x["r_sh"]) for x in results["model"]]
    print("fitting 'rig' (sampled-data targets, thesis Table 5)")
    results["rig"] = fit(DESIGNS["rig"], "rig", low_from=low)
    for name, xs in results.items():
        d = DESIGNS[name]
        lines = [
            "# " + ln
            for ln in _wrap(
                f"Calibration figures ({name}): PPF (positive feedback, K = 0.51 gm, zeta_c 0.12, "
                "omega_c 1.30 omega_par) and RFC (negative feedback, K = 0.67 gm_rfc, zeta_c 0.09, "
                "omega_c 1.25 omega_par), identical controllers on both leafsprings. gm = "
                "1/G_V1a->V1b(0); gm_rfc = gain margin of the leafspring-A loop with the RFC shape "
                "at K = 1; 1/Ms(A) of the leafspring-A loop alone; 'sampled' = 2 kHz, plant ZOH, "
                "controller Tustin prewarped at omega_c, one sample of computation delay. Goals: "
                "on 'model' PPF lowers the F->z1 peak by ~14-18 dB and its H2 norm by ~18-28 % "
                "(thesis Table 2) and RFC is stable in continuous time; on 'rig' sampled RFC is "
                "unstable and PPF stable (thesis: the hardware went unstable with RFC), with the "
                "PPF peak reductions of thesis Table 5."
            )
        ]
        for i, deg in enumerate(d["deg"]):
            model = build(d, name, xs, only=i)
            pk, red, _ = ppf_figures(model, deg, d["sampled_fit"])
            sm = loop_summary(model, deg)
            lines.append(
                f"#   {deg:3.1f} deg: omega_par {d['fpar'][i]:g} Hz, F->z1 peak "
                f"{pk:.2f} dB, gm {sm['gm']:.1f}, gm_rfc {sm['gm_rfc']:.1f}"
            )
            lines.append(
                _loop_line("PPF", sm, "ppf") + (f", peak -{red:.2f} dB" if d["sampled_fit"] else "")
            )
            lines.append(_loop_line("RFC", sm, "rfc"))
        text = write_toml(d, name, xs, "\n".join(lines))
        if args.dry_run:
            print("\n".join(lines))
        else:
            path = args.out / f"{name}.toml"
            path.write_text(text)
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
