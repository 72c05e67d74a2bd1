"""PID stage holders: loop-shaping design and the runtime controller.

The design lives in :mod:`flexhinge_control.pid_design` and the runtime
controller in :mod:`flexhinge_control.pid_runtime`; both are importable from
here.

The thesis holds the nominal stage (crossover ~5 Hz) and the shaker
(~15 Hz) with PID controllers designed by loop shaping.  Here:

* :func:`design_pid` shapes ``C(s) = kp (1 + wi/s) Lead(s) LowPass(s)`` for
  a SISO plant (e.g. ``M -> theta`` or ``F -> z2``): integrator at
  ``integrator_ratio * fc``, a lead centred on the crossover with as much
  phase as the target phase margin needs (or a given amount), a
  second-order roll-off at ``rolloff_ratio * fc``, and ``kp`` such that
  ``|L(j wc)| = 1`` exactly.  Margins are computed by direct evaluation of
  the loop on a dense frequency grid with root refinement
  (:func:`loop_margins`); the closed loop is checked by its poles.
* :class:`PidController` runs the design at a sample rate: Tustin with
  pre-warping at the crossover, so the discrete controller has exactly the
  designed gain and phase at crossover (``control.sample_system`` for the
  lead and roll-off; the integrator ``wi/s`` is kept apart as
  ``(wi / k) (z + 1) / (z - 1)`` for the back-calculation anti-windup), a
  setpoint rate limit and a critically damped setpoint prefilter (ZOH by
  ``scipy.signal.cont2discrete``; 2-DOF: setpoint steps do not kick),
  output saturation with back-calculation anti-windup, and bumpless
  parameter changes (warm start of the new lead/roll-off state from the
  error history, integrator re-initialised so the command is continuous).

Why these defaults.  For a mass line at crossover (the nominal stage above
its 0.8 Hz suspension mode; the shaker above its ~8 Hz guide) the plant
phase is -180 deg, the integrator at ``fc/10`` costs ~6 deg and the roll-off
at ``6 fc`` (zeta 0.7) ~14 deg, so a 35 deg phase margin needs ~55 deg of
lead (``fp/fz`` ~ 10, the classic ``fc/3 .. 3 fc`` lead).  A lead of only
30-40 deg would leave a phase margin of 10-20 deg.
"""

from __future__ import annotations

from flexhinge_control.pid_design import (
    LoopMargins,
    PidDesign,
    controller_tf,
    design_pid,
    loop_margins,
)
from flexhinge_control.pid_runtime import PidController, discretise_pid

__all__ = [
    "LoopMargins",
    "PidController",
    "PidDesign",
    "controller_tf",
    "design_pid",
    "discretise_pid",
    "loop_margins",
]
