#!/usr/bin/env bash
# The whole test suite, on a fresh machine included: sets the environment up first.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh" || exit 1
cd "$FLEXHINGE_ROOT"
# Two pytest-xdist workers (this machine's two cores), a ROS domain each (tests/conftest.py), a
# test file per worker at a time; arguments given override these (-n 0: a single process).
# One BLAS thread per worker: two workers' default two threads each oversubscribe the two cores
# (a fit of the main job's bags: 9.7 s wall, 9.0 s CPU with one thread; 11.1 s, 16.1 s with two).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
exec python -m pytest -n 2 --dist loadfile "$@"
