"""Fault injection: what a hostile user tries, as a table that future work must keep green.

Every case runs the CLI in-process (nothing here compiles or flies) and must end with one line
on stderr, no traceback, the expected exit status and message, and nothing of the user's lost
or half-written. Cases that need flights (non-finite states, interrupts, damaged chunks) are at
the end of this file and in test_sweep.py / test_tuning.py.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hexajax.cli import main
from hexajax.rundir import MARKER

ROOT = Path(__file__).resolve().parents[1]
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
USER_FILE = "thesis.tex"  # what must survive every case

TINY_TUNE = """
[flight]
duration = 2.0
[train]
faults = ["F1:3"]
onsets = [1.0]
[validation]
faults = ["F1:2"]
onsets = [1.0]
[test]
faults = ["F1:5"]
onsets = [1.0]
[optimizer]
iterations = 40
checkpoint_every = 1
eval_every = 1000
"""


@dataclasses.dataclass(frozen=True)
class Case:
    argv: tuple  # "{d}" stands for the case's directory (also the working directory)
    message: str  # must appear in the one-line error
    files: dict = dataclasses.field(default_factory=dict)  # name -> text, bytes or None (dir)
    status: int = 2
    needs_non_root: bool = False  # permission checks that root bypasses
    env: dict = dataclasses.field(default_factory=dict)  # environment variables of the case


FIFO = ("fifo",)  # a named pipe: reading it would block forever


def _link(target: str) -> tuple:
    return ("symlink", target)


def _gains(tuned) -> str:
    return json.dumps({"controller": "tdc", "tuned": tuned})


QUAD = [(1, 1, 0.05), (-1, -1, 0.05), (1, -1, -0.05), (-1, 1, -0.05)]  # PX, PY, KM: PX4's quad x


def _quad_gains() -> str:
    table = {"CA_ROTOR_COUNT": 4}
    for i, (x, y, km) in enumerate(QUAD):
        table |= {f"CA_ROTOR{i}_PX": x, f"CA_ROTOR{i}_PY": y, f"CA_ROTOR{i}_KM": km}
    return json.dumps({"controller": "px4", "tuned": {}, "px4": table})


QUAD_GAINS = _quad_gains()
TYPHOON = '[vehicle]\npreset = "typhoon_h480"\n'
PX4_GAINS = json.dumps({"controller": "px4", "tuned": {}, "vehicle": {"preset": "firefly"}})


def _typhoon_params(swap=None, km=None, position=None, scale=1.0) -> str:
    """examples/typhoon_h480.params with its rotor geometry changed: two rotors' positions
    swapped, every KM set, every position set or scaled."""
    import re

    rows = {}
    lines = (ROOT / "examples" / "typhoon_h480.params").read_text().splitlines()
    for line in lines:
        m = re.fullmatch(r"1\t1\tCA_ROTOR(\d)_(PX|PY|KM)\t(\S+)\t9", line)
        if m:
            rows[(int(m.group(1)), m.group(2))] = float(m.group(3))
    out = []
    for line in lines:
        m = re.fullmatch(r"1\t1\tCA_ROTOR(\d)_(PX|PY|KM)\t(\S+)\t9", line)
        if not m:
            out.append(line)
            continue
        i, axis = int(m.group(1)), m.group(2)
        if swap and i in swap and axis != "KM":  # two motors' positions exchanged
            i = swap[1 - swap.index(i)]
        value = rows[(i, axis)]
        if axis == "KM" and km is not None:
            value = km
        if axis != "KM":
            value = value * scale if position is None else position
        out.append(f"1\t1\tCA_ROTOR{m.group(1)}_{axis}\t{value!r}\t9")
    return "\n".join(out) + "\n"


DEEP = "[" * 100_000 + "]" * 100_000
SWEEP_BAD_GAINS = 'controllers = ["tdc:bad.json"]\n'


# A 5 s hexacopter hover log in hexajax's CSV format (docs/identification.md)
HOVER_LOG = "t,u1,u2,u3,u4,u5,u6,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n" + "".join(
    f"{k * 0.01:.2f},0.6,0.6,0.6,0.6,0.6,0.6,0,0,0,0,0,9.8\n" for k in range(500)
)


def tdc_gains(**fields) -> str:
    """A TDC gains file at the default gains with ``fields`` added (sensors, vehicle...)."""
    return json.dumps({"controller": "tdc", "tuned": {}, **fields})


CASES = {
    # --- data loss: --force replaces only what hexajax wrote ---------------------------------
    "force-cwd-simulate": Case(("simulate", "--out", ".", "--force"), "working directory"),
    "force-cwd-sweep": Case(("sweep", "--out", ".", "--force"), "working directory"),
    "force-parent": Case(("simulate", "--out", "..", "--force"), "working directory or one"),
    "force-root": Case(("tune", "--out", "/", "--force"), "working directory or one"),
    "force-foreign-dir": Case(
        ("simulate", "--out", "mine", "--force"),
        "not written by hexajax",
        {"mine": None, f"mine/{USER_FILE}": "x"},
    ),
    "force-foreign-tune": Case(
        ("tune", "--out", "mine", "--force"),
        "not written by hexajax",
        {"mine": None, f"mine/{USER_FILE}": "x"},
    ),
    "force-foreign-reproduce": Case(
        ("reproduce", "--out", "mine", "--force"), "not written by hexajax", {"mine": None}
    ),
    "out-exists-reproduce": Case(("reproduce", "--out", "mine"), "already exists", {"mine": None}),
    "out-is-file-force": Case(("simulate", "--out", USER_FILE, "--force"), "not a directory"),
    "out-is-file-resume": Case(("tune", "--out", USER_FILE, "--resume"), "not a directory"),
    "out-is-file-sweep": Case(("sweep", "--out", USER_FILE, "--resume"), "not a directory"),
    "out-under-file": Case(("simulate", "--out", f"{USER_FILE}/run"), "is a file"),
    "out-name-too-long": Case(("simulate", "--out", "r" * 300), "bytes long"),
    "out-read-only": Case(
        ("simulate", "--out", "ro/run"), "not writable", {"ro": None}, needs_non_root=True
    ),
    "resume-missing": Case(("sweep", "--out", "nothing", "--resume"), "does not exist"),
    # --- files --------------------------------------------------------------------------------
    "config-directory": Case(("simulate", "--config", "cfg"), "is a directory", {"cfg": None}),
    "config-binary": Case(("tune", "--config", "x.toml"), "binary", {"x.toml": b"\x00\x01\xff"}),
    "config-not-utf8": Case(("sweep", "--config", "x.toml"), "not UTF-8", {"x.toml": b"a=\xff"}),
    "config-unreadable": Case(
        ("simulate", "--config", "x.toml"), "not readable", {"x.toml": "a = 1"}, needs_non_root=True
    ),
    "config-deep": Case(("simulate", "--config", "x.toml"), "--config", {"x.toml": "a = " + DEEP}),
    "gains-directory": Case(("simulate", "--gains", "g"), "is a directory", {"g": None}),
    "gains-binary": Case(("reproduce", "--gains", "g.json"), "binary", {"g.json": b"\x00{}"}),
    "gains-deep": Case(("simulate", "--gains", "g.json"), "nested too deeply", {"g.json": DEEP}),
    "gains-list": Case(("simulate", "--gains", "g.json"), "object", {"g.json": "[1, 2]"}),
    # a 5,000-digit integer: Python's int-conversion limit, in every reader (issue 23 #4)
    "huge-int-simulate-config": Case(
        ("simulate", "--config", "x.toml"), "more digits", {"x.toml": "duration = " + "9" * 5000}
    ),
    "huge-int-tune-config": Case(
        ("tune", "--config", "x.toml"), "more digits", {"x.toml": "seed = " + "9" * 5000}
    ),
    "huge-int-gains": Case(
        ("simulate", "--gains", "g.json"),
        "more digits",
        {"g.json": '{"controller": "tdc", "x": ' + "9" * 5000 + "}"},
    ),
    "huge-int-batch": Case(
        ("tune", "--batch", "v.toml", "--out", "b"),
        "more digits",
        {"v.toml": "[[variant]]\nmass = " + "9" * 5000},
    ),
    "huge-int-envelope": Case(
        ("certify", "--envelope", "e.toml"),
        "more digits",
        {"e.toml": "[envelope]\ntest = " + "9" * 5000},
    ),
    "tilde-unknown-user": Case(
        ("sweep", "--config", "s.toml"),
        "no such user",
        {"s.toml": 'controllers = ["tdc:~nosuchuser0/gains.json"]'},
    ),
    # certify's own options and envelope file (issue 22)
    "certify-pass-rate": Case(("certify", "--pass-rate", "1.5"), "--pass-rate: must be"),
    "certify-members": Case(("certify", "--members", "0"), "--members: must be"),
    "certify-duration": Case(("certify", "--duration", "1.5"), "--duration: must be"),
    "certify-adversary": Case(("certify", "--adversarial-starts", "-1"), "--adversarial-starts"),
    "certify-envelope-range": Case(
        ("certify", "--envelope", "e.toml"),
        "envelope.inertia_scale",
        {"e.toml": "[envelope]\ninertia_scale = [1.3, 0.7]"},
    ),
    "certify-envelope-key": Case(
        ("certify", "--envelope", "e.toml"),
        "unknown key 'masss'",
        {"e.toml": "[envelope]\nmasss = [1.0, 1.1]"},
    ),
    "certify-envelope-top": Case(
        ("certify", "--envelope", "e.toml"),
        "unknown key 'vehicle'",
        {"e.toml": "[vehicle]\nmass = 2.0"},
    ),
    "certify-controller": Case(("certify", "--controller", "tdc+fdi+fdi"), "--controller"),
    "tune-envelope-type": Case(
        ("tune", "--config", "x.toml"), "envelope: expected a table", {"x.toml": "envelope = 3"}
    ),
    "tune-envelope-file-and-config": Case(
        ("tune", "--config", "x.toml", "--envelope", "e.toml"),
        "--envelope: x.toml has its own [envelope]; give one of the two",
        {"x.toml": "[envelope]\nmass_scale = [0.9, 1.1]", "e.toml": "[envelope]\n"},
    ),
    "tune-envelope-file-foreign-table": Case(
        ("tune", "--envelope", "e.toml"),
        "--envelope: e.toml: unknown key 'vehicle'; allowed: envelope",
        {"e.toml": "[vehicle]\nmass = 2.0"},
    ),
    "tune-envelope-file-bad-range": Case(
        ("tune", "--envelope", "e.toml"),
        "envelope.inertia_scale",
        {"e.toml": "[envelope]\ninertia_scale = [0.1, 1.0]"},
    ),
    "tune-resume-with-envelope": Case(
        ("tune", "--resume", "--out", "r", "--envelope", "e.toml"),
        "--resume: the run's own config.json is used; drop --envelope",
        {"e.toml": "[envelope]\n"},
    ),
    "identify-window-backwards": Case(
        ("identify", "log.csv@9:1", "--config", "v.toml"),
        "log.csv@9:1: the window's start must be before its end",
        {"v.toml": "[vehicle]\nmass = 1.5", "log.csv": HOVER_LOG},
    ),
    "identify-window-malformed": Case(
        ("identify", "log.csv@e:5", "--config", "v.toml"),
        "log.csv@e:5: the window after @ must be START:END in seconds of the log's clock, "
        "got 'e:5'",
        {"v.toml": "[vehicle]\nmass = 1.5", "log.csv": HOVER_LOG},
    ),
    "identify-window-outside-the-log": Case(
        ("identify", "log.csv@500:600", "--config", "v.toml"),
        "log.csv: the window 500..600 s is outside the log's clock, which runs 0.0..5.0 s",
        {"v.toml": "[vehicle]\nmass = 1.5", "log.csv": HOVER_LOG},
    ),
    "identify-config-without-mass": Case(
        ("identify", "log.csv", "--config", "v.toml"),
        "a [vehicle] table with the vehicle's mass is needed",
        {"v.toml": "[vehicle]\nmotor_bandwidth = 30.0"},
    ),
    "identify-unknown-table": Case(
        ("identify", "log.csv", "--config", "v.toml"),
        "unknown key 'tune'",
        {"v.toml": "[vehicle]\nmass = 1.5\n[tune]\n"},
    ),
    "identify-k-sigma": Case(
        ("identify", "log.csv", "--config", "v.toml", "--k-sigma", "100"),
        "--k-sigma: must be >= 0.5 and <= 10.0 σ, got 100.0",
        {"v.toml": "[vehicle]\nmass = 1.5"},
    ),
    "identify-hold-unknown": Case(
        ("identify", "log.csv", "--config", "v.toml", "--hold", "mass"),
        "--hold: unknown 'mass'",
        {"v.toml": "[vehicle]\nmass = 1.5"},
    ),
    "identify-log-missing": Case(
        ("identify", "nope.ulg", "--config", "v.toml"),
        "nope.ulg: file not found",
        {"v.toml": "[vehicle]\nmass = 1.5"},
    ),
    "identify-log-empty": Case(
        ("identify", "e.csv", "--config", "v.toml"),
        "not a flight log hexajax reads",
        {"v.toml": "[vehicle]\nmass = 1.5", "e.csv": ""},
    ),
    "identify-log-directory": Case(
        ("identify", "d", "--config", "v.toml"),
        "is a directory",
        {"v.toml": "[vehicle]\nmass = 1.5", "d": None},
    ),
    "identify-log-garbage-text": Case(
        ("identify", "g.csv", "--config", "v.toml"),
        "missing column(s) t",
        {"v.toml": "[vehicle]\nmass = 1.5", "g.csv": "hello world\nfoo bar\n"},
    ),
    "identify-log-backwards": Case(
        ("identify", "b.csv", "--config", "v.toml"),
        "timestamps go backwards or repeat at sample 2",
        {
            "v.toml": "[vehicle]\nmass = 1.5",
            "b.csv": "t,u1,u2,u3,u4,u5,u6,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n"
            + "".join(f"{t},0.5,0.5,0.5,0.5,0.5,0.5,0,0,0,0,0,9.8\n" for t in (0, 0.1, 0.05, 0.2)),
        },
    ),
    "identify-log-rotor-count": Case(
        ("identify", "q.csv", "--config", "v.toml"),
        "4 rotor commands, the vehicle has 6 rotors",
        {
            "v.toml": "[vehicle]\nmass = 1.5",
            "q.csv": "t,u1,u2,u3,u4,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n"
            + "".join(f"{k * 0.01},0.5,0.5,0.5,0.5,0,0,0,0,0,9.8\n" for k in range(500)),
        },
    ),
    "tune-objective-risk": Case(
        ("tune", "--config", "x.toml"),
        "objective.risk: unknown",
        {"x.toml": "[objective]\nrisk = 'max'"},
    ),
    "tune-objective-bar": Case(
        ("tune", "--config", "x.toml"),
        "objective.bar_deg: must be > 0.0 and <= 45.0, got 0",
        {"x.toml": "[objective]\nrisk = 'excess'\nbar_deg = 0"},
    ),
    "tune-detector-generations": Case(
        ("tune", "--config", "x.toml"),
        "detector.generations: ",
        {"x.toml": "controller = 'indi+fdi'\n[detector]\ngenerations = 2.5"},
    ),
    "tune-detector-start-at-a-bound": Case(
        ("tune", "--config", "x.toml"),
        "(1.5): the detector stage searches it from there ([detector] generations = 0 flies",
        {"x.toml": "controller = 'indi+fdi'\n[start]\n'outer.fdi.threshold' = 1.5"},
    ),
    "tune-detector-without-fdi": Case(
        ("tune", "--config", "x.toml"),
        'detector: tunes the fault detector of a "+fdi" controller; controller = "indi" has '
        'none (fly "indi+fdi", or remove [detector])',
        {"x.toml": "controller = 'indi'\n[detector]\ngenerations = 2"},
    ),
    "tune-detector-popsize-one": Case(
        ("tune", "--config", "x.toml"),
        "detector.popsize: 1 candidate cannot be ranked; allowed: 0 (CMA-ES's default) or an "
        "integer from 2 to 256",
        {"x.toml": "controller = 'indi+fdi'\n[detector]\npopsize = 1"},
    ),
    "tune-cmaes-popsize-one": Case(
        ("tune", "--config", "x.toml"),
        "cmaes.popsize: 1 candidate cannot be ranked; allowed: 0 (CMA-ES's default) or an "
        "integer from 2 to 4096",
        {"x.toml": "method = 'cmaes'\n[cmaes]\npopsize = 1"},
    ),
    "tune-detector-gain-with-adam": Case(
        ("tune", "--config", "x.toml"),
        "free: outer.fdi.threshold has no gradient (the detector's latch), so adam cannot move "
        'it; leave it out of free (the detector stage searches it) or use method = "cmaes" or '
        '"random"',
        {"x.toml": "controller = 'tdc+fdi'\nfree = ['omega_n', 'outer.fdi.threshold']"},
    ),
    "tune-detector-unknown-key": Case(
        ("tune", "--config", "x.toml"),
        "detector: unknown key 'generation'; allowed: generations, popsize, sigma0",
        {"x.toml": "controller = 'indi+fdi'\n[detector]\ngeneration = 2"},
    ),
    "simulate-flown": Case(
        ("simulate", "--config", "x.toml"),
        "flown.inertia_scale: must be",
        {"x.toml": "[flown]\ninertia_scale = 5.0"},
    ),
    # --- values -------------------------------------------------------------------------------
    "windows-scalar": Case(
        ("simulate", "--config", "x.toml"), "windows: expected a list", {"x.toml": "windows = 5"}
    ),
    "number-400-digits": Case(
        ("simulate", "--config", "x.toml"), "duration: ", {"x.toml": "duration = 1" + "0" * 400}
    ),
    "seed-30-digits": Case(("tune", "--seed", "1" * 30), "--seed: must be an integer from 0"),
    "seed-negative": Case(("tune", "--seed", "-1"), "--seed"),
    "toml-seed-huge": Case(
        ("simulate", "--config", "x.toml"),
        "seed: must be an integer",
        {"x.toml": "seed = 9223372036854775807"},
    ),
    "free-nested": Case(
        ("tune", "--config", "x.toml"), "free: unknown gain", {"x.toml": 'free = [["omega_n"]]'}
    ),
    "free-other-controller": Case(
        ("tune", "--controller", "pid", "--config", "x.toml"),
        "free: unknown gain 'omega_n' for the pid controller; allowed: pid.angle_gain",
        {"x.toml": 'free = ["omega_n"]'},
    ),
    "free-unused-filter": Case(
        ("tune", "--config", "x.toml"),
        "free: gain 'accel_filter_bandwidth' is not read by this form of the tdc controller",
        {"x.toml": 'free = ["accel_filter_bandwidth"]'},
    ),
    "start-unknown-gain": Case(
        ("tune", "--controller", "pid", "--config", "x.toml"),
        "start: unknown gain 'zeta' for the pid controller",
        {"x.toml": "[start]\nzeta = [1.0, 1.0]"},
    ),
    "batch-missing": Case(("tune", "--batch", "v.csv"), "--batch: file not found: v.csv"),
    "batch-unknown-field": Case(
        ("tune", "--batch", "v.csv"),
        "--batch: v.csv row 1: unknown field 'colour'; allowed: name",
        {"v.csv": "name,colour\na,red\n"},
    ),
    "batch-bad-mass": Case(
        ("tune", "--batch", "v.csv"),
        "--batch: v.csv row 2: vehicle.mass",
        {"v.csv": "mass\n1.5\nheavy\n"},
    ),
    "batch-rotor-counts": Case(
        ("tune", "--batch", "v.toml"),
        "one batch tunes one rotor count",
        {
            "v.toml": "[[variant]]\nmass = 1.5\n[[variant]]\narm_angles_deg = [45, 135, 225, 315]"
            "\nspin_signs = [1, -1, 1, -1]\n"
        },
    ),
    "batch-duplicate-names": Case(
        ("tune", "--batch", "v.csv"),
        "variant names repeated: a",
        {"v.csv": "name,mass\na,1.5\na,1.6\n"},
    ),
    "batch-thrust-and-speed": Case(
        ("tune", "--batch", "v.csv"),
        "thrust_to_weight: give it or rotor_speed_max, not both",
        {"v.csv": "thrust_to_weight,rotor_speed_max\n2.0,900\n"},
    ),
    "batch-empty": Case(("tune", "--batch", "v.csv"), "--batch: v.csv", {"v.csv": ""}),
    "batch-forward": Case(
        ("tune", "--config", "x.toml", "--batch", "v.csv"),
        "optimizer.gradient: a batch takes reverse-mode gradients",
        {"v.csv": "mass\n1.5\n", "x.toml": '[optimizer]\ngradient = "forward"'},
    ),
    "batch-resume-given": Case(
        ("tune", "--out", "r", "--resume", "--batch", "v.csv"), "drop --batch", {"r": None}
    ),
    "preset-list": Case(
        ("tune", "--config", "x.toml"), "preset: unknown", {"x.toml": 'preset = ["quick"]'}
    ),
    "sweep-preset-table": Case(
        ("sweep", "--config", "x.toml"), "preset: unknown", {"x.toml": "[preset]\na = 1"}
    ),
    "optimizer-name-list": Case(
        ("tune", "--config", "x.toml"),
        "optimizer.name: unknown",
        {"x.toml": '[optimizer]\nname = ["adam"]'},
    ),
    "method-number": Case(
        ("tune", "--config", "x.toml"), "method: unknown", {"x.toml": "method = 3"}
    ),
    "manoeuvre-list": Case(
        ("sweep", "--config", "x.toml"), "manoeuvre: unknown", {"x.toml": 'manoeuvre = ["hold"]'}
    ),
    "fault-bad-rotor": Case(
        ("sweep", "--config", "x.toml"),
        "rotor must be an integer",
        {"x.toml": '[axes]\nfaults = ["F1:x+F1:*"]'},
    ),
    "fault-none-plus": Case(
        ("sweep", "--config", "x.toml"),
        "'none' cannot be combined",
        {"x.toml": '[axes]\nfaults = ["none+F1:*"]'},
    ),
    "fault-missing-rotor": Case(
        ("sweep", "--config", "x.toml"), "missing rotor", {"x.toml": '[axes]\nfaults = ["F1+F1:*"]'}
    ),
    "fault-too-many-wild": Case(
        ("sweep", "--config", "x.toml"),
        "distinct free rotors",
        {"x.toml": '[axes]\nfaults = ["' + "+".join(["F1:*"] * 7) + '"]'},
    ),
    "fault-not-string": Case(
        ("tune", "--config", "x.toml"), "train.faults", {"x.toml": "[train]\nfaults = [3]"}
    ),
    "gains-true": Case(
        ("simulate", "--gains", "g.json"),
        "omega_n.roll: expected a number",
        {"g.json": _gains({"omega_n": {"roll": True, "pitch": 1.0}})},
    ),
    "gains-string": Case(
        ("simulate", "--gains", "g.json"),
        "zeta.roll: expected a number",
        {"g.json": _gains({"zeta": {"roll": "2.5", "pitch": 1.0}})},
    ),
    "gains-unknown-axis": Case(
        ("simulate", "--gains", "g.json"),
        "unknown axis 'yaw'",
        {"g.json": _gains({"zeta": {"roll": 1, "pitch": 1, "yaw": 1}})},
    ),
    "gains-wrong-unit": Case(
        ("simulate", "--gains", "g.json"),
        "must be in 'rad/s'",
        {"g.json": _gains({"tau": {"roll": 1, "pitch": 1, "unit": "Hz"}})},
    ),
    "gains-huge": Case(
        ("simulate", "--gains", "g.json"),
        "tau.roll: must be >= 1e-06 and <= 1000.0",
        {"g.json": _gains({"tau": {"roll": 10**400, "pitch": 1}})},
    ),
    "gains-unknown-kind": Case(
        ("simulate", "--gains", "g.json"),
        "names controller 'lqr'; allowed: tdc, indi, pid",
        {"g.json": '{"controller": "lqr", "tuned": {}}'},
    ),
    "sweep-gains-kind-mismatch": Case(
        ("sweep", "--config", "x.toml", "--out", "new"),
        "g.json holds tdc gains; fly them as the tdc controller",
        {"x.toml": 'controllers = ["pid:g.json"]', "g.json": _gains({})},
    ),
    "gains-pid-other-vehicle": Case(  # refused: the error alone, no vehicle warning before it
        ("simulate", "--gains", "g.json", "--controller", "pid"),
        "holds tdc gains",
        {"g.json": tdc_gains(vehicle={"mass": 9.0})},
    ),
    "gains-pid": Case(
        ("simulate", "--gains", "g.json", "--controller", "pid"),
        "holds tdc gains; fly them as the tdc controller (this run flies pid)",
        {"g.json": _gains({})},
    ),
    "sweep-bad-gains-file": Case(
        ("sweep", "--config", "x.toml", "--out", "new"),
        "controllers: ",
        {"x.toml": SWEEP_BAD_GAINS, "bad.json": _gains({"zeta": 1})},
    ),
    "sweep-missing-gains-file": Case(
        ("sweep", "--config", "x.toml", "--out", "new"),
        "controllers: file not found",
        {"x.toml": SWEEP_BAD_GAINS},
    ),
    "acai-inf": Case(("acai", "--moment-ratio", "inf"), "--moment-ratio: must be > 0"),
    "acai-nan-mass": Case(("acai", "--mass", "nan"), "--mass"),
    "acai-health": Case(("acai", "--health", "1,1,nan,1,1,1"), "--health"),
    # --- physical bounds (a frozen, "successful" flight otherwise) ----------------------------
    "gust-1e20": Case(
        ("simulate", "--config", "x.toml"),
        "wind.gust_amplitude",
        {"x.toml": "[wind]\ngust_amplitude = [1e20, 0, 0]"},
    ),
    "shear-1e30": Case(
        ("simulate", "--config", "x.toml"), "wind.shear_w20", {"x.toml": "[wind]\nshear_w20 = 1e30"}
    ),
    "turbulence-1e30": Case(
        ("simulate", "--config", "x.toml"),
        "wind.turbulence",
        {"x.toml": "[wind]\nturbulence = 1e30"},
    ),
    "gravity-1e30": Case(
        ("simulate", "--config", "x.toml"),
        "vehicle.gravity: must be",
        {"x.toml": "[vehicle]\ngravity = 1e30"},
    ),
    "altitude-1e30": Case(
        ("simulate", "--config", "x.toml"),
        "initial.position",
        {"x.toml": "[initial]\nposition = [0, 0, 1e30]"},
    ),
    "inertia-zero": Case(
        ("simulate", "--config", "x.toml"),
        "vehicle.inertia",
        {"x.toml": "[vehicle]\ninertia = [0, 1, 1]"},
    ),
    "omega-huge": Case(
        ("simulate", "--config", "x.toml"), "tdc.omega_n", {"x.toml": "[tdc]\nomega_n = [1e9, 1]"}
    ),
    # --- sensors -----------------------------------------------------------------------------
    "sensors-unknown-preset": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.preset: unknown 'noisy'; allowed: ideal, typical, harsh",
        {"x.toml": 'sensors = "noisy"'},
    ),
    "sensors-unknown-field": Case(
        ("simulate", "--config", "x.toml"),
        "sensors: unknown key 'gyro_nosie'; allowed: accel_bias",
        {"x.toml": '[sensors]\npreset = "typical"\ngyro_nosie = 0.1'},
    ),
    "sensors-delay-too-long": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.measurement_delay: must be an integer from 0 to 2",
        {"x.toml": "[sensors]\nmeasurement_delay = 9"},
    ),
    "sensors-delay-not-integer": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.actuator_delay: must be an integer",
        {"x.toml": "[sensors]\nactuator_delay = 1.5"},
    ),
    "sensors-cutoff-above-nyquist": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.gyro_cutoff_hz: at most 45 Hz",
        {"x.toml": '[sensors]\npreset = "typical"\ngyro_cutoff_hz = 80'},
    ),
    "sensors-negative-noise": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.gyro_vibration",
        {"x.toml": "[sensors]\ngyro_vibration = -1"},
    ),
    "sensors-ideal-override": Case(
        ("simulate", "--config", "x.toml"),
        "sensors: the ideal preset hands the controllers the true state",
        {"x.toml": "[sensors]\ngyro_noise = 0.01"},
    ),
    "sensors-cutoff-too-high-for-dt": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.gyro_cutoff_hz: at most 22.5 Hz",
        {"x.toml": 'dt = 0.02\nduration = 10.0\nsensors = "typical"'},
    ),
    "sensors-not-a-table": Case(
        ("simulate", "--config", "x.toml"),
        "sensors: expected a preset name or a table",
        {"x.toml": "sensors = 3"},
    ),
    "sensors-option": Case(("simulate", "--sensors", "noisy"), "--sensors: invalid choice"),
    "sweep-sensors-axis": Case(
        ("sweep", "--config", "x.toml"),
        "axes.sensors: unknown 'bad'",
        {"x.toml": '[axes]\nsensors = ["typical", "bad"]'},
    ),
    "sweep-sensors-repeated": Case(
        ("sweep", "--config", "x.toml"),
        "axes.sensors: repeated presets",
        {"x.toml": '[axes]\nsensors = ["typical", "typical"]'},
    ),
    "tune-test-sensors": Case(
        ("tune", "--config", "x.toml"),
        "test.sensors: unknown 'lab'",
        {"x.toml": '[test]\nsensors = ["lab"]'},
    ),
    "tune-sensor-gain-without-sensors": Case(
        ("tune", "--config", "x.toml"),
        "free: sensors.gyro_cutoff_hz tune the sensor model",
        {"x.toml": 'free = ["omega_n", "gyro_cutoff_hz"]'},
    ),
    "tune-resume-with-sensors": Case(
        ("tune", "--out", "runs/x", "--resume", "--sensors", "typical"), "--resume: "
    ),
    # --- post-fault window: no verdict without flight after the fault -------------------------
    "sweep-onset-at-end": Case(
        ("sweep", "--config", "x.toml"),
        "axes.onsets: the last fault",
        {"x.toml": 'duration = 6.0\n[axes]\nfaults = ["F1:*"]\nonsets = [5.99]'},
    ),
    "reproduce-no-steps": Case(("reproduce", "--duration", "0.001"), "whole number of steps"),
    "reproduce-zero": Case(("reproduce", "--duration", "0"), "duration: must be > 0"),
    # --- sizes: refused with the estimate, before anything is built ---------------------------
    "sweep-seeds-1e9": Case(
        ("sweep", "--config", "x.toml"),
        "axes.seeds: must be an integer",
        {"x.toml": "[axes]\nseeds = 1000000000"},
    ),
    "sweep-too-many": Case(
        ("sweep", "--config", "x.toml"),
        "flights; at most",
        {"x.toml": "[axes]\nseeds = 100000\nmass_scale = [0.9, 1.0, 1.1]"},
    ),
    "sweep-sample-huge": Case(
        ("sweep", "--config", "x.toml"),
        "sample: must be an integer",
        {"x.toml": "sample = 1000000000"},
    ),
    "sweep-chunk-huge": Case(
        ("sweep", "--config", "x.toml"),
        "chunk_size: must be",
        {"x.toml": "chunk_size = 1000000000"},
    ),
    "tune-iterations": Case(
        ("tune", "--config", "x.toml"),
        "optimizer.iterations: must be",
        {"x.toml": "[optimizer]\niterations = 1000000000"},
    ),
    "tune-checkpoint-every": Case(
        ("tune", "--config", "x.toml"),
        "checkpoint_every: must be",
        {"x.toml": "[optimizer]\ncheckpoint_every = 10000000000"},
    ),
    "tune-popsize": Case(
        ("tune", "--config", "x.toml"),
        "cmaes.popsize: must be 0 (CMA-ES's default) or an integer from 2 to 4096, got 1000000",
        {"x.toml": "[cmaes]\npopsize = 1000000"},
    ),
    "tune-members": Case(
        ("tune", "--config", "x.toml"),
        "train: 10,000 members",
        {
            "x.toml": "[train]\nfaults = ['F1:1']\nseeds = 1000\n"
            "turbulence = ['light']\nonsets = [1, 1.5, 2, 2.5, 3, 3.5, 4, 4.5, 4.9, 1.2]"
        },
    ),
    "tune-memory": Case(
        ("tune", "--config", "x.toml"),
        "train: gradients of 2,000 members",
        {
            "x.toml": "[flight]\nduration = 100.0\ndt = 0.001\n[optimizer]\n"
            "remat = false\n[train]\nfaults = ['F1:1', 'F1:2']\n"
            "seeds = 1000\nonsets = [1.0]\nturbulence = ['light']"
        },
    ),
    # --- found by an independent hostile review (second round) --------------------------------
    "gains-omega-1e30": Case(
        ("simulate", "--gains", "g.json"),
        "omega_n.roll: must be >= 1e-06 and <= 300.0",
        {"g.json": _gains({"omega_n": {"roll": 1e30, "pitch": 1e30}})},
    ),
    "gains-filter-zero": Case(
        ("simulate", "--controller", "indi", "--gains", "g.json"),
        "accel_filter_bandwidth: must be > 0.0",
        {
            "g.json": json.dumps(
                {"controller": "indi", "tuned": {"accel_filter_bandwidth": {"value": 0}}}
            )
        },
    ),
    "gains-b-hat-tiny": Case(
        ("simulate", "--gains", "g.json"),
        "b_hat_inv.roll: must be",
        {"g.json": _gains({"b_hat_inv": {"roll": 1e-300, "pitch": 1}})},
    ),
    "config-fifo": Case(("simulate", "--config", "c.toml"), "not a regular file", {"c.toml": FIFO}),
    "resume-config-fifo": Case(
        ("tune", "--out", "run", "--resume"),
        "not a regular file",
        {"run": None, "run/config.json": FIFO},
    ),
    "force-deletes-inputs": Case(
        ("simulate", "--config", "hx/my.toml", "--out", "hx", "--force"),
        "an input of this run",
        {"hx": None, f"hx/{MARKER}": "{}", "hx/my.toml": "duration = 1.0"},
    ),
    "force-symlink": Case(
        ("simulate", "--out", "ln", "--force"),
        "symbolic link",
        {"hx": None, f"hx/{MARKER}": "{}", "ln": _link("hx")},
    ),
    "out-empty": Case(("simulate", "--out", ""), "--out: must name a directory"),
    "fault-two-spellings": Case(
        ("sweep", "--config", "x.toml"),
        "listed twice: F1:1",
        {"x.toml": '[axes]\nfaults = ["F1:1", "f1:01"]'},
    ),
    "simulate-huge": Case(
        ("simulate", "--config", "x.toml"),
        "GiB needed",
        {"x.toml": "duration = 3600.0\ndt = 0.0001"},
    ),
    "motor-lag-unresolved": Case(
        ("simulate", "--config", "x.toml"),
        "cannot resolve the motor",
        {"x.toml": "[vehicle]\nmotor_bandwidth = 1000.0"},
    ),
    "tune-motor-lag": Case(
        ("tune", "--config", "x.toml"),
        "flight.dt",
        {"x.toml": "[vehicle]\nmotor_bandwidth = 1000.0"},
    ),
    # --- damaged or foreign resume state ------------------------------------------------------
    "tune-config-list": Case(
        ("tune", "--out", "run", "--resume"),
        "must hold an object",
        {"run": None, "run/config.json": "[1, 2]"},
    ),
    "tune-config-garbage": Case(
        ("tune", "--out", "run", "--resume"),
        "not a valid tune config",
        {"run": None, "run/config.json": '{"method": "sgd"}'},
    ),
    "tune-config-truncated": Case(
        ("tune", "--out", "run", "--resume"),
        "not valid JSON",
        {"run": None, "run/config.json": '{"method": "ad'},
    ),
    "tune-no-checkpoint": Case(
        ("tune", "--out", "run", "--resume"),
        "no checkpoint",
        {"run": None, "run/config.json": "{}"},
    ),
    "tune-checkpoint-state-missing": Case(
        ("tune", "--out", "run", "--resume"),
        "checkpoint/state.npz is missing",
        {"run/checkpoint": None, "run/config.json": "{}", "run/checkpoint/meta.json": "{}"},
    ),
    "sweep-manifest-truncated": Case(
        ("sweep", "--out", "s", "--resume"),
        "sweep.json is not",
        {"s": None, "s/sweep.json": '{"finger'},
    ),
    "sweep-manifest-no-fingerprint": Case(
        ("sweep", "--out", "s", "--resume"),
        "'fingerprint'",
        {"s": None, "s/sweep.json": '{"chunks": 3}'},
    ),
    "sweep-manifest-missing": Case(
        ("sweep", "--out", "s", "--resume"), "sweep.json missing", {"s": None}
    ),
    # --- issue 23: declared ranges at every reader (#1) ---------------------------------------
    "gains-fdi-threshold-1000": Case(
        ("simulate", "--controller", "tdc+fdi", "--gains", "g.json"),
        "outer.fdi.threshold: must be > 0.0 and <= 2.0, got 1000",
        {"g.json": _gains({"outer.fdi.threshold": {"value": 1000}})},
    ),
    "gains-fdi-bandwidth-zero": Case(
        ("simulate", "--controller", "tdc+fdi", "--gains", "g.json"),
        "outer.fdi.bandwidth: must be > 0",
        {"g.json": _gains({"outer.fdi.bandwidth": {"value": 0}})},
    ),
    "gains-fdi-isolation-zero": Case(
        ("sweep", "--config", "x.toml"),
        "outer.fdi.isolation: must be > 0.0 and <= 1.0",
        {
            "x.toml": 'controllers = ["tdc+fdi:g.json"]',
            "g.json": _gains({"outer.fdi.isolation": {"value": 0}}),
        },
    ),
    "gains-position-negative": Case(
        ("certify", "--controller", "tdc+hold", "--gains", "g.json"),
        "outer.position.kp: must be >= 0",
        {"g.json": _gains({"outer.position.kp": {"value": -1}})},
    ),
    "windows-past-a-shorter-duration": Case(
        ("simulate", "--config", "x.toml", "--duration", "35"),
        "windows: [0.0, 10.0, 50.0] reaches past the 35 s flight; shorten the list, or drop",
        {"x.toml": "windows = [0.0, 10.0, 50.0]"},
    ),
    "fault-rate-word": Case(
        ("simulate", "--config", "x.toml"),
        'faults[0].rate: expected "abrupt" or a number > 0 [1/s]',
        {"x.toml": '[[faults]]\nmotor = 1\nonset = 2.0\nrate = "sudden"'},
    ),
    "tune-start-fdi-threshold": Case(
        ("tune", "--config", "x.toml"),
        "start.outer.fdi.threshold: must be > 0.0 and <= 2.0",
        {"x.toml": 'controller = "tdc+fdi"\n[start]\n"outer.fdi.threshold" = 1000'},
    ),
    "tune-start-sensor-gain": Case(
        ("tune", "--config", "x.toml"),
        "start.sensors.gyro_cutoff_hz: must be >= 0.0 and <= 1000.0",
        {"x.toml": 'sensors = "typical"\n[start]\n"sensors.gyro_cutoff_hz" = 5000'},
    ),
    "tune-adversarial-without-envelope": Case(
        ("tune", "--config", "x.toml"),
        "adversarial: the worst cases are searched inside an envelope",
        {"x.toml": "[adversarial]\nmembers = 4"},
    ),
    "config-outer-gain-huge": Case(
        ("simulate", "--config", "x.toml"),
        "tdc.climb_kp: must be >= 0.0 and <= 1000.0",
        {"x.toml": "[tdc]\nclimb_kp = 5000.0"},
    ),
    "config-sensor-gain-range": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.attitude_kp: must be >= 0.0 and <= 20.0",
        {"x.toml": '[sensors]\npreset = "typical"\nattitude_kp = 50.0'},
    ),
    "batch-row-motor-lag": Case(
        ("tune", "--batch", "v.csv"),
        "--batch: row 1 (fast): vehicle.motor_bandwidth",
        {"v.csv": "name,motor_bandwidth\nfast,1000\n"},
    ),
    # --- issue 23: what makes a flight invalid, in every command (#2) -------------------------
    "sweep-cutoff-for-dt": Case(
        ("sweep", "--config", "x.toml"),
        "axes.sensors: typical (its gyro_cutoff_hz): at most 9 Hz",
        {"x.toml": 'dt = 0.05\n[axes]\nsensors = ["typical"]'},
    ),
    "tune-cutoff-for-dt": Case(
        ("tune", "--config", "x.toml"),
        "train.sensors: typical (its gyro_cutoff_hz): at most 9 Hz",
        {"x.toml": 'sensors = "typical"\n[flight]\ndt = 0.05'},
    ),
    "batch-cutoff-for-dt": Case(
        ("tune", "--batch", "v.csv", "--config", "x.toml"),
        "train.sensors: typical (its gyro_cutoff_hz)",
        {"v.csv": "mass\n1.5\n", "x.toml": 'sensors = "typical"\n[flight]\ndt = 0.05'},
    ),
    "reproduce-motor-lag": Case(
        ("reproduce", "--config", "x.toml"),
        "cannot resolve the motor",
        {"x.toml": "[vehicle]\nmotor_bandwidth = 1000.0"},
    ),
    "certify-motor-lag": Case(
        ("certify", "--config", "x.toml"),
        "cannot resolve the motor",
        {"x.toml": "[vehicle]\nmotor_bandwidth = 1000.0"},
    ),
    "sweep-motor-lag": Case(
        ("sweep", "--config", "x.toml"),
        "cannot resolve the motor",
        {"x.toml": "[vehicle]\nmotor_bandwidth = 1000.0"},
    ),
    # --- issue 23: one controller, one spelling (#3) ------------------------------------------
    "sweep-controller-feature-order": Case(
        ("sweep", "--config", "x.toml"),
        "'tdc+fdi+hold' and 'tdc+hold+fdi' are one controller (tdc+fdi+hold)",
        {"x.toml": 'controllers = ["tdc+fdi+hold", "tdc+hold+fdi"]'},
    ),
    "sweep-controller-implied-wls": Case(
        ("sweep", "--config", "x.toml"),
        "'tdc+fdi' and 'tdc+fdi+wls' are one controller (tdc+fdi)",
        {"x.toml": 'controllers = ["tdc+fdi", "tdc+fdi+wls"]'},
    ),
    "sweep-turbulence-alias": Case(
        ("sweep", "--config", "x.toml"),
        "axes.turbulence: 'calm' and 'off' are one value",
        {"x.toml": '[axes]\nturbulence = ["calm", "off"]'},
    ),
    "sweep-onsets-twice": Case(
        ("sweep", "--config", "x.toml"),
        "axes.onsets: 2 is listed twice",
        {"x.toml": "[axes]\nonsets = [2, 2.0]"},
    ),
    "gains-two-spellings": Case(
        ("simulate", "--gains", "g.json"),
        "names the gain omega_n twice ('omega_n' and 'tdc.omega_n')",
        {
            "g.json": _gains(
                {"omega_n": {"roll": 1, "pitch": 1}, "tdc.omega_n": {"roll": 2, "pitch": 2}}
            )
        },
    ),
    # --- issue 23: one bad input, one line: environment notices wait for the input (#5) -------
    "cache-dir-under-file": Case(
        ("simulate", "--config", "x.toml"),
        "duration: must be > 0",
        {"x.toml": "duration = -1"},
        env={"HEXAJAX_NO_CACHE": "", "HEXAJAX_CACHE_DIR": f"{USER_FILE}/cache"},
    ),
    "cache-dir-unknown-user": Case(
        ("sweep", "--config", "x.toml"),
        "duration: must be >= 1",
        {"x.toml": "duration = -1"},
        env={"HEXAJAX_NO_CACHE": "", "HEXAJAX_CACHE_DIR": "~nosuchuser0/cache"},
    ),
    "xdg-cache-under-file": Case(
        ("tune", "--config", "x.toml"),
        "seed: must be an integer",
        {"x.toml": "seed = -1"},
        env={"HEXAJAX_NO_CACHE": "", "HEXAJAX_CACHE_DIR": "", "XDG_CACHE_HOME": USER_FILE},
    ),
    # --- PX4 parameter files and export (docs/px4.md) ----------------------------------------
    "px4-params-out-of-range": Case(
        ("simulate", "--config", "x.toml"),
        "MC_ROLLRATE_P must be >= 0.01 and <= 0.5",
        {
            "x.toml": 'controller = "px4"\n[px4]\nparams = "my.params"\n',
            "my.params": "1\t1\tMC_ROLLRATE_P\t3\t9\n",
        },
    ),
    "px4-params-binary": Case(
        ("tune", "--config", "x.toml"),
        "is a binary file",
        {"x.toml": 'controller = "px4"\n[px4]\nparams = "my.params"\n', "my.params": b"\x00\x01"},
    ),
    "px4-params-geometry-missing": Case(
        ("certify", "--params", "my.params"),
        "CA_ROTOR1_PX is not set",
        {
            "my.params": "1\t1\tCA_ROTOR_COUNT\t6\t6\n1\t1\tCA_ROTOR0_PX\t1\t9\n"
            "1\t1\tCA_ROTOR0_PY\t0\t9\n1\t1\tCA_ROTOR0_KM\t0.05\t9\n"
        },
    ),
    "px4-params-with-tdc": Case(
        ("certify", "--params", "my.params", "--controller", "tdc"),
        "flies the px4 controller",
        {"my.params": "1\t1\tMC_ROLL_P\t6\t9\n"},
    ),
    "px4-table-unknown": Case(
        ("simulate", "--config", "x.toml"),
        "px4.MC_ROLL_PP: not a PX4 parameter",
        {"x.toml": 'controller = "px4"\n[px4]\nMC_ROLL_PP = 6\n'},
    ),
    "px4-rotor-count-mismatch": Case(
        ("simulate", "--config", "x.toml"),
        "CA_ROTOR_COUNT",
        {
            "x.toml": 'controller = "px4"\n[vehicle]\nlayout = "PNPNPN"\n'
            '[px4]\nparams = "q.params"\n',
            "q.params": "".join(
                f"param set CA_ROTOR{i}_{a} {v}\n"
                for i, r in enumerate(QUAD)
                for a, v in zip(("PX", "PY", "KM"), r)
            )
            + "param set CA_ROTOR_COUNT 4\n",
        },
    ),
    "certify-dt-zero": Case(("certify", "--dt", "0"), "--dt: must be >= 0.0001 and <= 0.05 s"),
    "certify-dt-steps": Case(
        ("certify", "--dt", "0.007"), "--duration: must be a whole number of steps of --dt = 0.007"
    ),
    "px4-export-not-px4": Case(
        ("export", "--px4", "gains.json"),
        "only px4 gains export",
        {"gains.json": '{"controller": "tdc", "tuned": {}}'},
    ),
    "px4-export-foreign-out": Case(
        ("export", "--px4", "gains.json", "--out", USER_FILE, "--force"),
        "not written by hexajax",
        {"gains.json": '{"controller": "px4", "tuned": {}, "vehicle": {}}'},
    ),
    # --- issue 29 #1: a gains file is checked in one place, for every command ----------------
    "quad-gains-simulate": Case(
        ("simulate", "--controller", "px4", "--gains", "g.json"),
        "--gains: g.json: px4.CA_ROTOR_COUNT is 4, the vehicle has 6 rotors",
        {"g.json": QUAD_GAINS},
    ),
    "quad-gains-certify": Case(
        ("certify", "--gains", "g.json"),
        "CA_ROTOR_COUNT is 4, the vehicle has 6",
        {"g.json": QUAD_GAINS},
    ),
    "quad-gains-sweep": Case(
        ("sweep", "--config", "s.toml"),
        "CA_ROTOR_COUNT is 4, the vehicle has 6",
        {"g.json": QUAD_GAINS, "s.toml": 'controllers = ["px4:g.json"]'},
    ),
    "export-out-fifo": Case(
        ("export", "--px4", "gains.json", "--out", "f.params", "--force"),
        "is not a regular file",
        {"gains.json": PX4_GAINS, "f.params": FIFO},
    ),
    "export-out-fifo-no-force": Case(
        ("export", "--px4", "gains.json", "--out", "f.params"),
        "is not a regular file",
        {"gains.json": PX4_GAINS, "f.params": FIFO},
    ),
    "export-out-directory": Case(
        ("export", "--px4", "gains.json", "--out", "d"),
        "is a directory",
        {"gains.json": PX4_GAINS, "d": None},
    ),
    # --- issue 29 #3: certification fidelity ---------------------------------------------------
    "gains-sensor-cutoff-above-dt-simulate": Case(
        ("simulate", "--gains", "g.json"),
        "sensors.tuned.gyro_cutoff_hz: at most 45 Hz",
        {"g.json": tdc_gains(sensors={"tuned": {"gyro_cutoff_hz": 80}})},
    ),
    "gains-sensor-cutoff-above-dt-certify": Case(
        ("certify", "--gains", "g.json", "--dt", "0.02", "--duration", "4"),
        "sensors.tuned.gyro_cutoff_hz: at most 22.5 Hz",
        {"g.json": tdc_gains(sensors={"tuned": {"gyro_cutoff_hz": 30}})},
    ),
    "gains-sensor-garbage-simulate": Case(
        ("simulate", "--gains", "g.json"),
        "--gains: g.json: sensors must be a table",
        {"g.json": tdc_gains(sensors=[1, 2])},
    ),
    "gains-sensor-unknown-reproduce": Case(
        ("reproduce", "--gains", "g.json"),
        "unknown sensor gain 'bogus'",
        {"g.json": tdc_gains(sensors={"tuned": {"bogus": 1}})},
    ),
    "certify-envelope-uncontrollable": Case(
        ("certify", "--envelope", "e.toml"),
        "envelope.faults: no fault set (F1:1+F1:2+F1:3)",
        {"e.toml": '[envelope]\nfaults = ["F1:1+F1:2+F1:3"]'},
    ),
    "tune-envelope-uncontrollable": Case(
        ("tune", "--config", "x.toml"),
        "envelope.faults: no fault set (F1:1+F1:2+F1:3)",
        {"x.toml": 'sensors = "typical"\n[envelope]\nfaults = ["F1:1+F1:2+F1:3"]'},
    ),
    # --- issue 29 #4: paths inside a config are relative to it --------------------------------
    "config-params-relative-to-config": Case(
        ("simulate", "--config", "sub/x.toml"),
        "sub/p.params: MC_ROLLRATE_P must be",
        {
            "sub": None,
            "sub/x.toml": 'controller = "px4"\n[px4]\nparams = "p.params"\n',
            "sub/p.params": "1\t1\tMC_ROLLRATE_P\t3\t9\n",
        },
    ),
    # --- issue 29 #5: one meaning per parameter file -----------------------------------------
    "params-conflicting-rows": Case(
        ("certify", "--params", "p.params"),
        "line 2: MC_ROLL_P = 7.0, but line 1 sets it to 6.0",
        {"p.params": "1\t1\tMC_ROLL_P\t6\t9\n1\t1\tMC_ROLL_P\t7\t9\n"},
    ),
    "params-conflicting-branches": Case(
        ("certify", "--params", "p.sh"),
        "line 5: MC_ROLL_P = 5.0, but line 3 sets it to 6.0",
        {
            "p.sh": "if [ $AUTOCNF = yes ]\nthen\n\tparam set MC_ROLL_P 6\nelse\n"
            "\tparam set MC_ROLL_P 5\nfi\n"
        },
    ),
    "params-two-vehicles": Case(
        ("certify", "--params", "p.params"),
        "several vehicles (ids 1, 2)",
        {"p.params": "1\t1\tMC_ROLL_P\t6\t9\n2\t1\tMC_PITCH_P\t6\t9\n"},
    ),
    "params-other-component-only": Case(
        ("certify", "--params", "p.params"),
        "only components 154, not the autopilot's 1",
        {"p.params": "1\t154\tMC_ROLL_P\t6\t9\n"},
    ),
    "params-lower-case-checked": Case(
        ("certify", "--params", "p.params"),
        "MC_ROLL_P must be >= 0 and <= 12",
        {"p.params": "1\t1\tmc_roll_p\t60\t9\n"},
    ),
    "params-empty": Case(
        ("certify", "--params", "p.params"), "sets no parameters", {"p.params": ""}
    ),
    "params-comments-only": Case(
        ("certify", "--params", "p.params"),
        "sets no parameters",
        {"p.params": "# Onboard parameters\n#\n"},
    ),
    "params-bad-type": Case(
        ("certify", "--params", "p.params"),
        "type '4' of MC_ROLL_P is not a PX4 parameter type",
        {"p.params": "1\t1\tMC_ROLL_P\t6\t4\n"},
    ),
    "params-wrong-type": Case(
        ("certify", "--params", "p.params"),
        "CA_ROTOR_COUNT has type 9 (REAL32); PX4's",
        {"p.params": "1\t1\tCA_ROTOR_COUNT\t6\t9\n"},
    ),
    "params-digits-shown": Case(
        ("certify", "--params", "p.params"),
        "<= 0.5 (PX4's range), got 0.5000005",
        {"p.params": "1\t1\tMC_ROLLRATE_P\t0.5000005\t9\n"},
    ),
    # --- issue 29 #6: geometry against the vehicle --------------------------------------------
    "params-typhoon-on-firefly": Case(
        ("certify", "--params", "ty.params"),
        "CA_ROTOR4_KM = 0.05, but the vehicle's rotor 5 "
        "turns clockwise (KM sign -): the parameters are of another airframe or motor order; no "
        "--config was given, so the vehicle is the default one",
        {"ty.params": (ROOT / "examples" / "typhoon_h480.params").read_text()},
    ),
    "params-rotors-swapped": Case(
        ("certify", "--params", "ty.params", "--config", "ty.toml"),
        "is not where the vehicle's rotor 1 is",
        {"ty.params": _typhoon_params(swap=(0, 3)), "ty.toml": TYPHOON},
    ),
    "params-every-km-zero": Case(
        ("certify", "--params", "ty.params", "--config", "ty.toml"),
        "cannot produce roll, pitch, yaw",
        {"ty.params": _typhoon_params(km=0.0), "ty.toml": TYPHOON},
    ),
    "params-rotors-at-centre": Case(
        ("simulate", "--config", "x.toml"),
        "weakest: roll",
        {
            "ty.params": _typhoon_params(position=0.0),
            "x.toml": 'controller = "px4"\n[vehicle]\npreset = "typhoon_h480"\n'
            '[px4]\nparams = "ty.params"\n',
        },
    ),
    "params-positions-huge": Case(
        ("certify", "--params", "ty.params", "--config", "ty.toml"),
        "CA_ROTOR0_PY must be from -100 to 100 (PX4's range), got 1e+30",
        {"ty.params": _typhoon_params(scale=1e30), "ty.toml": TYPHOON},
    ),
    # --- issue 29 #7: physical bounds by the physics -------------------------------------------
    "vehicle-thrust-to-weight": Case(
        ("simulate", "--config", "x.toml"),
        "vehicle.thrust_to_weight: the vehicle's n T(Ω_max) / (m g) is 377.568",
        {"x.toml": "[vehicle]\nthrust_coeff_linear = 1.0"},
    ),
    "vehicle-too-weak-certify": Case(
        ("certify", "--config", "x.toml"),
        "vehicle.thrust_to_weight",
        {"x.toml": "[vehicle]\nmass = 5.0"},
    ),
    "sensors-truth-half": Case(
        ("simulate", "--config", "x.toml"),
        "sensors.truth: must be 0 (the sensor model) or 1",
        {"x.toml": '[sensors]\npreset = "typical"\ntruth = 0.5'},
    ),
    # --- issue 29 #8: messages name what the user gave ----------------------------------------
    "envelope-huge-int-named": Case(
        ("certify", "--envelope", "e.toml"),
        "--envelope: e.toml holds a number with more digits",
        {"e.toml": "[envelope]\nmass_scale = [1, " + "9" * 5000 + "]"},
    ),
    "gains-bad-spec-named": Case(
        ("certify", "--gains", "g.json"),
        "--gains: g.json: spec: unknown feature 'bogus'",
        {"g.json": json.dumps({"controller": "tdc", "spec": "tdc+bogus", "tuned": {}})},
    ),
    "export-out-empty": Case(
        ("export", "--px4", "gains.json", "--out", ""),
        "--out: must name a .params file, got ''",
        {"gains.json": PX4_GAINS},
    ),
    # --- issue 29: a hostile pass's variants of the classes above -----------------------------
    "px4-gains-rotor-count-nan-export": Case(
        ("export", "--px4", "g.json"),
        "px4 must be a table of finite parameter numbers",
        {"g.json": QUAD_GAINS.replace('"CA_ROTOR_COUNT": 4', '"CA_ROTOR_COUNT": NaN')},
    ),
    "px4-gains-rotor-count-inf-sweep": Case(
        ("sweep", "--config", "s.toml"),
        "px4 must be a table of finite parameter numbers",
        {
            "g.json": QUAD_GAINS.replace('"CA_ROTOR_COUNT": 4', '"CA_ROTOR_COUNT": Infinity'),
            "s.toml": 'controllers = ["px4:g.json"]',
        },
    ),
    "vehicle-rotors-on-one-arm": Case(
        ("simulate", "--config", "x.toml"),
        "cannot produce roll, pitch and the collective",
        {"x.toml": "[vehicle]\narm_angles_deg = [0, 0, 0, 0]\nspin_signs = [1, -1, 1, -1]"},
    ),
    "vehicle-rotors-on-one-arm-acai": Case(
        ("acai", "--config", "x.toml"),
        "cannot produce roll, pitch and the collective",
        {"x.toml": "[vehicle]\narm_angles_deg = [0, 0, 180, 180]\nspin_signs = [1, -1, 1, -1]"},
    ),
    "lock-name-is-a-users-file": Case(
        ("export", "--px4", "gains.json", "--out", "px4.params"),
        "was not written by hexajax",
        {"gains.json": PX4_GAINS, ".px4.params.hexajax.lock": "mine\n"},
    ),
    "px4-gains-cutoff-above-dt-simulate": Case(
        ("simulate", "--controller", "px4", "--gains", "g.json"),
        "--gains: g.json: px4.IMU_GYRO_CUTOFF: at most 45 Hz",
        {
            "g.json": json.dumps(
                {"controller": "px4", "tuned": {"imu_gyro_cutoff": {"value": 300, "unit": "Hz"}}}
            )
        },
    ),
    "simulate-out-error-comes-alone": Case(
        ("simulate", "--sensors", "typical", "--out", "mine"),
        "already exists and was not",
        {"mine": None},
    ),
    "cutoff-digits-shown": Case(
        ("simulate", "--config", "x.toml"),
        "at most 45 Hz (0.45 × the 100 Hz control rate of dt = 0.01 s), got 45.0001",
        {"x.toml": '[sensors]\npreset = "typical"\ngyro_cutoff_hz = 45.0001'},
    ),
    "thrust-to-weight-digits-shown": Case(
        ("certify", "--config", "x.toml"),
        "is 1.04999; must be from 1.05 to 20",
        {"x.toml": "[vehicle]\nmass = 4.3719"},
    ),
    "certify-envelope-file-named": Case(
        ("certify", "--envelope", "e.toml"),
        "--envelope: e.toml: unknown key 'vehicle'",
        {"e.toml": "[vehicle]\nmass = 1.5"},
    ),
    "certify-config-file-named": Case(
        ("certify", "--config", "c.toml"),
        "--config: c.toml: unknown key 'envelope'",
        {"c.toml": '[envelope]\nsensors = ["ideal"]'},
    ),
    "certify-config-option": Case(
        ("certify", "--config", "c.toml"),
        "--config: c.toml: certify.members: must be an integer from 1 to 65536, got 0",
        {"c.toml": "[certify]\nmembers = 0"},
    ),
    "certify-config-option-unknown": Case(
        ("certify", "--config", "c.toml"),
        "--config: c.toml: certify: unknown key 'member'; allowed: adversarial_starts",
        {"c.toml": "[certify]\nmember = 10"},
    ),
    "certify-config-manoeuvre": Case(
        ("certify", "--config", "c.toml"),
        "certify.manoeuvre: unknown 'loop'; allowed: hold, steps",
        {"c.toml": '[certify]\nmanoeuvre = "loop"'},
    ),
    "certify-config-whole-steps": Case(
        ("certify", "--config", "c.toml"),
        "--config: c.toml: certify.duration: must be a whole number of steps of certify.dt = 0.01, "
        "got 6.005",
        {"c.toml": "[certify]\nduration = 6.005"},
    ),
    "certify-option-over-config": Case(
        ("certify", "--config", "c.toml", "--rms-deg", "0"),
        "--rms-deg: must be >= 0.001 and <= 90.0 deg, got 0.0",
        {"c.toml": "[certify]\nrms_deg = 4.0"},
    ),
    "sweep-gains-file-named": Case(
        ("sweep", "--config", "s.toml"),
        "/g.json: px4.CA_ROTOR_COUNT is 4",
        {"g.json": QUAD_GAINS, "s.toml": 'controllers = ["px4:g.json"]'},
    ),
    "export-gains-vehicle-named": Case(
        ("export", "--px4", "g.json"),
        "--px4: g.json: vehicle.thrust_to_weight",
        {"g.json": json.dumps({"controller": "px4", "tuned": {}, "vehicle": {"mass": 50.0}})},
    ),
    "gains-value-file-named": Case(
        ("certify", "--gains", "g.json"),
        "--gains: g.json: omega_n.roll: must be",
        {"g.json": '{"controller": "tdc", "tuned": {"omega_n": {"roll": NaN, "pitch": 1}}}'},
    ),
    "params-underscore-digits": Case(
        ("certify", "--params", "p.params"),
        "MC_ROLL_P = '6_5' is not a number",
        {"p.params": "1\t1\tMC_ROLL_P\t6_5\t9\n"},
    ),
    "certify-dt-named-in-motor-lag": Case(
        ("certify", "--config", "x.toml", "--dt", "0.05", "--duration", "6"),
        "× --dt 0.05 s",
        {"x.toml": "[vehicle]\nmotor_bandwidth = 60.0"},
    ),
    "export-vehicle-other-airframe": Case(
        ("export", "--px4", "gains.json", "--vehicle", "quad.toml"),
        "--vehicle: quad.toml is not the airframe the gains were tuned for: CA_ROTOR_COUNT is 6",
        {
            "gains.json": PX4_GAINS,
            "quad.toml": "[vehicle]\narm_angles_deg = [45, 135, 225, 315]\n"
            "spin_signs = [1, -1, 1, -1]",
        },
    ),
}


def _lay_out(case: Case, d: Path) -> None:
    (d / USER_FILE).write_text("my work\n")
    for name, content in case.files.items():
        path = d / name
        if content is None:
            path.mkdir(parents=True, exist_ok=True)
        elif content == FIFO:
            os.mkfifo(path)
        elif isinstance(content, tuple):
            path.symlink_to(content[1])
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    if case.needs_non_root:
        for name in case.files:
            os.chmod(d / name, 0o500 if (d / name).is_dir() else 0o000)


def _snapshot(d: Path) -> dict:
    return {p.relative_to(d): p.lstat().st_mtime_ns for p in d.rglob("*")}


@pytest.mark.parametrize("name", list(CASES))
def test_fault_injection_case(name, tmp_path, capsys, monkeypatch):
    case = CASES[name]
    if case.needs_non_root and IS_ROOT:
        pytest.skip("root bypasses file permissions")
    d = tmp_path / "work"
    d.mkdir()
    _lay_out(case, d)
    monkeypatch.chdir(d)
    for key, value in case.env.items():
        monkeypatch.setenv(key, value)
    before = _snapshot(d)
    try:
        code = main([a.format(d=d) for a in case.argv])
    except SystemExit as e:  # argparse's own errors (already one line)
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == case.status, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert case.message in err, err
    after = _snapshot(d)
    assert after == before, "files were created, changed or removed"


def test_force_refuses_the_home_directory(tmp_path, capsys, monkeypatch):
    home = tmp_path / "home"
    home.mkdir()
    (home / MARKER).write_text("{}")  # even one that looks like ours
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(home))
    assert main(["sweep", "--out", str(home), "--force"]) == 2
    assert "home directory" in capsys.readouterr().err and (home / MARKER).exists()


def test_force_replaces_what_hexajax_wrote_and_permissions_match(tmp_path):
    from hexajax import rundir

    fresh = rundir.fresh(tmp_path / "a", command="test")
    with rundir.staged(tmp_path / "b", command="test") as tmp:
        (tmp / "x.txt").write_text("1")
    assert (fresh.stat().st_mode & 0o777) == ((tmp_path / "b").stat().st_mode & 0o777)
    with rundir.staged(tmp_path / "b", force=True, command="test") as tmp:
        (tmp / "y.txt").write_text("2")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [MARKER, "y.txt"]


def test_stale_staging_of_a_killed_run_is_removed(tmp_path):
    from hexajax import rundir

    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead_pid = int(proc.stdout)
    stale = tmp_path / f".run.abc{rundir.STAGING_SUFFIX}"
    stale.mkdir()
    marker = dict(pid=dead_pid, host=socket.gethostname(), command="simulate")
    (stale / MARKER).write_text(json.dumps(marker))
    foreign = tmp_path / f".run.def{rundir.STAGING_SUFFIX}"  # not ours: left alone
    foreign.mkdir()
    with rundir.staged(tmp_path / "run", command="test"):
        pass
    assert not stale.exists() and foreign.exists() and (tmp_path / "run").is_dir()


def _hold_lock(out) -> subprocess.Popen:
    """Another process that holds ``out``'s lock (it prints "locked" once it does)."""
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from hexajax import rundir\n"
            "with rundir.lock(sys.argv[1]):\n print('locked', flush=True); time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )


