"""Reference values of the thesis (Tables 1, 2, 4 and 5), for the reports' side-by-side columns."""

from __future__ import annotations

__all__ = [
    "BASES",
    "CALIBRATION_TARGETS",
    "DEFLECTIONS_DEG",
    "TABLE_1",
    "TABLE_2",
    "TABLE_4",
    "TABLE_5",
    "basis",
]

DEFLECTIONS_DEG: tuple[float, ...] = (2.8, 5.7, 8.5)
"""Deflections of the thesis' grid searches."""

TABLE_1: dict[str, tuple[float, float, float]] = {
    "ppf": (0.51, 0.12, 1.30),
    "rfc": (0.67, 0.09, 1.25),
}
"""Optimally tuned normalised parameters ``(K/gm, zeta_c, omega_c/omega_par)``."""

TABLE_2: dict[str, dict[float, dict[str, float]]] = {
    "ppf": {
        2.8: {
            "omega_par_hz": 74.0,
            "open_loop_db": -88.5,
            "h2_reduction_pct": 24.1,
            "peak_reduction_db": 16.5,
        },
        5.7: {
            "omega_par_hz": 54.0,
            "open_loop_db": -78.2,
            "h2_reduction_pct": 25.1,
            "peak_reduction_db": 16.0,
        },
        8.5: {
            "omega_par_hz": 41.0,
            "open_loop_db": -72.8,
            "h2_reduction_pct": 21.0,
            "peak_reduction_db": 15.3,
        },
    },
    "rfc": {
        2.8: {
            "omega_par_hz": 74.0,
            "open_loop_db": -88.5,
            "h2_reduction_pct": 24.2,
            "peak_reduction_db": 15.5,
        },
        5.7: {
            "omega_par_hz": 54.0,
            "open_loop_db": -78.2,
            "h2_reduction_pct": 26.1,
            "peak_reduction_db": 15.5,
        },
        8.5: {
            "omega_par_hz": 41.0,
            "open_loop_db": -72.8,
            "h2_reduction_pct": 22.4,
            "peak_reduction_db": 14.8,
        },
    },
}
"""Simulated effects of the optimally tuned controllers on F -> z1."""

TABLE_4: dict[str, tuple[tuple[str, tuple[float, float, float]], ...]] = {
    "ppf": (
        ("frequency +", (0.51, 0.12, 1.58)),
        ("frequency -", (0.51, 0.12, 1.05)),
        ("gain/damping -", (0.35, 0.09, 1.30)),
        ("gain/damping +", (0.65, 0.23, 1.30)),
    ),
    "rfc": (
        ("frequency +", (0.67, 0.09, 1.39)),
        ("frequency -", (0.67, 0.09, 1.15)),
        ("gain/damping -", (0.44, 0.07, 1.25)),
        ("gain/damping +", (0.88, 0.12, 1.25)),
    ),
}
"""Parameter variations around the optimum (labelled), normalised."""

TABLE_5: dict[float, dict[str, float]] = {
    0.0: {"omega_par_hz": 56.4, "open_loop_db": -102.0, "peak_reduction_db": 6.0},
    2.8: {"omega_par_hz": 45.6, "open_loop_db": -94.1, "peak_reduction_db": 13.9},
    5.7: {"omega_par_hz": 36.7, "open_loop_db": -90.7, "peak_reduction_db": 15.3},
    8.5: {"omega_par_hz": 30.1, "open_loop_db": -85.2, "peak_reduction_db": 16.8},
}
"""Measured effects of the optimally tuned PPF on the rig."""

CALIBRATION_TARGETS: dict[str, frozenset[tuple[str, str, str]]] = {
    "model": frozenset(
        {("table_2", law, q) for law in ("ppf", "rfc") for q in ("omega_par_hz", "open_loop_db")}
        | {("table_2", "ppf", "h2_reduction_pct"), ("table_2", "ppf", "peak_reduction_db")}
    ),
    "rig": frozenset(
        {("table_5", "ppf", q) for q in ("omega_par_hz", "open_loop_db", "peak_reduction_db")}
    ),
}
"""The thesis figures each shipped calibration was fitted to (``tools/calibrate_fit.py``).

Keyed by calibration; each entry is ``(table, law, quantity)``. ``model`` was fitted so that its
parasitic frequencies and open-loop F -> z1 peaks are Table 2's and PPF at the Table 1 point gives
Table 2's peak and H2 reductions; ``rig`` so that its frequencies and peaks are Table 5's and PPF at
the Table 1 point, sampled at 2 kHz, gives Table 5's reductions. A comparison of one of these with
the thesis shows the calibration, not agreement."""

BASES = ("fitted", "predicted")


def basis(table: str, law: str, quantity: str, calibration: str) -> str:
    """Whether a comparison with the thesis is a calibration target or a prediction.

    Parameters
    ----------
    table : str
        ``"table_1"``, ``"table_2"``, ``"table_4"`` or ``"table_5"``.
    law : str
        The damping law of the compared row (``"ppf"``, ``"rfc"``, ...).
    quantity : str
        The compared figure, e.g. ``"peak_reduction_db"``.
    calibration : str
        The calibration the emulator's figure was obtained on (``"model"``, ``"rig"``, or the
        name of a user's model, which was fitted to nothing of the thesis).

    Returns
    -------
    str
        ``"fitted"`` if the calibration was fitted to exactly this figure, else ``"predicted"``.
    """
    targets = CALIBRATION_TARGETS.get(calibration, frozenset())
    return "fitted" if (table, law, quantity) in targets else "predicted"
