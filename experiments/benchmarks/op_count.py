"""Operations per member-step of the closed loop, counted on the jaxpr of one member's rollout.

    python experiments/benchmarks/op_count.py [--steps 100]

Every scalar arithmetic primitive counts as one operation, transcendental ones (exp, log, sin,
cos, atan2, sqrt, erf_inv, pow, …) are counted apart, and loop bodies (``scan``) are multiplied
by their trip count; the total over a ``--steps`` flight is divided by the number of steps
(noise generation of a block is spread over its steps; random bits are counted in words, their
threefry hashing — about 20 integer operations per word — apart). An estimate of the work the
compiled loop must do per member and step — XLA may fuse, hoist or duplicate some of it.
"""

from __future__ import annotations

import argparse
import collections

import jax

TRANSCENDENTAL = {
    "exp",
    "log",
    "log1p",
    "expm1",
    "sin",
    "cos",
    "tan",
    "atan2",
    "asin",
    "acos",
    "atan",
    "sqrt",
    "rsqrt",
    "pow",
    "erf_inv",
    "erf",
    "tanh",
    "logistic",
    "cbrt",
}
FREE = {
    "broadcast_in_dim",
    "reshape",
    "squeeze",
    "convert_element_type",
    "slice",
    "dynamic_slice",
    "concatenate",
    "copy",
    "copy_p",
    "stop_gradient",
    "iota",
    "dynamic_update_slice",
    "transpose",
    "gather",
    "select_n",
    "pjit",
    "closed_call",
    "custom_jvp_call",
    "custom_vjp_call",
    "scan",
    "while",
    "cond",
    "random_bits",
    "random_wrap",
    "random_unwrap",
    "random_seed",
    "random_fold_in",
    "random_split",
    "threefry2x32",
    "shift_right_logical",
    "shift_left",
}


def _size(aval) -> int:
    n = 1
    for d in getattr(aval, "shape", ()):
        n *= d
    return n


def count(jaxpr, counts, scale=1):
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        params = eqn.params
        if name == "scan":
            count(params["jaxpr"].jaxpr, counts, scale * params["length"])
            continue
        for key in ("jaxpr", "call_jaxpr", "fun_jaxpr"):
            sub = params.get(key)
            if sub is not None:
                count(getattr(sub, "jaxpr", sub), counts, scale)
                break
        else:
            if name in ("threefry2x32", "random_bits"):
                counts["random_words"] += scale * sum(_size(v.aval) for v in eqn.outvars)
            elif name in TRANSCENDENTAL:
                counts["transcendental"] += scale * sum(_size(v.aval) for v in eqn.outvars)
            elif name not in FREE:
                counts["arithmetic"] += scale * sum(_size(v.aval) for v in eqn.outvars)
                counts[f"op:{name}"] += scale * sum(_size(v.aval) for v in eqn.outvars)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--sensors", default="ideal", help="sensor preset (hexajax.sensors)")
    p.add_argument(
        "--controller",
        default="tdc",
        help="controller spec (hexajax.control.features), e.g. tdc+fdi",
    )
    args = p.parse_args()
    import hexajax as hj
    from hexajax import rollout

    vehicle = hj.VehicleParams.default()
    sensors = None if args.sensors == "ideal" else hj.Sensors.preset(args.sensors)
    scenario = hj.Scenario.paper(vehicle, duration=args.steps * 0.01, sensors=sensors)
    controller = hj.control.make(args.controller, vehicle=vehicle)

    def one(key):
        return rollout._rollout(vehicle, controller, scenario, key, "rk4", 1, False)

    jaxpr = jax.make_jaxpr(one)(jax.random.PRNGKey(0))
    counts = collections.Counter()
    count(jaxpr.jaxpr, counts)
    per = {k: v / args.steps for k, v in counts.items()}
    print(
        f"per member-step over {args.steps} steps (paper scenario, TDC, wind, RK4, metrics, "
        f"sensors {args.sensors}):"
    )
    print(
        f"  arithmetic {per['arithmetic']:.0f}, transcendental {per['transcendental']:.0f}, "
        f"random 32-bit words {per.get('random_words', 0):.1f}"
    )
    top = sorted(((v, k) for k, v in per.items() if k.startswith("op:")), reverse=True)[:8]
    print("  largest:", ", ".join(f"{k[3:]} {v:.0f}" for v, k in top))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
