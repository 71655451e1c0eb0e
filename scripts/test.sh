#!/usr/bin/env bash
# The tests: lint, then the whole suite (unit, property-based, doctests, SITL and end-to-end
# MAVLink runs over loopback). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/bootstrap.sh
ruff check .
python -m pytest "$@"
