"""Connection strings and loopback ports.

>>> free_udp_port() > 0
True
"""

from __future__ import annotations

import socket

__all__ = ["free_udp_port"]


def free_udp_port() -> int:
    """A UDP port free right now on 127.0.0.1 (for a client's ``udpin``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
