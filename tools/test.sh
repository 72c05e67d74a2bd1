#!/usr/bin/env bash
# The whole test suite, on a fresh machine included: sets the environment up first.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh" || exit 1
cd "$FLEXHINGE_ROOT"
exec python -m pytest "$@"
