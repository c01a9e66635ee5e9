#!/usr/bin/env bash
# Install the Debian packages the test suite needs, when they are missing (make test calls this).
#   postgresql                 the store tests start a real PostgreSQL server on 127.0.0.1
#   libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6
#                              offscreen rendering of the MuJoCo arm (EGL, else OSMesa)
#   chromium                   the console tests drive Debian's headless Chromium through
#                              playwright (never `playwright install`)
#   ros-core python3-rospy python3-std-msgs python3-sensor-msgs python3-geometry-msgs
#                              the ROS tests start a rosmaster on 127.0.0.1 and drive the study
#                              over /joy and the arm's topics (ROS 1 from Debian; not on PyPI)
set -euo pipefail
packages=(postgresql libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 chromium
          ros-core python3-rospy python3-std-msgs python3-sensor-msgs python3-geometry-msgs)
missing=()
for package in "${packages[@]}"; do
  dpkg -s "$package" >/dev/null 2>&1 || missing+=("$package")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "make test needs these Debian packages: ${missing[*]} (run as root, or install them)" >&2
  exit 1
fi
echo "installing Debian packages: ${missing[*]}"
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
