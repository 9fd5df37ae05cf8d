#!/usr/bin/env bash
# One-step set-up of a fresh machine for hexapod_ros (called by `make setup`).
#   1. checks the system tools the interface build needs (cmake, ninja, a C/C++ compiler), and
#      installs Debian's chromium for the console's browser tests when it is missing;
#   2. creates .venv with Python 3.11 and installs the pinned requirements.txt
#      (ROS 2 Jazzy from the ros-jazzy-* wheels, numpy, scipy, ruckig, mcap, rosbags, ...);
#   3. rewrites the wheels' foreign CMake include paths (tools/fix_wheel_cmake.py);
#   4. builds and installs the ament_cmake interface package msg_defs/ (hexapod_interfaces)
#      into the venv with cmake + ninja;
#   5. installs this package (editable) so the node executables and `hexapod` are on the venv PATH.
# Every step is skipped when its inputs have not changed (stamp files under .venv/.stamps),
# so a second run takes a second or two.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
venv="${HEXAPOD_VENV:-$root/.venv}"
stamps="$venv/.stamps"
python_bin="${PYTHON:-}"

die() { echo "setup: $*" >&2; exit 1; }
hash_of() { cat "$@" 2>/dev/null | sha256sum | cut -d' ' -f1; }

# -- 1. system tools -----------------------------------------------------------------------
missing=()
command -v cmake >/dev/null 2>&1 || missing+=("cmake")
command -v ninja >/dev/null 2>&1 || missing+=("ninja (Debian/Ubuntu package: ninja-build)")
command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1 || missing+=("a C compiler (gcc)")
command -v c++ >/dev/null 2>&1 || command -v g++ >/dev/null 2>&1 || missing+=("a C++ compiler (g++)")
if [ "${#missing[@]}" -gt 0 ]; then
  die "missing system tools: ${missing[*]}. Install them, e.g. 'apt-get install cmake ninja-build g++', then run 'make setup' again."
fi

# the operator console's browser tests drive Debian's Chromium (Playwright with the system browser,
# nothing downloaded): installed here when missing and this machine can (root with apt-get)
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing Debian's chromium (the console's browser tests; a few minutes, once)" >&2
    ( apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium ) > /tmp/hexapod_apt_chromium.log 2>&1 \
      || { tail -n 20 /tmp/hexapod_apt_chromium.log >&2; die "apt-get install chromium failed (log above)"; }
  else
    echo "setup: WARNING: no chromium; the operator console's browser tests need it: 'sudo apt-get install chromium'" >&2
  fi
fi

# LinuxCNC (the real open motion controller: `hexapod controller-config linuxcnc`, its tests): Debian's
# linuxcnc-uspace, installed here when missing and this machine can (about 35 s and 210 MB, once)
if ! command -v linuxcnc >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing Debian's linuxcnc-uspace (the LinuxCNC configuration's tests; about a minute, once)" >&2
    ( apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends linuxcnc-uspace ) \
      > /tmp/hexapod_apt_linuxcnc.log 2>&1 \
      || { tail -n 20 /tmp/hexapod_apt_linuxcnc.log >&2; die "apt-get install linuxcnc-uspace failed (log above)"; }
  else
    echo "setup: WARNING: no LinuxCNC; its configuration's tests need it: 'sudo apt-get install linuxcnc-uspace'" >&2
  fi
fi

