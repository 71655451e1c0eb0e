"""The SITL forwards a companion's broadcasts to a ground station on another of its links, as
ArduPilot's routing does (issue 15, item 4): the companion on one udpout link, a pymavlink
ground station on a second udpout link, a real ``slalom run`` between them."""

from __future__ import annotations

import socket
import subprocess
import threading
import time

import pytest

from companion.mission import load_mission
from tests.e2e import ROOT, Flight, companion_cmd, read_tlog, short_mission, sitl_for
from tests.sitl_client import Client, mavlink
from tests.sitl_process import free_udp_port

GCS_TYPES = ("STATUSTEXT", "NAMED_VALUE_FLOAT")
GATES = 4


class GroundStation:
    """pymavlink listening where the SITL's second udpout link sends, as a GCS does: it
    answers the first heartbeat with its own (so the SITL, as ArduPilot, has a route to it),
    then keeps every STATUSTEXT and NAMED_VALUE_FLOAT not from the autopilot itself."""

    def __init__(self, port: int) -> None:
        self.client = Client(f"udpin:127.0.0.1:{port}", sysid=250)
        # lockstep telemetry comes in bursts: room for them while the thread is not scheduled
        self.client.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.got: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self.client.conn.wait_heartbeat(timeout=15)
        self.client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0,
                                       0, 0)
        self.client.wait("HEARTBEAT")  # the SITL's next one: it has heard ours by then
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.client.recv(0.2)
            if msg is not None and msg.get_type() in GCS_TYPES and msg.get_srcComponent() != 1:
                self.got.append(msg)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.client.close()


def _said(msgs) -> list[tuple]:
    """What the messages say, in order: (type, text) or (type, name, value)."""
    return [("STATUSTEXT", m.text) if m.get_type() == "STATUSTEXT"
            else ("NAMED_VALUE_FLOAT", m.name, m.value) for m in msgs]


@pytest.mark.e2e
def test_a_ground_station_on_another_link_gets_the_companions_statustext_and_values(tmp_path):
    path = short_mission(tmp_path, gates=GATES)
    port, gcs_port = free_udp_port(), free_udp_port()
    gcs = GroundStation(gcs_port)
    with sitl_for(load_mission(path), port,
                  extra=["--link", f"udpout:127.0.0.1:{gcs_port}"]) as sitl:
        try:
            gcs.start()
            proc = subprocess.run(companion_cmd(path, port, tmp_path / "run"),
                                  capture_output=True, text=True, timeout=300, cwd=ROOT)
            time.sleep(1.0)  # the last forwarded messages
        finally:
            gcs.stop()
    flight = Flight(proc.returncode, proc.stdout + proc.stderr, tmp_path / "run", sitl.lines)
    assert proc.returncode == 0, flight.stdout[-3000:]
    assert flight.gates() == (GATES, GATES)

    # every STATUSTEXT and NAMED_VALUE_FLOAT the companion sent (its .tlog), unchanged, in order
    sent = [f.msg for f in read_tlog(tmp_path / "run" / "run.tlog")
            if f.ours and f.msg.get_type() in GCS_TYPES]
    assert _said(gcs.got) == _said(sent)
    assert all((m.get_srcSystem(), m.get_srcComponent()) == (1, 191) for m in gcs.got)
    texts = [m.text for m in gcs.got if m.get_type() == "STATUSTEXT"]
    gates = [t for t in texts if " passed at t = " in t]
    assert [t.split()[2] for t in gates] == [f"{k}/{GATES}" for k in range(1, GATES + 1)], texts
    xtrack = [m.value for m in gcs.got if m.get_type() == "NAMED_VALUE_FLOAT"
              and m.name == "xtrack"]
    nextgate = [int(m.value) for m in gcs.got if m.get_type() == "NAMED_VALUE_FLOAT"
                and m.name == "nextgate"]
    assert len(xtrack) == len(nextgate) > 10 and max(xtrack) < 3.0
    assert nextgate == sorted(nextgate, key=lambda g: g or GATES + 1)  # in order, 0 at the end
    assert set(nextgate) == set(range(GATES + 1))
