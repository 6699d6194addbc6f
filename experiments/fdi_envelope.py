"""The fault detector's gains validated over the envelope: false isolations, missed and late
isolations of `+fdi` controllers with typical to harsh sensing, before and after a CMA-ES
search of the detector's gains.

Members are draws of the default envelope (tuning/envelope.py: typical and harsh sensing,
inertia ×0.7–1.3, mass ×0.9–1.1, wind up to moderate turbulence) with the fault sets widened by
``none`` (the healthy vehicle: where a false isolation costs most). The attitude gains are those
a noise-aware tune starts from (``attitude_gains``: the TDC's B̂⁻¹ scaled into the stable range
of harsh sensing, since the paper's B̂⁻¹ = Î diverges with sensor latency and a detector judged
on diverging flights is judged on nothing); only ``outer.fdi.*`` move. The detector's latch
has no gradient, so the search is CMA-ES (tuning/cmaes.py) in the bounded log-coordinates of
the tuning gain space over ``--train`` draws (seed 0); the result is judged on ``--members``
fresh draws (seed 1).

Score of a gain set (lower is better), per flight:

    100 × share of flights with a false isolation  (a healthy rotor switched off)
  +  20 × share of dead rotors left working         (F1 with time to detect)
  +   1 × mean isolation delay of dead rotors [s]

Prints one JSON line per spec and phase; writes ``fdi.csv`` and ``fdi.md`` into ``--out``.

    python experiments/fdi_envelope.py [--specs tdc+fdi indi+fdi] [--train 128]
        [--members 512] [--generations 8] [--out runs/fdi] [--evaluate SETS.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hexajax.control import make
from hexajax.ensemble import Flight
from hexajax.vehicle import VehicleParams
from tuning import envelope
from tuning.certify import CERTIFY_STREAM, CHUNK
from tuning.cmaes import CMAES
from tuning.config import STABLE_START
from tuning.detector import FDI_FREE
from tuning.objective import evaluate_members
from tuning.params import GainSpace

FREE = FDI_FREE
WEIGHTS = {"false_share": 100.0, "missed_share": 20.0, "delay_s": 1.0}


def attitude_gains(spec: str, vehicle):
    """The controller of ``spec`` with the attitude gains a noise-aware tune starts from."""
    base = make(spec, vehicle=vehicle)
    if base.kind == "tdc" and base.form == "tdc":
        scale = STABLE_START["harsh"]
        gains = dataclasses.replace(base.gains, b_hat_inv=np.asarray(base.gains.b_hat_inv) * scale)
        base = dataclasses.replace(base, gains=gains)
    return base


def _envelope() -> envelope.Envelope:
    base = envelope.DEFAULT
    return dataclasses.replace(base, faults=("none",) + tuple(base.faults))


def _ensembles(env, n, seed, flight, vehicle):
    rows = envelope.draw(env, n, seed, CERTIFY_STREAM + 17)
    return [
        envelope.build(
            flight,
            vehicle,
            rows.iloc[i : i + CHUNK].reset_index(drop=True),
            seed,
            CERTIFY_STREAM + 17,
            "fdi",
        )
        for i in range(0, n, CHUNK)
    ]


def flights(controller, vehicle, ensembles) -> pd.DataFrame:
    """One row per member: a false isolation, dead rotors and those missed, first delay."""
    parts = []
    for ens in ensembles:
        _, m = evaluate_members(controller, vehicle, ens)
        dead = np.array(["F1" in f for f in ens.rows["faults"]])
        parts.append(
            pd.DataFrame(
                {
                    "sensors": ens.rows["sensors"].to_numpy(),
                    "false": np.asarray(m.fdi_false_alarms) > 0,
                    "dead": dead,
                    "missed": np.asarray(m.fdi_missed),
                    "delay": np.where(dead, np.asarray(m.fdi_delay_s), np.nan),
                    "crashed": np.asarray(m.crashed),
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


def judge(frame: pd.DataFrame) -> dict:
    """The detector's record over the members (module docstring), with its score."""
    dead = frame[frame["dead"]]
    found = dead["delay"][np.isfinite(dead["delay"])]
    out = dict(
        false_share=float(frame["false"].mean()),
        missed_share=float(dead["missed"].mean()) if len(dead) else 0.0,
        delay_s=float(found.mean()) if len(found) else float("nan"),
    )
    # No dead rotor found at all scores as a 5 s delay: the search must not stop detecting.
    out["score"] = sum(w * (out[k] if np.isfinite(out[k]) else 5.0) for k, w in WEIGHTS.items())
    out["flights"] = len(frame)
    out["crash_share"] = float(frame["crashed"].mean())
    return out