def test_second_process_on_the_same_run_is_refused(tmp_path):
    from hexajax import rundir
    from hexajax.errors import OutputError

    out = rundir.fresh(tmp_path / "run", command="test")
    holder = _hold_lock(out)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match="in use by another hexajax process"):
            with rundir.lock(out):
                pass
    finally:
        holder.kill()
        holder.wait()
    with rundir.lock(out):  # released with the process, however it ended
        pass


def test_sinking_before_take_off_is_a_ground_crash():
    import jax.numpy as jnp

    from hexajax.dynamics import Body
    from hexajax.metrics import CRASH_REASONS, crash_reason

    def body(z):
        one, zero = jnp.ones(()), jnp.zeros(())
        return Body(
            (zero, zero, jnp.asarray(z)),
            (zero,) * 3,
            (one, zero, zero, zero),
            (zero,) * 3,
            (zero,) * 6,
        )

    never_flew, no = jnp.zeros((), bool), jnp.zeros((), bool)
    assert CRASH_REASONS[int(crash_reason(body(-0.05), never_flew, no))] == "none"  # on the pad
    assert CRASH_REASONS[int(crash_reason(body(-0.5), never_flew, no))] == "ground"  # too heavy


def test_mixed_wildcards_assign_every_rotor_order():
    from hexajax import fault_sets

    mixed = fault_sets.expand("F1:*+F2:*:0.5")
    assert len(mixed) == 30 and "F1:2+F2:1:0.5" in mixed and "F1:1+F2:2:0.5" in mixed
    assert len(fault_sets.expand("F1:*+F1:*")) == 15  # identical faults: unordered pairs
    assert fault_sets.expand("f1:01") == ["F1:1"]


