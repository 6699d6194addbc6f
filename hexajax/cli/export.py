"""``hexajax export --px4 GAINS.json``: tuned px4 gains as a PX4 parameter file (.params) for
QGroundControl (hexajax/export.py)."""

from __future__ import annotations

from hexajax.cli import common


def add_arguments(p) -> None:
    p.add_argument(
        "--px4",
        required=True,
        metavar="GAINS.json",
        help="gains.json of a px4 tune (hexajax tune --controller px4)",
    )
    p.add_argument(
        "--vehicle",
        help="TOML file with a [vehicle] table whose rotor geometry "
        "gives CA_ROTOR* (default: the gains file's own, else its vehicle's)",
    )
    common.add_output(
        p,
        "export",
        progress=False,
        cache=False,
        what="the .params file (default: px4.params next to GAINS.json)",
    )


def run(args) -> int:
    from hexajax.export import export

    path, count = export(args.px4, args.out, args.vehicle, args.force)
    print(
        f"hexajax export: wrote {path} ({count} PX4 parameters; load it in QGroundControl: "
        "Vehicle Setup > Parameters > Tools > Load from file)"
    )
    return 0
