"""Flight-log readers: every format into one ``Streams`` in hexajax's frame and units
(``flightlog``), then airborne ``segments``. ``read`` picks the reader from the file's content,
not its name."""

from __future__ import annotations

from pathlib import Path

from hexajax.logs.flightlog import LogError, Segment, Stream, Streams, segments

__all__ = ["LogError", "Segment", "Stream", "Streams", "read", "segments"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_MAGIC = b"\xa3\x95"


def read(path) -> Streams:
    """The streams of the log at ``path`` (ULog, DataFlash, Crazyflie uSD or CSV)."""
    from hexajax import userfiles
    from hexajax.logs import crazyflie, csvlog, dataflash, ulog

    name = str(path)
    head = userfiles.read_head(Path(path), name, 16)
    if head.startswith(ULOG_MAGIC):
        return ulog.read(path, name)
    if head.startswith(DATAFLASH_MAGIC):
        return dataflash.read(path, name)
    if crazyflie.is_crazyflie(head):
        return crazyflie.read(path, name)
    if not head or b"\0" in head:
        raise LogError(
            f"{name}: not a flight log hexajax reads (ULog, ArduPilot DataFlash, "
            "Crazyflie uSD, CSV)"
        )
    return csvlog.read(path, name)
