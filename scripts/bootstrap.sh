#!/usr/bin/env bash
# Create .venv with pinned dependencies and the four packages (editable). Idempotent: when the
# pins and package metadata have not changed since the last successful run it returns at once.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
STAMP=$VENV/.bootstrap-stamp
PY=${PYTHON:-python3}
# Never inherit the ROS wheels' bootstrap marker from another venv (shared/docs/ros2-here.md).
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
want=$(cat requirements.txt ros_ws/src/*/setup.py ros_ws/src/*/package.xml scripts/bootstrap.sh | sha256sum | cut -d' ' -f1)
if [ -x "$VENV/bin/python" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
  exit 0
fi
echo "bootstrap: creating $VENV and installing pinned dependencies (about 2 minutes the first time)"
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt
for pkg in wpmec_msgs_py wpmec_sim wpmec_scheduler wpmec_bringup; do
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps -e "ros_ws/src/$pkg"
done
"$VENV/bin/python" -c "import rclpy, torch, numpy, mcap, wpmec_sim, wpmec_scheduler, wpmec_msgs_py, wpmec_bringup" \
  || { echo "bootstrap: import check failed" >&2; exit 1; }
# Byte-compile the packages once: this environment may set PYTHONDONTWRITEBYTECODE, and then
# every node process would compile the sources again at start (physics alone ~135 ms).
"$VENV/bin/python" -m compileall -q ros_ws/src > /dev/null
echo "$want" > "$STAMP"
echo "bootstrap: ready ($VENV)"
