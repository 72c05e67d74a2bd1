"""Open-loop identification bags of the emulated rig, recorded once per test session.

The fit (`test_fit.py`) and the tuning on bags (`test_tune_from_bags.py`) work on the same kind of
data: partially open-loop identifications of the ``rig`` calibration, one bag per excited input,
recorded by the real identification node on the real graph.  Recording takes minutes of the
suite, so the session records them once (the ``rig_bags`` fixture of `conftest.py`) and both
files read them.
"""

from __future__ import annotations

from pathlib import Path

#: chirps as short as still give a fit within the tolerances of test_fit.py: the 0.5 %-damped
#: modes need ~3 s of dropped periods to reach their periodic steady state (0.5 s periods and
#: 2 s dropped put the 5.7 deg peak 1.6 dB off)
CHIRPS = (("F", 10.0, 200.0), ("V1a", 10.0, 950.0), ("V2a", 10.0, 950.0))
DEFLECTIONS_DEG = (0.0, 5.7, 8.5)
RIG_ARGS = (
    "-p",
    "plant:model:=rig",
    "-p",
    "nominal_holder:calibration:=rig",
    "-p",
    "shaker_holder:calibration:=rig",
    "-p",
    "plant:max_steps:=0",
)


def _identify(
    session,
    name: str,
    bag: Path,
    input_name: str,
    f0: float,
    f1: float,
    deflections=DEFLECTIONS_DEG,
    loop: str = "partially_open",
):
    """One run at every deflection, by the main job's own identification call."""
    from flexhinge_bringup.experiment import identify

    return identify(
        session,
        name,
        bag,
        input_name=input_name,
        deflections=deflections,
        loop=loop,
        period_s=1.0,
        n_periods=5,
        settle_s=0.5,
        log=lambda text: None,
        measured={"drop_periods": 3, "f0_hz": f0, "f1_hz": f1},
    )


def record_rig_bags(out: Path) -> list[Path]:
    """Record one open-loop identification bag per input of `CHIRPS` into ``out``."""
    from flexhinge_bringup.rig_session import RigSession

    session = RigSession(RIG_ARGS)
    session.spin_in_background()  # the identification node needs the graph running
    bags = []
    try:
        for input_name, f0, f1 in CHIRPS:
            bag = out / f"open_{input_name}"
            _identify(session, f"ident_fit_{input_name.lower()}", bag, input_name, f0, f1)
            bags.append(bag)
    finally:
        session.close()
    return bags


def measure_damped_rig(out: Path, deflection_deg: float, laws: dict) -> dict:
    """Close identical dampers on the running rig and identify F -> z1 in closed loop, as the
    open-loop F bag of `record_rig_bags` (same chirp), once per law.

    ``laws``: law name -> absolute ``(K, zeta_c, omega_c_hz)``.  Returns law -> the closed-loop
    FRF estimate at ``deflection_deg``, or ``None`` where the plant tripped.
    """
    from flexhinge_bringup.rig_session import RigSession
    from flexhinge_tuning.bag_frd import frf_at_each_deflection

    session = RigSession(RIG_ARGS)
    session.spin_in_background()
    fs = session.plant.settings.rig.sample_rate_hz
    measured = {}
    try:
        session.set("nominal_holder", deflection_deg=deflection_deg)
        for law, (gain, zeta_c, omega_c_hz) in laws.items():
            for damper in ("damper_a", "damper_b"):
                session.set(
                    damper,
                    law=law,
                    parameterisation="absolute",
                    gain=gain,
                    zeta_c=zeta_c,
                    omega_c_hz=omega_c_hz,
                )
            _, f0, f1 = CHIRPS[0]
            record = _identify(
                session,
                f"ident_damped_{law}",
                out / f"closed_{law}",
                "F",
                f0,
                f1,
                deflections=(deflection_deg,),
                loop="closed",
            )
            tripped = bool(record.faults or session.plant.fault)
            measured[law] = None if tripped else frf_at_each_deflection(record, fs)[deflection_deg]
            for damper in ("damper_a", "damper_b"):
                session.set(damper, law="off")
            if session.plant.fault:
                session.reset_fault()
    finally:
        session.close()
    return measured
