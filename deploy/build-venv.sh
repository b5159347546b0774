#!/bin/sh
# Build the linelander wheel from a source tree and install it into a fresh virtual
# environment: the one recipe shared by the Dockerfile's builder stage and
# tests/deploy/test_image_recipe.py (which runs this very script).
#
#   deploy/build-venv.sh SRC_DIR VENV_DIR [EXTRAS]
#
# EXTRAS: empty for the flight image (runtime dependencies only), "sim" for the bench
# image that also runs the fake FCU. PYTHON: the interpreter (default python3).
#
# The wheel is always built the one way the image builds it: in an isolated build
# environment with the [build-system] requirements of pyproject.toml, never with whatever
# setuptools the calling interpreter happens to have.
set -eu
src=$1
venv=$2
extras=${3:-}
python=${PYTHON:-python3}
dist=$(mktemp -d)
trap 'rm -rf "$dist"' EXIT
"$python" -m pip wheel --no-deps --wheel-dir "$dist" "$src" >/dev/null
"$python" -m venv "$venv"
wheel=$(ls "$dist"/linelander-*.whl)
if [ -n "$extras" ]; then
  "$venv/bin/pip" install --no-cache-dir "linelander[$extras] @ file://$wheel"
else
  "$venv/bin/pip" install --no-cache-dir "$wheel"
fi
