#!/usr/bin/env bash
# Build interfaces/coghp_interfaces (the coghp/reach_goal action) with rosidl from the ros-jazzy-* PyPI wheels
# and install it into a venv, where policy_node imports it:
#   scripts/build_interfaces.sh [VENV]     (default .venv; needs requirements-rosidl.txt installed there, cmake, a C/C++ compiler)
# The libraries land in VENV/lib, which the wheels' bootstrapper puts on LD_LIBRARY_PATH, the Python types in
# its site-packages. Skipped when the installed build came from the same sources. With apt's ROS 2, colcon
# builds the package instead (docs/install-apt-ros.md).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="$(cd "${1:-.venv}" && pwd)"
SRC="$PWD/interfaces/coghp_interfaces"
BUILD="$VENV/build/coghp_interfaces"
STAMP="$VENV/share/coghp_interfaces/source.sha256"

digest="$(cd "$SRC" && find . -type f -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$digest" ] \
   && "$VENV/bin/python" -c "from coghp_interfaces.action import ReachGoal" 2>/dev/null; then
  exit 0
fi
for tool in cmake cc c++; do
  command -v "$tool" >/dev/null || { echo "build_interfaces.sh: $tool not found (install cmake, gcc and g++)" >&2; exit 1; }
done
# CMake finds the wheels' packages under the venv prefix; rosidl looks its generators up in the ament index.
export AMENT_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
rm -rf "$BUILD" && mkdir -p "$VENV/build"
cmake -S "$SRC" -B "$BUILD" -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
  -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF >"$BUILD.log" 2>&1 \
  && cmake --build "$BUILD" -j "$(nproc)" >>"$BUILD.log" 2>&1 \
  && cmake --install "$BUILD" >>"$BUILD.log" 2>&1 \
  || { tail -n 40 "$BUILD.log" >&2; echo "build_interfaces.sh: the build failed; full log: $BUILD.log" >&2; exit 1; }
echo "$digest" >"$STAMP"
"$VENV/bin/python" -c "from coghp_interfaces.action import ReachGoal"
