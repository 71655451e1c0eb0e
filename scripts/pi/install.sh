#!/usr/bin/env bash
# Install slalom-companion on a Raspberry Pi (Raspberry Pi OS, Debian 12+), as root:
#   sudo ./scripts/pi/install.sh [MISSION.yaml]
# Makes a 'slalom' system user, a venv in /opt/slalom-companion, the records folder
# /var/lib/slalom-companion, the settings file /etc/default/slalom-companion and the systemd
# unit. It does not start the service: check the settings, then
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
if [ ! -f /etc/default/slalom-companion ]; then
  cat > /etc/default/slalom-companion <<'CONF'
# slalom-companion settings (read by the systemd unit)
MISSION=/etc/slalom-companion/mission.yaml
# the flight controller's TELEM port on the Pi's UART (SERIALn_PROTOCOL=2, SERIALn_BAUD=921)
CONNECT=/dev/serial0:921600
AUTOPILOT=ardupilot
# e.g. --gcs-sysid 255 --arm --rudder-effectiveness 0.95
EXTRA_ARGS=
CONF
fi
install -m 0644 "$src/scripts/pi/slalom-companion.service" /etc/systemd/system/
systemctl daemon-reload
echo "installed; edit /etc/default/slalom-companion, then: systemctl enable --now slalom-companion"