def test_acai_json_is_valid_json_for_degenerate_health(capsys):
    assert main(["acai", "--health", "0,0,0,0,0,0", "--json", "--no-yaw"]) == 0
    result = json.loads(capsys.readouterr().out)  # no -Infinity / NaN tokens
    assert result["controllable"] is False


# --- corrupted tune checkpoints (built by hand: nothing compiles) -----------------------------


@pytest.fixture(scope="module")
def checkpoint_run(tmp_path_factory):
    """A tune run directory as a run interrupted at step 0 leaves it."""
    import jax

    from hexajax.config import load
    from tuning import checkpoint, run
    from tuning import config as tune_config

    d = tmp_path_factory.mktemp("ckpt")
    (d / "tiny.toml").write_text(TINY_TUNE)
    cfg = tune_config.build(load(d / "tiny.toml"))
    out = d / "run"
    run.prepare_output(out, resume=False, force=False)
    (out / "config.json").write_text(json.dumps(cfg.raw))
    problem = run.setup(cfg)
    method = run.make_method(problem)
    z0 = problem.space.flatten(problem.z0)
    state = dict(search=method.init(z0, jax.random.PRNGKey(cfg.seed)), selected_z=z0)
    meta = dict(
        step=0,
        rollouts=0,
        wall_s=0.0,
        best_val=1.0,
        history=[],
        fingerprint=run._fingerprint(cfg),
        method=method.name,
    )
    checkpoint.save(out / run.CHECKPOINT_DIR, state, meta)
    return out, state, meta