def search(spec: str, vehicle, train, generations: int):
    """CMA-ES over the detector's gains of ``spec`` from its defaults; (controller of x, x0,
    best x, the start's and the best's training record)."""
    base = attitude_gains(spec, vehicle)
    space = GainSpace.for_controller(base, vehicle, FREE)

    def controller(x):
        z = space.unflatten(np.asarray(x))
        return dataclasses.replace(base, gains=space.to_gains(z, base.gains))

    x0 = np.asarray(space.flatten(space.from_gains(base.gains)))
    strategy, key = CMAES(space.size), jax.random.PRNGKey(0)
    state = strategy.init(x0, 0.5)
    start = best = judge(flights(base, vehicle, train))
    best_x = x0
    for g in range(generations):
        xs = np.asarray(strategy.ask(state, jax.random.fold_in(key, g)))
        scores = []
        for x in xs:
            record = judge(flights(controller(x), vehicle, train))
            scores.append(record["score"])
            if record["score"] < best["score"]:
                best_x, best = x.copy(), record
        state = strategy.tell(state, jnp.asarray(xs), jnp.asarray(scores))
        print(json.dumps(dict(spec=spec, generation=g + 1, best_train=best)), flush=True)
    return controller, space, x0, best_x, start, best


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--specs", nargs="+", default=["tdc+fdi", "indi+fdi"])
    p.add_argument("--train", type=int, default=128)
    p.add_argument("--members", type=int, default=512)
    p.add_argument("--generations", type=int, default=8)
    p.add_argument("--out", default="runs/fdi")
    p.add_argument(
        "--evaluate",
        help="JSON {name: {threshold: ..., ...}}: judge these detector "
        "gain sets on every spec instead of searching",
    )
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    vehicle = VehicleParams.default()
    env = _envelope()
    flight = Flight(duration=6.0, sensing=True)
    train = _ensembles(env, args.train, 0, flight, vehicle)
    test = _ensembles(env, args.members, 1, flight, vehicle)
    results = []
    if args.evaluate:
        sets = json.loads(Path(args.evaluate).read_text())
        for spec in args.specs:
            base = attitude_gains(spec, vehicle)
            for name, values in sets.items():
                fdi = dataclasses.replace(base.gains.outer.fdi, **values)
                outer = dataclasses.replace(base.gains.outer, fdi=fdi)
                c = dataclasses.replace(base, gains=dataclasses.replace(base.gains, outer=outer))
                frame = flights(c, vehicle, test)
                row = dict(spec=spec, gains=name, **judge(frame), **values)
                row.update(
                    {f"false_{k}": float(g["false"].mean()) for k, g in frame.groupby("sensors")}
                )
                results.append(row)
                print(json.dumps(row), flush=True)
        args.specs = []
    for spec in args.specs:
        controller, space, x0, best_x, start, best = search(spec, vehicle, train, args.generations)
        for phase, x, record in (("default", x0, start), ("searched", best_x, best)):
            frame = flights(controller(x), vehicle, test)
            row = dict(spec=spec, gains=phase, **judge(frame), train_score=record["score"])
            row.update(
                {f"false_{k}": float(g["false"].mean()) for k, g in frame.groupby("sensors")}
            )
            row.update(
                {
                    n.split(".")[-1]: round(float(v[0]), 4)
                    for n, v in space.values(space.unflatten(x)).items()
                }
            )
            results.append(row)
            print(json.dumps(row), flush=True)
    frame = pd.DataFrame(results)
    frame.to_csv(out / "fdi.csv", index=False)
    header = "| " + " | ".join(frame.columns) + " |\n|" + "---|" * len(frame.columns) + "\n"
    body = "".join(
        "| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |\n"
        for r in frame.to_numpy()
    )
    (out / "fdi.md").write_text(header + body)


if __name__ == "__main__":
    main()
