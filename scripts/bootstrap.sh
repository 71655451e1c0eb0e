#!/usr/bin/env bash
# Make ./.venv with slalom-companion and its test tools installed; idempotent and quiet when
# nothing changed. Sourced by demo.sh and test.sh, so a fresh machine needs only those.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${SLALOM_VENV:-$root/.venv}"
stamp="$venv/.installed"
if [ ! -x "$venv/bin/python" ]; then
  echo "bootstrap: creating $venv" >&2
  python3 -m venv "$venv"
fi
if [ ! -f "$stamp" ] || [ "$root/pyproject.toml" -nt "$stamp" ]; then
  echo "bootstrap: installing slalom-companion and test tools into $venv (once)" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$root[test]" >&2
  touch "$stamp"
fi
export PATH="$venv/bin:$PATH"
