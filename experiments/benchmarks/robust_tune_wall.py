"""Wall time of a whole tune, phase by phase, for two versions of the code side by side: the
working tree and a git revision (checked out into a temporary worktree), alternating.

Each run is a fresh subprocess with no compilation cache (what a new user's first run costs);
it prints its wall, the number of backend compiles and their seconds (jax's monitoring events),
and the time at which each phase of the tune began (its "hexajax tune: ..." lines on stderr).

    python experiments/benchmarks/robust_tune_wall.py --baseline REV [--rounds 1]
        [--xla-flags FLAGS] [-- tune --controller indi --sensors typical]

``--xla-flags`` adds XLA flags to the current code's runs only (``--baseline HEAD`` with it
measures a flag on the same code).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from timing import cpu_model  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[2]
README_ROBUST = ["tune", "--controller", "indi", "--sensors", "typical"]

CHILD = """
import json, sys, time
from collections import defaultdict
start = time.perf_counter()
phases = []

class Stamped:
    def __init__(self, stream):
        self.stream = stream
    def write(self, s):
        if s.startswith("hexajax tune: "):
            phases.append((round(time.perf_counter() - start, 1), s.strip()[14:70]))
        return self.stream.write(s)
    def flush(self):
        self.stream.flush()

sys.stderr = Stamped(sys.stderr)
from jax._src import monitoring
spent, count = defaultdict(float), defaultdict(int)
def listen(name, secs, **kw):
    spent[name] += secs
    count[name] += 1
monitoring.register_event_duration_secs_listener(listen)
from hexajax import cli
from hexajax.cli import main
getattr(cli, "xla_options", cli._one_cpu_device_per_core)()  # as the console script does
code = main(sys.argv[1:])
key = "/jax/core/compile/backend_compile_duration"
print(json.dumps(dict(exit=code, wall_s=round(time.perf_counter() - start, 1),
    compiles=count[key], compile_s=round(spent[key], 1), phases=phases)))
"""


def run(tree: Path, argv: list[str], xla_flags: str = "") -> dict:
    out = Path(tempfile.mkdtemp(prefix="hexajax-wall-")) / "run"
    env = dict(os.environ, PYTHONPATH=str(tree), HEXAJAX_NO_CACHE="1")
    if xla_flags:
        env["XLA_FLAGS"] = " ".join([env.get("XLA_FLAGS", ""), xla_flags]).strip()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, *argv, "--no-progress", "--out", str(out)],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
    )
    lines = proc.stdout.strip().splitlines()
    if proc.returncode not in (0, 1) or not lines or not lines[-1].startswith("{"):
        sys.exit(f"the job failed in {tree}: {proc.stderr.strip()[-800:]}")
    return json.loads(lines[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", required=True, help="git revision to compare with")
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--xla-flags", default="", help="extra XLA_FLAGS for the current code")
    p.add_argument("job", nargs="*", default=README_ROBUST, help="the hexajax command line")
    args = p.parse_args()
    argv = args.job or README_ROBUST
    scratch = Path(tempfile.mkdtemp(prefix="hexajax-baseline-")) / "tree"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(scratch), args.baseline],
        check=True,
        capture_output=True,
    )
    try:
        flags = f"; current with XLA_FLAGS {args.xla_flags}" if args.xla_flags else ""
        print(f"# {cpu_model()}; hexajax {' '.join(argv)}; no compilation cache{flags}")
        walls: dict[str, list[float]] = {"baseline": [], "current": []}
        for r in range(args.rounds):
            for label, tree in (("baseline", scratch), ("current", ROOT)):
                result = run(tree, argv, args.xla_flags if label == "current" else "")
                walls[label].append(result["wall_s"])
                print(json.dumps(dict(round=r, code=label, **result)), flush=True)
        base, new = min(walls["baseline"]), min(walls["current"])
        print(f"# best wall: baseline {base:.1f} s, current {new:.1f} s, ratio {new / base:.2f}")
    finally:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(scratch)],
            capture_output=True,
        )


if __name__ == "__main__":
    main()
