#!/usr/bin/env bash
# Bootstrap the softarm workspace: .venv (Python 3.12) + pinned requirements + colcon build.
# Called by `make build`. Safe to re-run: every step is skipped when it is already done, and a
# half-finished earlier run (interrupted pip, broken venv, partial colcon build) is repaired.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=$ROOT/.venv
ROS_DISTRO_DIR=${SOFTARM_ROS_DIR:-/opt/ros/jazzy}

log() { printf '[bootstrap] %s\n' "$*"; }

# --- 1. Python 3.12 (ROS 2 Jazzy's ABI is CPython 3.12) ------------------------------------
find_python() {
    local c
    for c in "${PYTHON:-}" python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12 \
             "$(pyenv root 2>/dev/null)"/versions/3.12*/bin/python3.12; do
        [ -n "$c" ] || continue
        if "$c" -c 'import sys, venv; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1; then
            command -v "$c" || echo "$c"; return 0
        fi
    done
    return 1
}

venv_ok() { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1; }

if ! venv_ok; then
    if ! PY=$(find_python); then
        echo "make build: Python 3.12 not found. softarm needs CPython 3.12 with venv (ROS 2 Jazzy's ABI): install it (Debian/Ubuntu: 'apt install python3.12 python3.12-venv') or set PYTHON=/path/to/python3.12." >&2
        exit 1
    fi
    rm -rf "$VENV"
    SYSTEM_SITE=""
    [ -f "$ROS_DISTRO_DIR/setup.bash" ] && SYSTEM_SITE="--system-site-packages"   # see apt's rclpy
    log "creating .venv with $PY $SYSTEM_SITE"
    "$PY" -m venv $SYSTEM_SITE "$VENV"
fi

# --- 2. Pinned requirements (skipped when requirements.txt is unchanged since the last success) --
STAMP=$VENV/.softarm-requirements.sha256
REQ=$ROOT/requirements.txt
if [ -f "$ROS_DISTRO_DIR/setup.bash" ]; then
    # Build against the apt install: its ROS packages replace the ros-jazzy-* wheels.
    REQ_EFFECTIVE=$VENV/requirements-no-ros.txt
    grep -v -E '^(ros-jazzy-|colcon-common-extensions)' "$REQ" > "$REQ_EFFECTIVE"
    MODE="ros:$ROS_DISTRO_DIR"
else
    REQ_EFFECTIVE=$REQ
    MODE=wheels
fi
WANT=$( { sha256sum "$REQ" | cut -d' ' -f1; echo "$MODE"; } | sha256sum | cut -d' ' -f1)
if [ "$(cat "$STAMP" 2>/dev/null)" != "$WANT" ]; then
    log "installing $(grep -c -v -E '^\s*(#|$)' "$REQ_EFFECTIVE") pinned requirements ($MODE)"
    rm -f "$STAMP"
    "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r "$REQ_EFFECTIVE" 2>&1 \
        | grep -v -E "^WARNING: Location '.*' is ignored" || true
    "$VENV/bin/python" -c 'import numpy, scipy, serial, yaml, rosbags, pytest, hypothesis' \
        || { echo "make build: pip install of requirements.txt failed (see above)" >&2; exit 1; }
    echo "$WANT" > "$STAMP"
fi

# --- 3. The wheels' CMake exports name their build machine's Python: point them at ours ------
if [ "$MODE" = wheels ]; then
    "$VENV/bin/python" "$ROOT/scripts/fix_wheel_cmake_paths.py" "$VENV" >/dev/null
fi

# --- 4. colcon build (incremental; symlink-install so Python edits need no rebuild) ----------
# shellcheck disable=SC1091
set +u; source "$ROOT/scripts/env.sh" --no-install; set -u
mkdir -p "$ROOT/build" "$ROOT/log"
exec 9>"$ROOT/build/.softarm-build.lock"
flock 9   # concurrent `make build` runs wait instead of corrupting build/
log "colcon build"
cd "$ROOT"
colcon --log-base log build --symlink-install \
    --base-paths src softarm_msgs softarm_ros softarm_perception softarm_control softarm_drivers softarm_sim \
    --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
    --event-handlers console_cohesion- status- summary+ ${COLCON_ARGS:-} \
    > "$ROOT/log/softarm-colcon.txt" 2>&1 \
    || { tail -40 "$ROOT/log/softarm-colcon.txt" >&2; echo "make build: colcon build failed (full log: log/softarm-colcon.txt)" >&2; exit 1; }
grep -E '^Summary' -A3 "$ROOT/log/softarm-colcon.txt" || true

# --- 5. Compile the simulator's physics steps once (cached; the nodes would do it on first use) --
set +u
source "$ROOT/install/setup.bash"
set -u
python -m softarm_sim.models.precompile > "$ROOT/log/softarm-precompile.txt" 2>&1 \
    || log "WARNING: simulator precompile failed (nodes fall back to the casadi VM): see log/softarm-precompile.txt"
