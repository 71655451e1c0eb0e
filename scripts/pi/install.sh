#!/usr/bin/env bash
# Install slalom-companion on a Raspberry Pi (Raspberry Pi OS, Debian 12+), as root:
#   sudo ./scripts/pi/install.sh [MISSION.yaml]
# Makes a 'slalom' system user, a venv in /opt/slalom-companion, the records folder
# /var/lib/slalom-companion, the settings file /etc/default/slalom-companion, the runs folder's
# pruning step and the systemd unit. It does not start the service: check the settings, then
#   sudo systemctl enable --now slalom-companion
set -euo pipefail
[ "$(id -u)" -eq 0 ] || { echo "install.sh: run as root (sudo)" >&2; exit 2; }
src="$(cd "$(dirname "$0")/../.." && pwd)"
mission="${1:-$src/missions/paper-slalom.yaml}"
[ -f "$mission" ] || { echo "install.sh: no mission file $mission" >&2; exit 2; }

apt-get install -y --no-install-recommends python3-venv python3-dev gcc >/dev/null
id slalom >/dev/null 2>&1 || useradd --system --home /var/lib/slalom-companion --groups dialout slalom
python3 -m venv /opt/slalom-companion
/opt/slalom-companion/bin/pip install --quiet --upgrade pip
/opt/slalom-companion/bin/pip install --quiet "$src"
install -d -o slalom -g slalom /var/lib/slalom-companion /var/lib/slalom-companion/runs
install -d /etc/slalom-companion
install -m 0644 "$mission" /etc/slalom-companion/mission.yaml
/opt/slalom-companion/bin/slalom check /etc/slalom-companion/mission.yaml
install -m 0644 "$src/scripts/pi/prune_runs.py" /opt/slalom-companion/prune_runs.py
# the settings: the shipped ones the first time; later, only the keys a newer unit needs
# (MAX_RECORD_MB, RUNS_MAX_MB) are added, what was set is kept
settings=/etc/default/slalom-companion
if [ ! -f "$settings" ]; then
  install -m 0644 "$src/scripts/pi/slalom-companion.default" "$settings"
else
  grep -E '^[A-Z_]+=' "$src/scripts/pi/slalom-companion.default" | while IFS= read -r line; do
    grep -q "^${line%%=*}=" "$settings" || echo "$line" >> "$settings"
  done
fi
install -m 0644 "$src/scripts/pi/slalom-companion.service" /etc/systemd/system/
systemctl daemon-reload
echo "installed; edit /etc/default/slalom-companion, then: systemctl enable --now slalom-companion"
