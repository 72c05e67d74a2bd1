"""Verification helpers of the tuning package: deliberately independent routes, not the tuner.

* :mod:`.crosscheck` -- the tuner's numbers recomputed the straightforward way (python-control
  ``feedback`` of the full model with its own formulation of the laws, ``law_tf``; scipy's
  Lyapunov solver; frequency-domain integration; ``control.stability_margins``), and a brute-force
  grid search.  It repeats the damping laws *on purpose*: a cross-check that used the tuner's
  own law (:mod:`flexhinge_control.resonant`) could not catch an error in it.  The report's
  "Cross-checks of the optimum" table and the tests use it.
* :mod:`.simulate` -- simulated identification records of the ZOH-sampled model (with noise),
  and the exact sampled response they converge to, for tests, benchmarks and examples.

Nothing in the tuner (:mod:`flexhinge_tuning.tuning` and what it imports) depends on these.
"""
