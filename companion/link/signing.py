"""MAVLink 2 signing: the key from a passphrase file, and whole frames signed and checked.

The key is the SHA-256 of the passphrase, as MAVProxy's ``signing setup PASSPHRASE`` derives
it, so one file sets up the board (through MAVProxy) and the companion alike. The signing
timestamp is MAVLink's: units of 10 us since 2015-01-01 00:00 UTC, from the wall clock.

:class:`Signer` and :class:`Verifier` work on frames as bytes, for code that owns a byte
stream (the PX4 link's raw transport, the SITL); the ArduPilot link uses pymavlink's own
signing with the same key.

>>> key = passphrase_key("correct-horse")
>>> len(key), key.hex()[:16]
(32, '9dca666eb5473071')
"""

from __future__ import annotations

import hashlib
import struct
import threading
import time
from collections.abc import Callable
from enum import Enum
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["ACCEPTED_UNSIGNED", "Signer", "SigningKeyError", "Verdict", "Verifier",
           "passphrase_key", "read_key", "signing_problem", "signing_timestamp"]

SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED, in the frame's incompat_flags
SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
EPOCH_2015 = 1420070400  # [s] UNIX time of MAVLink's signing epoch
TICKS_PER_S = 100_000  # the timestamp counts 10 us
NEW_STREAM_SLACK = 60 * TICKS_PER_S  # a new stream may start at most a minute behind us
# What ArduPilot accepts unsigned while signing is on (GCS_Signing.cpp): the radio's own
# reports, which a SiK radio injects into the stream without a key.
ACCEPTED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
_V2_MAGIC = 0xFD
_HEADER_LEN = 10


class SigningKeyError(ValueError):
    """A key file that cannot be used: one line naming the file."""


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: its SHA-256, as MAVProxy's ``signing setup``."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def read_key(path: str | Path) -> bytes:
    """The key of the passphrase held in ``path`` (surrounding whitespace ignored).

    The passphrase must be one word of ASCII, what MAVProxy's ``signing setup PASSPHRASE``
    can be given; anything else is a :class:`SigningKeyError` naming the file."""
    where = f"signing key file {path}"
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise SigningKeyError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise SigningKeyError(f"{where}: is a directory, not a file") from None
    except OSError as exc:
        raise SigningKeyError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    try:
        passphrase = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise SigningKeyError(f"{where}: not ASCII text; it must hold the passphrase given to "
                              "MAVProxy's 'signing setup'") from None
    if not passphrase:
        raise SigningKeyError(f"{where}: is empty; it must hold the passphrase given to "
                              "MAVProxy's 'signing setup'")
    if len(passphrase.split()) != 1:
        raise SigningKeyError(f"{where}: holds more than one word; MAVProxy's 'signing setup "
                              "PASSPHRASE' takes a passphrase without spaces")
    return passphrase_key(passphrase)


def signing_problem(bad: int, unsigned: int, signed: int) -> str | None:
    """Why a link with a signing key may have heard no autopilot, from what it refused:
    ``bad`` frames signed with another key, ``unsigned`` ones, and ``signed`` ones it took;
    None when the refusals explain nothing. Both links say it the same way.

    >>> signing_problem(0, 0, 0) is None, signing_problem(0, 4, 9) is None
    (True, True)
    >>> signing_problem(3, 0, 0)
    '3 messages were signed with another key than the signing key: give the passphrase the \
board was set up with'
    """
    if bad:
        return (f"{bad} messages were signed with another key than the signing key: give the "
                "passphrase the board was set up with")
    if unsigned and not signed:
        return (f"{unsigned} messages came unsigned, and with a signing key only signed ones "
                "are used: set the board up with the key (MAVProxy's 'signing setup "
                "PASSPHRASE'), or run without the signing key")
    return None


def signing_timestamp(unix_time: float | None = None) -> int:
    """MAVLink's signing timestamp for ``unix_time`` (default now): 10 us since 2015.

    >>> signing_timestamp(EPOCH_2015 + 1.5)
    150000
    """
    now = time.time() if unix_time is None else unix_time
    return int(max(now - EPOCH_2015, 0.0) * TICKS_PER_S)


def _signature(key: bytes, signed_part: bytes | bytearray) -> bytes:
    return hashlib.sha256(key + bytes(signed_part)).digest()[:6]


