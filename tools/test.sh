#!/usr/bin/env bash
# The whole test suite, on a fresh machine included: sets the environment up first.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh" || exit 1
cd "$FLEXHINGE_ROOT"
# Two pytest-xdist workers (this machine's two cores), a ROS domain each (tests/conftest.py), a
# test file per worker at a time; arguments given override these (-n 0: a single process).
exec python -m pytest -n 2 --dist loadfile "$@"
