"""``hexajax export --px4 GAINS.json``: a px4 gains.json as a QGroundControl ``.params`` file.

The rotor geometry (CA_ROTOR*) is that of ``--vehicle`` (a TOML file with a [vehicle] table) if
given, else the gains file's own (a tune that started from a .params file or an airframe keeps
it), else that of the vehicle the gains were tuned for. An existing output is replaced only
with --force, and only if hexajax wrote it.
"""

from __future__ import annotations

import dataclasses
import stat
from pathlib import Path

from hexajax import gains_file, io, rundir
from hexajax.errors import ConfigError
from hexajax.px4 import params
from hexajax.px4.controller import Airframe
from hexajax.userfiles import load_json
from hexajax.validity import check_geometry


def export(gains_path, out=None, vehicle_path=None, force: bool = False) -> tuple[Path, int]:
    """Write the .params file; returns (its path, the number of parameters in it)."""
    from hexajax.config import load, read_vehicle, vehicle_only
    from hexajax.control import make

    data = load_json(gains_path, "--px4")
    if data.get("controller") != "px4":
        raise ConfigError(
            f"--px4: {gains_path} holds {data.get('controller', 'tdc')!r} gains; "
            "only px4 gains export to PX4 (tune with --controller px4)"
        )
    controller = gains_file.read(gains_path, make("px4"), what="--px4")
    tuned = controller.airframe  # the geometry the gains were tuned with, if the file has one
    if tuned is None and isinstance(data.get("vehicle"), dict):
        try:
            tuned = Airframe.of(read_vehicle({"vehicle": data["vehicle"]}))
        except ConfigError as e:  # the file's own vehicle table: name the file
            raise ConfigError(f"--px4: {gains_path}: {e}") from None
    if vehicle_path is not None:
        vehicle = vehicle_only(load(vehicle_path, "--vehicle"))
        if tuned is not None:  # gains tuned on one airframe are not another's
            check_geometry(
                dataclasses.replace(controller, airframe=tuned),
                vehicle,
                f"--vehicle: {vehicle_path} is not the airframe the gains were tuned for: ",
            )
        frame = Airframe.of(vehicle)
    elif tuned is not None:
        frame = tuned
    else:
        raise ConfigError(f"--px4: {gains_path} names no vehicle; give --vehicle FILE")
    path = output_path(out, gains_path)
    text = params.write_text(controller, frame, str(gains_path))
    with rundir.claim(path):  # a second export to the same file is refused, not interleaved
        check_replaceable(path, force)
        io.write_text(text, path)
    count = sum(1 for line in text.splitlines() if line and not line.startswith("#"))
    return path, count


def output_path(out, gains_path) -> Path:
    """``--out`` (default px4.params next to the gains file), refused when it cannot be a file
    hexajax writes."""
    if out is not None and not str(out).strip():
        raise ConfigError(f"--out: must name a .params file, got {str(out)!r}")
    path = Path(out) if out is not None else Path(gains_path).with_name("px4.params")
    if path.is_dir():
        raise ConfigError(f"--out: {path} is a directory; name the .params file")
    if not path.parent.is_dir():
        raise ConfigError(f"--out: {path.parent} is not a directory")
    return path


def check_replaceable(path: Path, force: bool) -> None:
    """An existing ``path`` is replaced only with ``force``, only if it is a regular file (a FIFO
    or device is never opened) and only if hexajax wrote it."""
    if not (path.exists() or path.is_symlink()):
        return
    if path.is_symlink() or not stat.S_ISREG(path.lstat().st_mode):
        raise ConfigError(f"--out: {path} is not a regular file; hexajax writes only files")
    if not force:
        raise ConfigError(f"--out: {path} exists; --force replaces it")
    if not params.written_by_hexajax(path):
        raise ConfigError(
            f"--out: {path} was not written by hexajax; --force replaces only files hexajax wrote"
        )