class Signer:
    """Signs MAVLink 2 frames with ``key`` as ``link_id``. Each timestamp is the wall clock's,
    or one more than the last if that is later: always increasing, never behind real time
    (a receiver refuses a new stream more than a minute behind its own clock). Thread-safe."""

    def __init__(self, key: bytes, link_id: int = 0,
                 clock: Callable[[], float] = time.time) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self.key, self.link_id, self._clock = key, link_id & 0xFF, clock
        self._last = 0
        self._lock = threading.Lock()
        self.signed = 0

    def _next_timestamp(self) -> int:
        with self._lock:
            self._last = max(self._last + 1, signing_timestamp(self._clock()))
            self.signed += 1
            return self._last

    def sign(self, frame: bytes | bytearray, crc_extra: int) -> bytes:
        """``frame`` (one MAVLink 2 frame, signed or not) signed: the signed flag set, the
        CRC recomputed over it with the message's ``crc_extra``, the signature appended.
        Raises ValueError for a MAVLink 1 frame (which cannot be signed) or a short one."""
        if len(frame) < _HEADER_LEN + 2 or frame[0] != _V2_MAGIC:
            raise ValueError("only a MAVLink 2 frame can be signed")
        end = _HEADER_LEN + frame[1]
        if len(frame) < end + 2:
            raise ValueError("a truncated MAVLink 2 frame")
        body = bytearray(frame[:end])
        body[2] |= SIGNED_FLAG
        crc = mavlink.x25crc(body[1:])
        crc.accumulate(bytes([crc_extra]))
        body += struct.pack("<HB", crc.crc, self.link_id)
        body += struct.pack("<Q", self._next_timestamp())[:6]
        body += _signature(self.key, body)
        return bytes(body)

    def sign_message(self, frame: bytes | bytearray) -> bytes | None:
        """``frame`` signed, the CRC extra found from its message id; None for a MAVLink 1
        frame or a message this dialect does not know (it cannot be signed)."""
        if len(frame) < _HEADER_LEN or frame[0] != _V2_MAGIC:
            return None
        msg_type = mavlink.mavlink_map.get(frame[7] | frame[8] << 8 | frame[9] << 16)
        if msg_type is None:
            return None
        try:
            return self.sign(frame, msg_type.crc_extra)
        except ValueError:
            return None


class Verdict(Enum):
    """What the signature of a received frame says."""
    SIGNED = "signed"  # a good signature on a fresh timestamp
    UNSIGNED = "unsigned"  # no signature at all (or MAVLink 1)
    BAD = "badly signed"  # a signature that does not match the key, or a replayed timestamp


class Verifier:
    """Checks the signatures of frames received, as MAVLink's C library does: the signature
    must match the key, and each stream (link id, system, component) must carry increasing
    timestamps; a new stream may start at most a minute behind the newest timestamp seen (or
    the wall clock). A stream's timestamp moves only on a good signature, so forged frames
    cannot block it. Counts each verdict in ``counts``. Not thread-safe: one receiver."""

    def __init__(self, key: bytes, clock: Callable[[], float] = time.time) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self.key, self._clock = key, clock
        self._streams: dict[tuple[int, int, int], int] = {}
        self._newest = 0
        self.counts = dict.fromkeys(Verdict, 0)

    def check(self, frame: bytes | bytearray) -> Verdict:
        verdict = self._check(frame)
        self.counts[verdict] += 1
        return verdict

    def _check(self, frame: bytes | bytearray) -> Verdict:
        if len(frame) < _HEADER_LEN or frame[0] != _V2_MAGIC or not frame[2] & SIGNED_FLAG:
            return Verdict.UNSIGNED
        end = _HEADER_LEN + frame[1] + 2
        if len(frame) != end + SIGNATURE_LEN:
            return Verdict.BAD
        if _signature(self.key, frame[:end + 7]) != bytes(frame[end + 7:]):
            return Verdict.BAD
        link_id = frame[end]
        timestamp = int.from_bytes(frame[end + 1:end + 7], "little")
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None:
            if timestamp <= last:
                return Verdict.BAD  # a replay, or a sender whose clock went back
        else:
            newest = max(self._newest, signing_timestamp(self._clock()))
            if timestamp + NEW_STREAM_SLACK < newest:
                return Verdict.BAD
        self._streams[stream] = timestamp
        self._newest = max(self._newest, timestamp)
        return Verdict.SIGNED
