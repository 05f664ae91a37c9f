#!/usr/bin/env bash
# Create .venv at the repo root and install requirements.txt into it; a no-op when up to date.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$root/requirements.txt" | cut -d' ' -f1)"
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
python="${PYTHON:-python3}"
echo "bootstrap: installing dependencies into $venv (a clean clone: about 10 s with uv's cache warm)" >&2
[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
# uv installs the same requirements as pip in a fraction of the time (a clean clone's set-up here: 36 s with
# pip, 9 s with uv and a warm cache, 14 s cold); where uv cannot be had, pip does it. --compile-bytecode:
# uv does not write .pyc files by default (pip does), and where PYTHONDONTWRITEBYTECODE is set nothing ever
# does, so every process compiled numpy, scipy, rclpy and matplotlib anew: 3.3-4.0 s to import the
# controller's modules in such a venv against 1.7 s with them compiled.
if "$venv/bin/python" -m pip install --quiet "uv>=0.13,<1" \
    && "$venv/bin/uv" pip install --quiet --compile-bytecode --python "$venv/bin/python" \
      -r "$root/requirements.txt"; then
  :
else
  echo "bootstrap: uv unavailable or failed; installing with pip" >&2
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r "$root/requirements.txt"
fi
echo "$want" > "$stamp"
