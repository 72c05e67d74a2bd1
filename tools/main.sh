#!/usr/bin/env bash
# The main job: the thesis experiment end to end on the emulated rig (built-in default models),
# into out/ (or the folder given as first argument): model summary and Bode plot, then bring-up,
# identification, tuning, closed-loop identification and the report; then two held-out checks
# of models fitted to the run's own open-loop bags (fit at 0 and 8.5 deg, predict 2.8 and 5.7;
# fit at 2.8 and 8.5 deg, predict 0 and 5.7), added to the report.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh" || exit 1
cd "$FLEXHINGE_ROOT"
out="${1:-out}"
flexhinge-model-summary --out "$out"
flexhinge-experiment --out "$out"
exec flexhinge-fit "$out/bags/open_loop_F" "$out/bags/open_loop_V1a" "$out/bags/open_loop_V2a" \
  "$out/bags/open_loop_M" --hold-out 2.8,5.7 --hold-out 0,5.7 --report "$out"
