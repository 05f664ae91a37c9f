#!/usr/bin/env bash
# `scripts/test --compat`: the ROS-free tests on Python 3.12 (the robot's Python) against the versions apt ROS 2
# Jazzy comes with (constraints-apt-jazzy.txt), in a venv of their own (.venv-compat; no ROS in it, so every
# test module that needs ROS is skipped by test/conftest.py, naming the module it missed). Arguments go to
# pytest. Python 3.12 is looked for as $PYTHON312, python3.12 on PATH, then pyenv's and uv's installs.
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
find_python312() {
  local candidate
  for candidate in "${PYTHON312:-}" "$(command -v python3.12 || true)" "$HOME"/.pyenv/versions/3.12*/bin/python3.12 \
      "$HOME"/.local/share/uv/python/cpython-3.12*/bin/python3.12; do
    if [ -n "$candidate" ] && [ -x "$candidate" ] \
        && "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; then
      echo "$candidate"
      return 0
    fi
  done
  return 1
}
python="$(find_python312)" || {
  echo "error: no Python 3.12 found (set PYTHON312, or install one: uv python install 3.12)" >&2
  exit 2
}
venv="$root/.venv-compat"
requirements="$venv/requirements-ros-free.txt"
stamp="$venv/.requirements.sha256"
want="$(cat "$root/requirements.txt" "$root/constraints-apt-jazzy.txt" | sha256sum | cut -d' ' -f1)"
if ! { [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; }; then
  echo "compat: installing requirements.txt without ROS, apt Jazzy's versions pinned, into $venv ($python)" >&2
  rm -rf "$venv"
  "$python" -m venv "$venv" || exit 1
  # Left out: the ROS wheels (ros-jazzy-*) and pinocchio, which the robot has from apt ROS. pip's pin >= 3.4
  # needs numpy >= 2 (its cmeel-boost wheels), so it cannot sit beside apt's numpy 1.26.4 here.
  grep -v -e '^ros-jazzy-' -e '^pin>=' "$root/requirements.txt" > "$requirements"
  { "$venv/bin/python" -m pip install --quiet "uv>=0.13,<1" \
      && "$venv/bin/uv" pip install --quiet --compile-bytecode --python "$venv/bin/python" \
        -r "$requirements" -c "$root/constraints-apt-jazzy.txt"; } || exit 1
  echo "$want" > "$stamp"
fi
unset PYTHONDONTWRITEBYTECODE
cd "$root"
PATH="$venv/bin:$PATH" PYTHONPATH="$root" "$venv/bin/python" -m pytest -m "not live" -n 2 -p no:cacheprovider "$@"
