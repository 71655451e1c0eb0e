#!/usr/bin/env bash
# The main job: the paper's slalom. Extra arguments go to 'slalom sim' (a mission file first).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/bootstrap.sh
mkdir -p out
mission="${1:-missions/paper-slalom.yaml}"
shift || true
slalom sim "$mission" --plot out/paper-slalom.png --csv out/paper-slalom.csv "$@"
