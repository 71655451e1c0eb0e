#!/usr/bin/env bash
# The main job: the paper's slalom flown by the companion against the built-in SITL boat over
# UDP (two processes), ending with the summary and the plot. Arguments go to 'slalom demo'
# (a mission file, --autopilot px4, --speedup N, --lockstep, --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/bootstrap.sh
slalom demo "$@"
