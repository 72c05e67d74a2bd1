#!/usr/bin/env python3
"""Print the calibration figures of the shipped (or given) hinge calibrations.

Independent of the fitting script (tools/calibrate_fit.py): everything here goes through
python-control on ``DeflectionModel.state_space()`` (poles, frequency responses, feedback,
sampling), except the H2 norm, which is computed by a Lyapunov equation on the closed loop and
cross-checked by integrating |H(jw)|^2 (python-control's ``norm`` is unreliable for such lightly
damped loops, docs/architecture.md, "Tuning").

Per tabulated deflection it prints: the parasitic frequency (from the poles), the F->z1 peak, and
for PPF (positive feedback, K = 0.51 gm, zeta_c = 0.12, omega_c = 1.30 omega_par) and RFC
(negative feedback, K = 0.67 gm_rfc, zeta_c = 0.09, omega_c = 1.25 omega_par), identical
controllers on both leafsprings: continuous-time stability, F->z1 peak and H2 reductions, and
stability when sampled at 2 kHz (plant ZOH, controller Tustin prewarped at omega_c, one sample of
computation delay). gm = 1/G_V1a->V1b(0); gm_rfc = smallest gain margin of the leafspring-A loop
with the RFC shape at K = 1. For "rig" it also closes RFC with the gain margin taken on "model"
(tuned on the model, applied to the hardware, as in the thesis).

Usage: ``.venv/bin/python tools/calibrate_check.py [model] [rig] [path.toml ...]``
"""

from __future__ import annotations

import argparse
import math
import warnings

import control as ct
import numpy as np
from scipy.integrate import trapezoid
from scipy.optimize import minimize_scalar

from flexhinge_plant.modal_model import DeflectionModel

T = 1 / 2000
PPF = (0.51, 0.12, 1.30)
RFC = (0.67, 0.09, 1.25)
GOALS = {"ppf_peak_db": (14.0, 18.0), "ppf_h2_pct": (18.0, 28.0)}


def controller(law: str, k: float, zc: float, wc: float) -> ct.TransferFunction:
    num = [k * wc**2] if law == "ppf" else [k, 0.0, 0.0]
    return ct.tf(num, [1.0, 2 * zc * wc, wc**2])


def damper_matrix(c, dt: float | None = None) -> ct.StateSpace:
    """4x5 feedback block: V1b -> V1a and V2b -> V2a through identical controllers ``c``."""
    one = ct.ss(c)
    n = one.nstates
    a = np.kron(np.eye(2), one.A)
    b = np.zeros((2 * n, 5))
    cm = np.zeros((4, 2 * n))
    d = np.zeros((4, 5))
    for leg in range(2):
        b[leg * n : (leg + 1) * n, 3 + leg] = one.B[:, 0]
        cm[2 + leg, leg * n : (leg + 1) * n] = one.C[0]
        d[2 + leg, 3 + leg] = one.D[0, 0]
    return ct.ss(a, b, cm, d, dt) if dt else ct.ss(a, b, cm, d)


def close(plant: ct.StateSpace, c, sign: int, dt: float | None = None) -> ct.StateSpace:
    return ct.feedback(plant, damper_matrix(c, dt), sign=sign)


def f_to_z1(sys: ct.StateSpace) -> ct.StateSpace:
    return ct.ss(sys.A, sys.B[:, [1]], sys.C[[1], :], sys.D[[1], [1]], sys.dt)


def peak(sys: ct.StateSpace, f0: float) -> float:
    """Largest |F->z1| in [0.5, 2] f0 (dB): dense grid, then a bounded optimiser."""
    f = np.geomspace(0.5 * f0, 2.0 * f0, 1500)
    mag = np.abs(ct.frequency_response(sys, 2 * np.pi * f).complex).ravel()
    i = int(np.argmax(mag))

    def neg(x: float) -> float:
        s = np.exp(2j * np.pi * x * sys.dt) if sys.isdtime() else 2j * np.pi * x
        return -abs(complex(np.squeeze(sys(s))))

    res = minimize_scalar(
        neg,
        bounds=(f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]),
        method="bounded",
        options={"xatol": 1e-7 * f0},
    )
    return 20 * math.log10(-res.fun)


def h2(sys: ct.StateSpace, cross_check: bool = False) -> tuple[float, float]:
    """H2 norm by Lyapunov; optionally also by integrating |H|^2 (relative difference)."""
    p = ct.lyap(sys.A, sys.B @ sys.B.T)
    lyap = math.sqrt(float((sys.C @ p @ sys.C.T)[0, 0]))
    if not cross_check:
        return lyap, math.nan
    w = np.concatenate([np.linspace(0, 0.05, 50)[:-1], np.geomspace(0.05, 2e5, 40_000)])
    mag2 = np.abs(ct.frequency_response(sys, w).complex).ravel() ** 2
    integral = math.sqrt(trapezoid(mag2, w) / math.pi)
    return lyap, abs(integral - lyap) / lyap


def rfc_gain_margin(plant: ct.StateSpace, wc: float) -> float:
    """Smallest gain margin of V1a->V1b with the RFC shape at K = 1 (from FRD data: the
    polynomial route of ``stability_margins`` is numerically unusable at this order)."""
    w = 2 * np.pi * np.geomspace(1.0, 2e5, 20_000)
    loop = controller("rfc", 1.0, RFC[1], wc) * plant[3, 2]
    data = ct.frequency_response(loop, w).complex.ravel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm = np.atleast_1d(ct.stability_margins(ct.frd(data, w), returnall=True)[0])
    gm = gm[np.isfinite(gm) & (gm > 0)]
    return float(gm.min()) if gm.size else math.inf


