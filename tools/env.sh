# Sourced by tools/main.sh and tools/test.sh, or by hand (`source tools/env.sh`): creates or reuses
# the project's virtual environment, installs the pinned dependencies and the project (editable),
# builds the ROS interface package into the venv, and exports the ROS environment.  Re-running is
# cheap: the install is redone only when pyproject.toml, the interface package or the ament layout
# changed.
#
# Sourcing leaves the caller's shell options as they were (no `set -e` here: an interactive shell
# would close on its next failing command); every step checks its own status and the script
# returns non-zero on the first failure.

FLEXHINGE_ROOT=$(cd -P "$(dirname "${BASH_SOURCE[0]}")/.." && pwd) || return 1
FLEXHINGE_VENV=${FLEXHINGE_VENV:-$FLEXHINGE_ROOT/.venv}
export FLEXHINGE_ROOT FLEXHINGE_VENV

_flexhinge_python() {
  local candidate
  for candidate in python3.11 python3; do
    if command -v "$candidate" >/dev/null 2>&1 &&
      "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      echo "$candidate"
      return 0
    fi
  done
  echo "flexhinge needs Python 3.11 (the ROS 2 Jazzy wheels are built for it); none found" >&2
  return 1
}

_flexhinge_stamp() {
  (cd "$FLEXHINGE_ROOT" &&
    find pyproject.toml msg_schemas/flexhinge_msgs ament tools/build_msgs.sh -type f -print0 |
    sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)
}

# pip on these machines warns about every mirror location it does not find; keep real messages.
_flexhinge_pip() {
  "$FLEXHINGE_VENV/bin/python" -m pip --disable-pip-version-check "$@" \
    2> >(grep -v '^WARNING: Location .* is ignored' >&2)
}

_flexhinge_setup() {
  local python stamp_file want
  if [ ! -x "$FLEXHINGE_VENV/bin/python" ]; then
    echo "flexhinge: creating the virtual environment $FLEXHINGE_VENV" >&2
    python=$(_flexhinge_python) || return 1
    "$python" -m venv "$FLEXHINGE_VENV" || return 1
  fi
  stamp_file="$FLEXHINGE_VENV/.flexhinge-install-stamp"
  want=$(_flexhinge_stamp) || return 1
  if [ "$(cat "$stamp_file" 2>/dev/null)" != "$want" ]; then
    echo "flexhinge: installing dependencies and the project into $FLEXHINGE_VENV" >&2
    _flexhinge_pip install -q -e "$FLEXHINGE_ROOT[msgs-build,test]" || return 1
    bash "$FLEXHINGE_ROOT/tools/build_msgs.sh" || return 1
    echo "$want" >"$stamp_file" || return 1
  fi
}

if ! _flexhinge_setup; then
  echo "flexhinge: setting up the environment failed (see above)" >&2
  unset -f _flexhinge_python _flexhinge_stamp _flexhinge_pip _flexhinge_setup
  return 1
fi
unset -f _flexhinge_python _flexhinge_stamp _flexhinge_pip _flexhinge_setup

export PATH="$FLEXHINGE_VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$FLEXHINGE_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# An emulator must never talk to a real rig on the network: discovery stays on this host.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
