"""The hardware-in-the-loop wire format: fixed-size little-endian UDP datagrams.

Two kinds of datagram travel between the simulated robot (the server,
:mod:`equilibrist.hil.server`) and a controller (the client):

Sensor packet, server to client, one per control sample j (``SENSOR_HEADER`` then the
payload, all little-endian)::

    offset  type     field
    0       4 bytes  magic b"EQY1"
    4       uint32   flags: bit 0 = image points (else angle estimates),
                            bit 1 = end of run (no answer expected; the client stops)
    8       uint64   seq: the sample number j = 0, 1, 2, ...
    16      float64  t: the sample time t_j = j / rate, s (simulated time)
    24      float64  alpha, beta, phi_dot               (angle estimates; 48 bytes in all)
            float64  x1, z1, x2, z2, phi_dot            (image points (6.2); 64 bytes)

Voltage packet, client to server (24 bytes)::

    0       4 bytes  magic b"EQU1"
    4       uint32   kind: 0 = voltage, 1 = hello (first datagram: "send me the samples")
    8       uint64   seq: the sample j this voltage answers (0 for hello)
    16      float64  u: the commanded voltage, V (finite)

A datagram of any other length, magic or kind, or with a non-finite voltage, is not a
voltage packet: the server counts it and drops it (:data:`MALFORMED`,
:data:`OVERSIZED`).
"""

from __future__ import annotations

import math
import struct

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "ANGLE_FIELDS",
    "FLAG_END",
    "FLAG_IMAGES",
    "IMAGE_FIELDS",
    "KIND_HELLO",
    "KIND_VOLTAGE",
    "MALFORMED",
    "OVERSIZED",
    "SENSOR_HEADER",
    "SENSOR_MAGIC",
    "VOLTAGE_MAGIC",
    "VOLTAGE_PACKET",
    "pack_sensor",
    "pack_voltage",
    "parse_voltage",
    "sensor_size",
    "unpack_sensor",
]

SENSOR_MAGIC = b"EQY1"
VOLTAGE_MAGIC = b"EQU1"
#: magic, flags, seq, t.
SENSOR_HEADER = struct.Struct("<4sIQd")
#: magic, kind, seq, u.
VOLTAGE_PACKET = struct.Struct("<4sIQd")
FLAG_IMAGES = 1
FLAG_END = 2
KIND_VOLTAGE = 0
KIND_HELLO = 1
#: Payload of a sensor packet with angle estimates, in order.
ANGLE_FIELDS: tuple[str, ...] = ("alpha", "beta", "phi_dot")
#: Payload of a sensor packet with image points, in order.
IMAGE_FIELDS: tuple[str, ...] = ("x1", "z1", "x2", "z2", "phi_dot")
#: Why a datagram was dropped: too long for a voltage packet.
OVERSIZED = "oversized"
#: Why a datagram was dropped: short, wrong magic or kind, or a non-finite voltage.
MALFORMED = "malformed"


def sensor_size(images: bool) -> int:
    """Bytes of a sensor packet (48 with angle estimates, 64 with image points)."""
    return SENSOR_HEADER.size + 8 * len(IMAGE_FIELDS if images else ANGLE_FIELDS)


def pack_sensor(seq: int, t: float, values: ArrayLike, *, images: bool, end: bool = False) -> bytes:
    """One sensor packet; ``values`` in the order of :data:`ANGLE_FIELDS` or
    :data:`IMAGE_FIELDS`.

    Examples
    --------
    >>> len(pack_sensor(3, 0.015, [0.01, 0.0, -0.2], images=False))
    48
    """
    v = np.asarray(values, dtype="<f8").reshape(-1)
    n = len(IMAGE_FIELDS if images else ANGLE_FIELDS)
    if v.shape != (n,):
        raise ValueError(f"a sensor packet carries {n} values, got {v.shape[0]}")
    flags = (FLAG_IMAGES if images else 0) | (FLAG_END if end else 0)
    return SENSOR_HEADER.pack(SENSOR_MAGIC, flags, seq, t) + v.tobytes()


def unpack_sensor(data: bytes) -> tuple[int, int, float, tuple[float, ...]]:
    """(flags, seq, t, values) of a sensor packet (for clients and tests).

    Raises
    ------
    ValueError
        If ``data`` is not a sensor packet.
    """
    if len(data) < SENSOR_HEADER.size:
        raise ValueError(f"a sensor packet has at least {SENSOR_HEADER.size} bytes: {len(data)}")
    magic, flags, seq, t = SENSOR_HEADER.unpack_from(data)
    if magic != SENSOR_MAGIC or len(data) != sensor_size(bool(flags & FLAG_IMAGES)):
        raise ValueError("not a sensor packet (magic or length)")
    n = (len(data) - SENSOR_HEADER.size) // 8
    values = struct.unpack_from(f"<{n}d", data, SENSOR_HEADER.size)
    return flags, seq, t, values


def pack_voltage(seq: int, u: float, *, hello: bool = False) -> bytes:
    """One voltage packet answering sample ``seq`` (or the hello that starts a run).

    Examples
    --------
    >>> parse_voltage(pack_voltage(7, -1.5))
    (0, 7, -1.5)
    """
    return VOLTAGE_PACKET.pack(VOLTAGE_MAGIC, KIND_HELLO if hello else KIND_VOLTAGE, seq, u)


def parse_voltage(data: bytes) -> tuple[int, int, float] | str:
    """(kind, seq, u) of a voltage packet, or why it is dropped (:data:`OVERSIZED`,
    :data:`MALFORMED`).  Never raises: the server must survive any datagram.

    Examples
    --------
    >>> parse_voltage(b"junk"), parse_voltage(bytes(100))
    ('malformed', 'oversized')
    """
    if len(data) > VOLTAGE_PACKET.size:
        return OVERSIZED
    if len(data) < VOLTAGE_PACKET.size:
        return MALFORMED
    magic, kind, seq, u = VOLTAGE_PACKET.unpack(data)
    if magic != VOLTAGE_MAGIC or kind not in (KIND_VOLTAGE, KIND_HELLO) or not math.isfinite(u):
        return MALFORMED
    return kind, seq, u