def sampled(
    plant: ct.StateSpace, c: ct.TransferFunction, wc: float, sign: int, fpar: float
) -> tuple[float, float]:
    """Largest |pole| of the sampled loop and its F->z1 peak reduction (nan if unstable)."""
    pd = ct.sample_system(plant, T, method="zoh")
    cd = ct.sample_system(c, T, method="tustin", prewarp_frequency=wc) * ct.tf([1], [1, 0], T)
    cl = close(pd, cd, sign, T)
    zmax = float(np.max(np.abs(ct.poles(cl))))
    red = peak(f_to_z1(pd), fpar) - peak(f_to_z1(cl), fpar) if zmax < 1 else math.nan
    return zmax, red


def check(model: DeflectionModel, gm_rfc_from: DeflectionModel | None = None) -> list[str]:
    misses = []
    print(f"\n=== {model.name} ({model.calibration.file})")
    for deg in model.calibration.deflection_deg:
        plant = model.state_space(deg)
        fpar = model.parasitic_frequency_hz(deg)
        poles = ct.poles(plant)
        fp_poles = np.abs(poles[np.argmin(np.abs(np.abs(poles) - 2 * np.pi * fpar))]) / 2 / np.pi
        ol = f_to_z1(plant)
        pk = peak(ol, fpar)
        h2_ol, h2_err = h2(ol, cross_check=True)
        gm = 1 / float(np.real(ct.dcgain(plant[3, 2])))
        wp = 2 * np.pi * fpar
        print(
            f"{deg:4.1f} deg: omega_par {fp_poles:7.3f} Hz (poles), F->z1 peak {pk:8.3f} dB, "
            f"H2 {h2_ol:.4g} (integral check {100 * h2_err:.2f} %), gm {gm:.2f}"
        )
        gm_rfc = rfc_gain_margin(plant, RFC[2] * wp)
        runs = [("PPF", "ppf", PPF, gm, +1), ("RFC", "rfc", RFC, gm_rfc, -1)]
        if gm_rfc_from is not None:
            lo, hi = gm_rfc_from.deflection_range_deg
            other = gm_rfc_from.state_space(min(max(deg, lo), hi))
            wo = 2 * np.pi * gm_rfc_from.parasitic_frequency_hz(min(max(deg, lo), hi))
            runs.append(("RFC*", "rfc", RFC, rfc_gain_margin(other, RFC[2] * wo), -1))
        for label, law, par, g, sign in runs:
            wc = par[2] * wp
            c = controller(law, par[0] * g, par[1], wc)
            cl = close(plant, c, sign)
            re = float(np.max(ct.poles(cl).real))
            zmax, red_s = sampled(plant, c, wc, sign, fpar)
            txt = f"   {label:4} K = {par[0]:.2f} x {g:7.2f}: continuous "
            if re < 0:
                pkc = peak(f_to_z1(cl), fpar)
                h2c, _ = h2(f_to_z1(cl))
                txt += f"stable, peak -{pk - pkc:.2f} dB, H2 -{100 * (1 - h2c / h2_ol):.1f} %"
                if label == "PPF" and model.name == "model" and deg > 0:
                    for key, val in (
                        ("ppf_peak_db", pk - pkc),
                        ("ppf_h2_pct", 100 * (1 - h2c / h2_ol)),
                    ):
                        lo_g, hi_g = GOALS[key]
                        if not lo_g <= val <= hi_g:
                            misses.append(f"{model.name} {deg} deg {key} {val:.2f}")
            else:
                txt += "UNSTABLE"
            txt += (
                f"; sampled 2 kHz: stable, peak -{red_s:.2f} dB"
                if zmax < 1
                else f"; sampled 2 kHz: UNSTABLE, max|z| {zmax:.5f}"
            )
            print(txt)
            if model.name == "model" and law == "rfc" and re >= 0:
                misses.append(f"model {deg} deg RFC continuous unstable")
            if model.name == "rig" and label == "PPF" and zmax >= 1:
                misses.append(f"rig {deg} deg PPF sampled unstable")
            if model.name == "rig" and law == "rfc" and zmax < 1:
                misses.append(f"rig {deg} deg {label} sampled stable")
    if gm_rfc_from is not None:
        print("   (RFC* = gain margin taken on the 'model' calibration at the same deflection)")
    return misses


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibrations", nargs="*", default=["model", "rig"])
    args = ap.parse_args(argv)
    misses: list[str] = []
    for name in args.calibrations:
        model = DeflectionModel.from_file(name)
        ref = DeflectionModel.from_file("model") if model.name == "rig" else None
        misses += check(model, ref)
    print(
        "\ngoals: PPF on 'model' peak -14..-18 dB and H2 -18..-28 % (2.8/5.7/8.5 deg); "
        "RFC stable on 'model' (continuous); on 'rig' sampled PPF stable, RFC unstable"
    )
    print("all goals met" if not misses else "missed: " + "; ".join(misses))
    return 0 if not misses else 1


if __name__ == "__main__":
    raise SystemExit(main())
