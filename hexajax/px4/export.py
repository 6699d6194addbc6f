"""``hexajax export --px4 GAINS.json``: a px4 gains.json as a QGroundControl ``.params`` file.

The rotor geometry (CA_ROTOR*) is that of ``--vehicle`` (a TOML file with a [vehicle] table) if
given, else the gains file's own (a tune that started from a .params file or an airframe keeps
it), else that of the vehicle the gains were tuned for. An existing output is replaced only
with --force, and only if hexajax wrote it.
"""

from __future__ import annotations

from pathlib import Path

from hexajax import gains_file, io
from hexajax.errors import ConfigError
from hexajax.px4 import params
from hexajax.px4.controller import Airframe
from hexajax.userfiles import load_json


def export(gains_path, out=None, vehicle_path=None, force: bool = False) -> tuple[Path, int]:
    """Write the .params file; returns (its path, the number of parameters in it)."""
    from hexajax.config import load, read_vehicle, vehicle_only
    from hexajax.control import make

    data = load_json(gains_path, "--px4")
    if data.get("controller") != "px4":
        raise ConfigError(f"--px4: {gains_path} holds {data.get('controller', 'tdc')!r} gains; "
                          "only px4 gains export to PX4 (tune with --controller px4)")  # fmt: skip
    controller = gains_file.read(gains_path, make("px4"), what="--px4")
    if vehicle_path is not None:
        frame = Airframe.of(vehicle_only(load(vehicle_path)))
    elif controller.airframe is not None:
        frame = controller.airframe
    elif isinstance(data.get("vehicle"), dict):
        frame = Airframe.of(read_vehicle({"vehicle": data["vehicle"]}))
    else:
        raise ConfigError(f"--px4: {gains_path} names no vehicle; give --vehicle FILE")
    path = Path(out) if out else Path(gains_path).with_name("px4.params")
    if path.exists() and not force:
        raise ConfigError(f"--out: {path} exists; --force replaces it")
    if path.exists() and not params.written_by_hexajax(path):
        raise ConfigError(f"--out: {path} was not written by hexajax; --force replaces only "
                          "files hexajax wrote")  # fmt: skip
    text = params.write_text(controller, frame, str(gains_path))
    io.write_text(text, path)
    count = sum(1 for line in text.splitlines() if line and not line.startswith("#"))
    return path, count
