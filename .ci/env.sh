#!/usr/bin/env bash
# Source this file: it creates (once) the project's virtual environment in .venv with a
# Python >= 3.12 found on this machine, installs the package with its test and docs extras, and
# exports VENV_PY. Re-running it on an existing, complete environment costs nothing.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"

_py_ok() {  # usage: _py_ok EXE -> 0 if EXE runs and is CPython >= 3.12 with venv
  [ -n "$1" ] && "$1" -c 'import sys, venv; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1
}

find_python() {
  local c
  # An explicit choice wins; then names on PATH; then pyenv installs; then system paths.
  for c in "${PYTHON:-}" python3.13 python3.12 python3 \
           $(ls -d "$HOME"/.pyenv/versions/3.1[2-9]*/bin/python3 2>/dev/null | sort -rV) \
           /usr/bin/python3.13 /usr/bin/python3.12 /usr/local/bin/python3.13 /usr/local/bin/python3.12; do
    if _py_ok "$c"; then command -v "$c" || echo "$c"; return 0; fi
  done
  return 1
}

if [ ! -x "$VENV/bin/python" ] || [ ! -f "$VENV/.installed" ]; then
  PY="$(find_python)" || {
    echo "error: no Python >= 3.12 found (tried \$PYTHON, python3.13, python3.12, python3," \
         "~/.pyenv/versions/3.12+, /usr/bin/python3.1[23]). Install one or set PYTHON=/path/to/python3.12." >&2
    exit 1; }
  echo "[env] creating $VENV with $PY ($("$PY" --version))"
  rm -rf "$VENV"
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -e "$ROOT[test,docs]"
  touch "$VENV/.installed"
fi
export VENV_PY="$VENV/bin/python"
export PATH="$VENV/bin:$PATH"