def _damage(kind, ckpt: Path, state: dict, meta: dict):
    from tuning import checkpoint

    if kind == "truncated-npz":
        data = (ckpt / checkpoint.STATE).read_bytes()
        (ckpt / checkpoint.STATE).write_bytes(data[: len(data) // 2])
    elif kind == "empty-npz":
        (ckpt / checkpoint.STATE).write_bytes(b"")
    elif kind == "bad-meta":
        (ckpt / checkpoint.META).write_text('{"step": "zero"}')
    elif kind == "meta-list":
        (ckpt / checkpoint.META).write_text("[]")
    elif kind == "edited-meta":  # valid JSON, right keys, but not what hexajax wrote
        edited = json.loads((ckpt / checkpoint.META).read_text())
        (ckpt / checkpoint.META).write_text(json.dumps(dict(edited, history=[1, "x"])))
    elif kind == "nan-z":  # a consistent checkpoint (checksum rewritten) with a NaN in it
        search = state["search"]._replace(z=np.full_like(state["search"].z, np.nan))
        checkpoint.save(ckpt, dict(state, search=search), meta)
    elif kind == "short-z":
        checkpoint.save(
            ckpt, dict(state, search=state["search"]._replace(z=state["search"].z[:3])), meta
        )
    elif kind == "missing-entry":
        checkpoint.save(ckpt, {k: v for k, v in state.items() if k != "selected_z"}, meta)


DAMAGE = {
    "truncated-npz": "does not match meta.json",
    "empty-npz": "does not match meta.json",
    "bad-meta": "not a hexajax checkpoint",
    "meta-list": "must hold an object",
    "edited-meta": "was edited or damaged",
    "nan-z": "'search.z' holds non-finite values",
    "short-z": "'search.z' has shape (3,)",
    "missing-entry": "missing ['selected_z']",
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_damaged_tune_checkpoint_is_one_line(kind, checkpoint_run, tmp_path, capsys):
    import shutil

    from tuning import run

    src, state, meta = checkpoint_run
    out = tmp_path / "run"
    shutil.copytree(src, out)
    _damage(kind, out / run.CHECKPOINT_DIR, state, meta)
    assert main(["tune", "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and DAMAGE[kind] in err, err


# --- flights: a non-finite state is a crash, with its own reason ------------------------------


def test_non_finite_state_is_a_crash_not_a_frozen_flight():
    import jax

    import hexajax as hj
    from hexajax.io import metrics_dict

    v = hj.VehicleParams.default()
    calm = hj.Scenario.hover(v, duration=1.0, faults=hj.Faults.none(), wind=hj.Wind.calm())
    # 1e200 m/s: its drag overflows float64 (the CLI's float32 overflows at 1e20)
    storm = hj.Wind(gust_amplitude=np.array([1e200, 0.0, 0.0]), gust_onset=0.2, gust_duration=0.5)
    batch = hj.stack([calm, dataclasses.replace(calm, wind=storm), calm])
    paper = hj.TDC.paper(v)
    absurd = hj.TDC(dataclasses.replace(paper.gains, omega_n=np.array([1e200, 1e200])))
    controllers = hj.stack([paper, paper, absurd])  # an infinite demand, not rotors at rest
    m = hj.simulate_ensemble(
        v,
        controllers,
        batch,
        jax.random.split(jax.random.PRNGKey(0), 3),
        batched=("controller", "scenario", "key"),
    )
    np.testing.assert_array_equal(np.asarray(m.crashed), [False, True, True])
    stormy, wild = metrics_dict(hj.member(m, 1)), metrics_dict(hj.member(m, 2))
    assert stormy["crash_reason"] == "non_finite" and 0.2 <= stormy["crash_time_s"] < 0.5
    assert wild["crash_reason"] == "non_finite" and wild["crash_time_s"] <= 0.02
    assert metrics_dict(hj.member(m, 0))["crash_reason"] == "none"
    # NaN only where declared: an interval not flown, and the whole flight's recovery time.
    from hexajax.metrics import WINDOWED

    flown = np.asarray(m.flown)
    for name in WINDOWED:
        expected = ~flown.copy()
        if name == "recovery_time_s":
            expected[:, 0] = True
        np.testing.assert_array_equal(
            np.isnan(np.asarray(getattr(m, name), float)), expected, err_msg=name
        )
    others = [getattr(m, f.name) for f in dataclasses.fields(m) if f.name not in WINDOWED]
    for leaf in jax.tree.leaves(others):
        assert not np.any(np.isnan(np.asarray(leaf, float)))


# --- interrupts: a real process, a real signal --------------------------------------------------


def _start(argv, cwd, cache=None, compiles=False):
    """The CLI in a process of its own; ``cache``: its persistent compilation cache there (a
    second run loads what the first compiled, as a user's does); ``compiles``: without the
    test run's shared cache (scripts/test.sh), so that the process compiles for itself."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    if compiles:
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if cache is not None:
        env.update(HEXAJAX_NO_CACHE="0", HEXAJAX_CACHE_DIR=str(cache))
    return subprocess.Popen(
        [sys.executable, "-m", "hexajax.cli", *argv],
        cwd=cwd,
        env=env,
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )


def _wait_for(proc, text, timeout=120):
    """Read stderr lines until one contains ``text``; returns what was read."""
    seen, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return seen
    raise AssertionError(f"never saw {text!r}: {''.join(seen)}")


@pytest.mark.parametrize(
    "signum, when",
    [(signal.SIGINT, "compile"), (signal.SIGTERM, "compile"), (signal.SIGINT, "start-up")],
)
def test_signal_exits_cleanly_and_leaves_nothing(signum, when, tmp_path):
    # Its own compile: one loaded from the shared cache would let the signal land after it.
    proc = _start(["simulate", "--duration", "2", "--out", "run"], tmp_path, compiles=True)
    if when == "compile":
        _wait_for(proc, "compiling")
        time.sleep(0.5)  # inside XLA's compile
    else:
        time.sleep(0.3)  # while jax loads (was swallowed by a gc callback: the run went on)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 128 + signum, err  # not 139 (segfault), not 0 (swallowed)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert list(tmp_path.iterdir()) == [], "no output, no hidden staging directory"


def test_interrupted_tune_resumes_and_finishes(tmp_path):
    # CMA-ES: the same resume path as adam (tested bit for bit in test_tuning.py), no gradient
    # to compile; 400 rollouts of 1 member in populations of 2 = 200 steps (enough that the
    # interrupt lands inside the search on a loaded machine: with 20 it once came too late)
    tiny = TINY_TUNE.replace("iterations = 40", "iterations = 400")
    (tmp_path / "tiny.toml").write_text('method = "cmaes"\n' + tiny + "[cmaes]\npopsize = 2\n")
    cache = tmp_path / "cache"
    argv = ["tune", "--config", "tiny.toml", "--out", "run", "--no-progress"]
    proc = _start(argv, tmp_path, cache)
    _wait_for(proc, "compiling")
    meta = tmp_path / "run" / "checkpoint" / "meta.json"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:  # wait until the search has taken a few steps
        try:
            if json.loads(meta.read_text())["step"] >= 2:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err, err
    step = json.loads(meta.read_text())["step"]
    assert 2 <= step < 200
    done = _start(["tune", "--out", "run", "--resume", "--no-progress"], tmp_path, cache)
    _, err = done.communicate(timeout=300)
    assert done.returncode == 0, err
    assert (tmp_path / "run" / "summary.json").exists()
    history = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert len(history) == 1 + 1 + 200  # header, step 0, every step once


def test_a_byte_order_mark_is_not_part_of_the_first_field(tmp_path):
    # What Excel writes ("CSV UTF-8"): the BOM must not turn 'mass' into '\ufeffmass'.
    from tuning import variants

    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain.write_text("name,mass\na,1.6\n", encoding="utf-8")
    marked.write_text("name,mass\na,1.6\n", encoding="utf-8-sig")
    rows_plain, vehicles_plain = variants.read(plain)
    rows_marked, vehicles_marked = variants.read(marked)
    assert list(rows_marked.columns) == list(rows_plain.columns)
    assert float(vehicles_marked[0].mass) == float(vehicles_plain[0].mass) == 1.6


def test_waypoints_refuse_empty_and_mismatched_schedules():
    import hexajax as hj

    with pytest.raises(ValueError, match="non-empty"):
        hj.CommandSchedule.waypoints([], [])
    with pytest.raises(ValueError, match="2 times for 3 points"):
        hj.CommandSchedule.waypoints([0.0, 1.0], [(0, 0), (1, 1), (2, 2)])
    with pytest.raises(ValueError, match="start at 0"):
        hj.CommandSchedule.waypoints([1.0, 0.5], [(0, 0), (1, 1)])
    ok = hj.CommandSchedule.waypoints([0.0, 2.0], [(0, 0), (3, 4)])
    assert np.asarray(ok.values).shape == (2, 6)


def test_second_resume_is_refused_before_it_announces_a_compile(tmp_path, capsys):
    from hexajax import rundir

    out = rundir.fresh(tmp_path / "run", command="sweep")
    holder = _hold_lock(out)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["sweep", "--out", str(out), "--resume", "--no-progress"]) == 2
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "in use by another hexajax process" in err, err


def test_matplotlib_cache_warning_waits_for_the_input(tmp_path):
    # matplotlib warns while it is imported (not in this process, where it is loaded already)
    (tmp_path / USER_FILE).write_text("my work\n")
    (tmp_path / "x.toml").write_text("duration = -1\n")
    env = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        MPLCONFIGDIR=str(tmp_path / USER_FILE / "mpl"),
        HEXAJAX_NO_CACHE="",
        HEXAJAX_CACHE_DIR=str(tmp_path / USER_FILE / "c"),
    )
    argv = [sys.executable, "-m", "hexajax.cli", "simulate", "--config", "x.toml"]
    proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        "hexajax simulate: error: duration: must be > 0.0 and <= 3600.0 s, got -1"
    ), proc.stderr


# --- issue 29 #2: no run replaces another; temporary names are never a user's file ----------


@pytest.mark.parametrize(
    "argv",
    [
        ("tune", "--force"),
        ("sweep", "--force"),
        ("simulate", "--force"),
        ("certify", "--force"),
        ("reproduce", "--force"),
        ("certify",),
        ("simulate",),
    ],
)
def test_an_output_in_use_is_never_replaced_or_written(argv, tmp_path, capsys, monkeypatch):
    from hexajax import rundir

    monkeypatch.chdir(tmp_path)
    out = rundir.fresh(tmp_path / "run", command="tune")
    (out / "checkpoint.txt").write_text("the other run's work\n")
    if "--force" not in argv:  # a second writer of an output that does not exist yet
        out = tmp_path / "new"
    holder = _hold_lock(out)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = _snapshot(tmp_path)
        code = main([*argv, "--out", str(out)])
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "in use by another hexajax process" in err, err
    assert _snapshot(tmp_path) == before


def test_claims_are_exclusive_and_leave_no_lock_file_behind(tmp_path):
    from hexajax import rundir

    out = tmp_path / "c"
    with rundir.claim(out):
        assert rundir.lock_path(out).is_file()
        holder = subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from hexajax import rundir\nwith rundir.claim(sys.argv[1]):\n pass",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        # another process cannot take it while this one holds it
        assert holder.returncode == 1 and "in use by another hexajax process" in holder.stderr
    assert not rundir.lock_path(out).exists()
    with rundir.staged(out, command="test") as tmp:  # staged claims its output too
        assert rundir.lock_path(out) in rundir._held
        (tmp / "x").write_text("1")
    assert (out / "x").is_file() and not rundir.lock_path(out).exists()


def test_atomic_writes_never_touch_a_users_file_of_the_old_temporary_name(tmp_path):
    from hexajax import io

    mine = tmp_path / ".px4.tmp.params"  # the fixed temporary name writers used before
    mine.write_text("my work\n")
    io.write_text("new\n", tmp_path / "px4.params")
    assert mine.read_text() == "my work\n" and (tmp_path / "px4.params").read_text() == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".px4.tmp.params", "px4.params"]


# --- issue 29 #1, #3: interrupts are honoured within a bounded time ------------------------


def test_an_interrupt_that_finds_no_safe_point_exits_within_the_grace(tmp_path):
    """A compiled call that never returns (here: a sleep) does not hold a SIGTERM forever: after
    HEXAJAX_INTERRUPT_GRACE_S the process exits with 143, after its cleanups."""
    script = (
        "import sys, time\nfrom hexajax import interrupt\n"
        "with interrupt.handle_signals():\n"
        "    interrupt.cleanups.append(lambda: open(sys.argv[1], 'w').write('cleaned'))\n"
        "    print('ready', flush=True)\n    time.sleep(120)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(tmp_path / "mark")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, HEXAJAX_INTERRUPT_GRACE_S="2"),
    )
    assert proc.stdout.readline().strip() == "ready"
    start = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    assert time.monotonic() - start < 30
    assert (tmp_path / "mark").read_text() == "cleaned"
    assert "no safe point within 2 s; exiting now" in proc.stderr.read()


# --- issue 29 #4: a run's identity covers every file it reads -------------------------------


def test_a_resumed_tune_refuses_an_edited_params_file(tmp_path):
    from hexajax.errors import ConfigError
    from tuning import config as tune_config

    params = tmp_path / "p.params"
    params.write_text("1\t1\tMC_ROLL_P\t6\t9\n")
    cfg = tune_config.build({"controller": "px4", "px4": {"params": str(params)}})
    assert cfg.raw["inputs"] == {str(params): hashlib.sha256(params.read_bytes()).hexdigest()}
    again = json.loads(json.dumps(cfg.raw))  # what config.json holds
    assert tune_config.build(again).raw["inputs"] == cfg.raw["inputs"]
    params.write_text("1\t1\tMC_ROLL_P\t7\t9\n")
    with pytest.raises(ConfigError, match=r"inputs: .*p\.params has changed since this run"):
        tune_config.build(again)


def test_a_config_reads_its_files_relative_to_itself(tmp_path, monkeypatch):
    from hexajax.userfiles import load_config

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "x.toml").write_text('[px4]\nparams = "p.params"\n')
    monkeypatch.chdir(tmp_path)
    doc = load_config("sub/x.toml")
    assert doc["px4"]["params"] == str(tmp_path / "sub" / "p.params")
    (tmp_path / "sub" / "y.toml").write_text('[px4]\nparams = "/abs/p.params"\n')
    assert load_config("sub/y.toml")["px4"]["params"] == "/abs/p.params"


def test_a_fifo_in_a_staging_directory_is_skipped_not_opened(tmp_path):
    from hexajax import rundir

    evil = tmp_path / f".run.evil{rundir.STAGING_SUFFIX}"
    evil.mkdir()
    os.mkfifo(evil / MARKER)  # reading it would block until a writer comes
    assert rundir.remove_stale_staging(tmp_path / "run") == [] and evil.exists()


def test_a_symlink_to_an_output_in_use_is_in_use(tmp_path):
    from hexajax import rundir
    from hexajax.errors import OutputError

    busy = rundir.fresh(tmp_path / "busy", command="sweep")
    (tmp_path / "alias").symlink_to(busy)
    holder = _hold_lock(busy)
    try:
        assert holder.stdout.readline().strip() == "locked"
        for name in ("alias", "alias/", "busy/../busy"):
            with pytest.raises(OutputError, match="in use by another hexajax process"):
                rundir.check_out(tmp_path / name, resume=True)
    finally:
        holder.kill()
        holder.wait()
