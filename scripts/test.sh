#!/usr/bin/env bash
# The tests: lint, the type checker, then the whole suite (unit, property-based, doctests, SITL and end-to-end
# MAVLink runs over loopback). Extra arguments go to pytest: -m "not e2e" is the fast subset.
# Two pytest-xdist workers (SLALOM_TEST_WORKERS=0 runs in one process); tests marked with one
# xdist_group run one after another on one worker: the real-time runs whose figures machine
# load can spoil never overlap each other.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/bootstrap.sh
ruff check .
mypy  # companion/ and sitl/ (pyproject.toml): zero errors
python -m pytest -n "${SLALOM_TEST_WORKERS:-2}" --dist loadgroup "$@"
