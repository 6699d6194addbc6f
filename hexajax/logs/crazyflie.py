"""The Crazyflie uSD binary log (version 2, bitcraze's firmware; format as bitcraze's
``cfusdlog`` decodes it): a header byte 0xBC, a uint16 version, a uint16 count of event types,
each event type as a uint16 id, a NUL-terminated name, a uint16 variable count and one
NUL-terminated ``name(t)`` per variable (``t`` a struct code); then little-endian records of a
uint16 event id, a uint64 timestamp [µs] and the packed payload; a CRC-32 of all of it last.

The firmware logs ``acc.*`` in g, ``gyro.*`` in deg/s and ``motor.m1..m4`` as PWM 0..65535, in
the Crazyflie's body frame (x forward, y left, z up: hexajax's own).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from hexajax.logs.flightlog import LogError, Streams, check_stream

MAGIC = 0xBC
STANDARD_GRAVITY = 9.80665  # [m/s²]: the firmware's g
PWM_FULL = 65535.0
CODES = {
    "B": "u1",
    "b": "i1",
    "H": "<u2",
    "h": "<i2",
    "I": "<u4",
    "i": "<i4",
    "Q": "<u8",
    "q": "<i8",
    "f": "<f4",
    "d": "<f8",
}


def is_crazyflie(head: bytes) -> bool:
    return len(head) >= 5 and head[0] == MAGIC and struct.unpack_from("<H", head, 1)[0] == 2


def _text(data: bytes, offset: int, name: str) -> tuple[str, int]:
    end = data.find(b"\0", offset)
    if end < 0:
        raise LogError(f"{name}: truncated header (a name without its end)")
    return data[offset:end].decode("ascii", "replace"), end + 1


def _event_types(data: bytes, name: str) -> tuple[dict, int]:
    """{event id: (event name, numpy dtype of a record)} and the offset of the first record."""
    try:
        (count,) = struct.unpack_from("<H", data, 3)
        offset, types = 5, {}
        for _ in range(count):
            (event_id,) = struct.unpack_from("<H", data, offset)
            event, offset = _text(data, offset + 2, name)
            (n_vars,) = struct.unpack_from("<H", data, offset)
            offset += 2
            fields = [("id", "<u2"), ("t", "<u8")]
            for _ in range(n_vars):
                spec, offset = _text(data, offset, name)
                var, _, code = spec.partition("(")
                if code[:-1] not in CODES:
                    raise LogError(f"{name}: variable {spec!r} has an unknown type")
                fields.append((var, CODES[code[:-1]]))
            types[event_id] = (event, np.dtype(fields))
    except struct.error:
        raise LogError(f"{name}: truncated header") from None
    return types, offset


def read(path, name: str) -> Streams:
    data = open(path, "rb").read()
    if not is_crazyflie(data):
        raise LogError(f"{name}: not a Crazyflie uSD log of version 2")
    if len(data) < 9 or struct.unpack("<I", data[-4:])[0] != zlib.crc32(data[:-4]):
        raise LogError(f"{name}: the CRC-32 does not match: the file is truncated or damaged")
    types, offset = _event_types(data, name)
    wanted = ("acc.x", "gyro.x", "motor.m1")
    found = [(eid, dt) for eid, (_, dt) in types.items() if all(w in dt.names for w in wanted)]
    if not found:
        raise LogError(f"{name}: no event holds acc.x/y/z, gyro.x/y/z and motor.m1..m4")
    if len(types) != 1:
        raise LogError(
            f"{name}: only logs of one fixed-frequency event are read; this one has "
            f"{len(types)} event types"
        )
    _, dtype = found[0]
    body = data[offset:-4]
    if len(body) % dtype.itemsize:
        raise LogError(f"{name}: the records do not fill the file: truncated or damaged")
    r = np.frombuffer(body, dtype)
    motors = sorted(v for v in dtype.names if v.startswith("motor.m"))
    t = r["t"] * 1e-6

    def stream(what, keys, scale):
        return check_stream(name, what, t, np.stack([r[k] * scale for k in keys], -1))

    return Streams(
        name=name,
        command=stream("motor", motors, 1.0 / PWM_FULL),
        gyro=stream("gyro", ("gyro.x", "gyro.y", "gyro.z"), np.pi / 180.0),
        accel=stream("acc", ("acc.x", "acc.y", "acc.z"), STANDARD_GRAVITY),
        notes=(
            "Crazyflie firmware units: acc in g, gyro in deg/s, motor PWM 0..65535 "
            "(normalised command = PWM / 65535)",
        ),
    )