if [ -z "$python_bin" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; raise SystemExit(sys.version_info[:2] != (3, 11))'; then
      python_bin=$cand; break
    fi
  done
fi
[ -n "$python_bin" ] || die "Python 3.11 not found (the ros-jazzy wheels pinned here are for CPython 3.11); set PYTHON=/path/to/python3.11."

# -- 2. venv and pinned requirements -----------------------------------------------------------
if [ ! -x "$venv/bin/python" ]; then
  echo "setup: creating $venv with $python_bin" >&2
  "$python_bin" -m venv "$venv"
fi
mkdir -p "$stamps"
py="$venv/bin/python"
req_hash=$(hash_of "$root/requirements.txt")
if [ "$(cat "$stamps/requirements" 2>/dev/null)" != "$req_hash" ]; then
  echo "setup: installing pinned requirements (about a minute on a new machine)" >&2
  "$py" -m pip install --disable-pip-version-check -q -r "$root/requirements.txt" 2>&1 \
    | grep -v -E "is ignored: it is neither a file nor a directory" || true
  "$py" -c "import rclpy, numpy, scipy, ruckig, mcap, rosbags, catkin_pkg" \
    || die "pip install of requirements.txt did not complete (see the messages above)"
  rm -f "$stamps/cmake_fixed" "$stamps/interfaces"
  echo "$req_hash" > "$stamps/requirements"
fi

# -- 3. foreign include paths in the wheels' CMake exports --------------------------------------
if [ ! -f "$stamps/cmake_fixed" ]; then
  "$py" "$root/tools/fix_wheel_cmake.py" >&2
  touch "$stamps/cmake_fixed"
fi

# -- 4. interface package ---------------------------------------------------------------------
if_hash=$(cd "$root" && find msg_defs -type f | sort | xargs cat | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamps/interfaces" 2>/dev/null)" != "$if_hash" ] \
   || ! "$py" -c "import hexapod_interfaces.srv" >/dev/null 2>&1; then
  echo "setup: building hexapod_interfaces (msg_defs/) into the venv" >&2
  build="$venv/build/hexapod_interfaces"
  rm -rf "$build"; mkdir -p "$build"
  log="$build/build.log"
  if ! ( cd "$build" && PATH="$venv/bin:$PATH" AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" \
        cmake -G Ninja "$root/msg_defs" -DCMAKE_PREFIX_PATH="$venv" -DPython3_EXECUTABLE="$py" \
              -DCMAKE_INSTALL_PREFIX="$venv" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release \
        && PATH="$venv/bin:$PATH" ninja && ninja install ) > "$log" 2>&1; then
    tail -n 40 "$log" >&2
    die "building msg_defs failed; full log in $log"
  fi
  "$py" -c "import hexapod_interfaces.srv" || die "hexapod_interfaces built but does not import"
  echo "$if_hash" > "$stamps/interfaces"
fi

# -- 5. this package --------------------------------------------------------------------------
# Editable install. setup.cfg sends the executables to lib/hexapod_ros (where `ros2 run` looks on a
# real install); they are linked into bin/ as well, and the ament index marker and share/ files are
# put in place, so the venv is an ament prefix like a colcon install space.
pkg_hash=$(hash_of "$root/setup.py" "$root/setup.cfg" "$root/package.xml")
if [ "$(cat "$stamps/package" 2>/dev/null)" != "$pkg_hash" ] || [ ! -x "$venv/bin/hexapod" ]; then
  echo "setup: installing hexapod_ros (editable) into the venv" >&2
  "$py" -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e "$root" 2>&1 \
    | grep -v -E "is ignored: it is neither a file nor a directory" || true
  [ -d "$venv/lib/hexapod_ros" ] || die "installing hexapod_ros did not create $venv/lib/hexapod_ros"
  for exe in "$venv"/lib/hexapod_ros/*; do
    ln -sf "$exe" "$venv/bin/$(basename "$exe")"
  done
  mkdir -p "$venv/share/ament_index/resource_index/packages" "$venv/share/hexapod_ros"
  : > "$venv/share/ament_index/resource_index/packages/hexapod_ros"
  ln -sf "$root/package.xml" "$venv/share/hexapod_ros/package.xml"
  ln -sfn "$root/config" "$venv/share/hexapod_ros/config"
  [ -x "$venv/bin/hexapod" ] || die "installing hexapod_ros did not create $venv/bin/hexapod"
  echo "$pkg_hash" > "$stamps/package"
fi
# -- 6. compiled kernels: numba compiles core/kernels.py once into its on-disk cache, so no node pays
# the compile time (tens of seconds on a small machine) at start-up
k_hash=$(hash_of "$root/hexapod_ros/core/kernels.py" "$root/requirements.txt")
if [ "$(cat "$stamps/kernels" 2>/dev/null)" != "$k_hash" ]; then
  echo "setup: compiling the numba kernels (hexapod_ros/core/kernels.py; about a minute, once)" >&2
  OPENBLAS_NUM_THREADS=1 "$py" -c "from hexapod_ros.core import kernels; kernels.warm_up()" || die "compiling hexapod_ros/core/kernels.py failed"
  echo "$k_hash" > "$stamps/kernels"
fi
# the torsion-free workspace's kernels likewise (`hexapod workspace --torsion-free`, its tests)
w_hash=$(hash_of "$root/hexapod_ros/core/workspace/torsion_free.py" "$root/hexapod_ros/core/workspace/torsion_free_volume.py" "$root/requirements.txt")
if [ "$(cat "$stamps/workspace_kernels" 2>/dev/null)" != "$w_hash" ]; then
  echo "setup: compiling the workspace kernels (hexapod_ros/core/workspace/torsion_free*.py; about 20 s, once)" >&2
  OPENBLAS_NUM_THREADS=1 "$py" -c "from hexapod_ros.core.workspace import torsion_free_volume as t; t.warm_up()" || die "compiling the workspace kernels failed"
  echo "$w_hash" > "$stamps/workspace_kernels"
fi
# -- 7. LinuxCNC's Python modules (linuxcnc, hal: built for the system's Python 3.11, the venv's ABI) linked
# into the venv, alone: the rest of the system's dist-packages stays out of it
lcnc_dist=/usr/lib/python3/dist-packages
if [ -f "$lcnc_dist/hal.py" ]; then
  site=$("$py" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
  for f in "$lcnc_dist"/linuxcnc.cpython-311-*.so "$lcnc_dist"/_hal.cpython-311-*.so "$lcnc_dist/hal.py"; do
    [ -e "$f" ] && ln -sf "$f" "$site/$(basename "$f")"
  done
  "$py" -c "import linuxcnc, hal" || die "LinuxCNC's Python modules do not import into the venv"
fi
echo "setup: ready ($venv)" >&2
