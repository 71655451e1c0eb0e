#!/usr/bin/env python3
"""The SITL's real-time factor at speed-up, with one pymavlink client attached.

The SITL runs in its own process (as users run it); the client asks for every stream at 10 Hz
and answers each ATTITUDE with an RC override, as the companion does. The factor is simulated
seconds (from the messages' time_boot_ms) per wall second. Run: ``python scripts/bench_sitl.py``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from tests.sitl_client import Client  # noqa: E402
from tests.sitl_process import SitlProcess  # noqa: E402

__all__ = ["sitl_realtime_factor"]


def _measure(speedup: float, model: str, seconds: float) -> float:
    args = ["--speedup", f"{speedup:g}", "--model", model, "--ekf-settle", "0"]
    with SitlProcess(args) as sitl:
        client = Client(sitl.tcp)
        try:
            client.conn.wait_heartbeat(timeout=15)
            client.stream_all(10)
            first = client.wait("ATTITUDE")
            wall0, sim0 = time.monotonic(), first.time_boot_ms / 1000.0
            last = first
            while time.monotonic() - wall0 < seconds:
                msg = client.recv(timeout=0.5)
                if msg is not None and msg.get_type() == "ATTITUDE":
                    last = msg
                    client.override(ch1=1600, ch3=1700)
            return (last.time_boot_ms / 1000.0 - sim0) / (time.monotonic() - wall0)
        finally:
            client.close()


def sitl_realtime_factor(seconds: float = 4.0) -> dict:
    """Simulated seconds per wall second: at speed-up 10 (should keep up) and at a speed-up
    of 1000 (as fast as it goes), for both boat models; physics at 100 Hz."""
    out: dict[str, float] = {}
    for model in ("paper", "realistic"):
        out[f"{model}_speedup10"] = round(_measure(10.0, model, seconds), 2)
        out[f"{model}_max"] = round(_measure(1000.0, model, seconds), 1)
    return out


def main(argv: list[str] | None = None) -> int:
    quick = "--quick" in (sys.argv[1:] if argv is None else argv)
    result = sitl_realtime_factor(2.0 if quick else 4.0)
    for name, value in result.items():
        print(f"SITL real-time factor {name}: {value}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
