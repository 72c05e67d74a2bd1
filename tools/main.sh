#!/usr/bin/env bash
# The main job: the thesis experiment end to end on the emulated rig (built-in default models),
# into out/ (or the folder given as first argument): model summary and Bode plot, then bring-up,
# identification, tuning, closed-loop identification and the report.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh" || exit 1
cd "$FLEXHINGE_ROOT"
out="${1:-out}"
flexhinge-model-summary --out "$out"
exec flexhinge-experiment --out "$out"
