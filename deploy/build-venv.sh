#!/bin/sh
# Build the linelander wheel from a source tree and install it into a fresh virtual
# environment: the one recipe shared by the Dockerfile's builder stage and
# tests/deploy/test_image_recipe.py (which runs this very script).
#
#   deploy/build-venv.sh SRC_DIR VENV_DIR [EXTRAS]
#
# EXTRAS: empty for the flight image (runtime dependencies only), "sim" for the bench
# image that also runs the fake FCU.
set -eu
src=$1
venv=$2
extras=${3:-}
python=${PYTHON:-python3}
dist=$(mktemp -d)
"$python" -m pip wheel --no-deps --no-build-isolation --wheel-dir "$dist" "$src" >/dev/null \
  || "$python" -m pip wheel --no-deps --wheel-dir "$dist" "$src" >/dev/null
"$python" -m venv "$venv"
wheel=$(ls "$dist"/linelander-*.whl)
if [ -n "$extras" ]; then
  "$venv/bin/pip" install --no-cache-dir "linelander[$extras] @ file://$wheel"
else
  "$venv/bin/pip" install --no-cache-dir "$wheel"
fi
rm -rf "$dist"
