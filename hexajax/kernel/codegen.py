"""C++ source of one fused kernel, generated from the jaxpr of a scan body.

The body ``(consts, carry, x) -> (carry, y)`` of one member is flattened into scalar SSA: every
array of the jaxpr (the step's are tiny: 118 of 123 carry leaves are scalars) becomes one C
variable per element, so stacks, slices, reshapes and broadcasts are free renames and every
arithmetic operation is one statement. Each statement works on a GCC vector of ``LANES``
members at once (the members are the SIMD lanes); control flow inside the body (the RK4 stage
``scan``, ``cond``) is unrolled. The kernel runs K steps per call with the carry held in
registers and the step's noise read from memory, which is what XLA CPU cannot do: it emits one
loop (and one memory round trip) per output array of the step (experiments/PERF_NOTES.md).

A primitive not listed in ``RULES`` raises ``Unsupported`` naming it; the caller then flies the
XLA scan instead.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from jax.extend import core as jcore

from hexajax.kernel.linalg import LinalgRules
from hexajax.kernel.values import (
    C_TYPE,
    Unsupported,
    Val,
    constant,
    index_map,
    kind_of,
    literal,
    rearranged,
)

__all__ = ["C_TYPE", "Translator", "Unsupported", "Val", "kind_of"]


class Emitter:
    """Statements of the kernel body, one fresh ``const`` name per result element."""

    def __init__(self):
        self.lines: list[str] = []
        self.count = 0

    def let(self, kind: str, expr: str) -> str:
        name = f"t{self.count}"
        self.count += 1
        self.lines.append(f"const {C_TYPE[kind]} {name} = {expr};")
        return name


# Elementwise rules: (kind of the result or None for the operands', C expression template).
_BINARY = {"add": "({0} + {1})", "sub": "({0} - {1})", "mul": "({0} * {1})", "div": "({0} / {1})"}
_COMPARE = {"eq": "==", "ne": "!=", "gt": ">", "ge": ">=", "lt": "<", "le": "<="}
_BITWISE = {"and": "&", "or": "|", "xor": "^"}
_FLOAT_UNARY = {
    "exp": "v_exp",
    "log": "v_log",
    "sin": "v_sin",
    "cos": "v_cos",
    "tan": "v_tan",
    "asin": "v_asin",
    "acos": "v_acos",
    "atan": "v_atan",
    "tanh": "v_tanh",
    "log1p": "v_log1p",
    "expm1": "v_expm1",
    "exp2": "v_exp2",
    "sqrt": "v_sqrt",
    "cbrt": "v_cbrt",
    "floor": "v_floor",
    "ceil": "v_ceil",
    "erf": "v_erf",
    "abs": "v_abs",
    "sign": "v_sign",
    "logistic": "v_logistic",
    "rsqrt": "v_rsqrt",
}
_FLOAT_BINARY = {"atan2": "v_atan2", "pow": "v_pow", "rem": "v_fmod", "nextafter": "v_nextafter"}
# Placement (reshard, sharding constraints) means nothing inside one member's step.
_IDENTITY = {
    "copy",
    "copy_p",
    "stop_gradient",
    "optimization_barrier",
    "reduce_precision",
    "reshard",
    "sharding_constraint",
}


def _extremum(op: str, x: Val) -> str:
    """The C template of max or min for x's kind (floats propagate NaN, as XLA's)."""
    return f"{'v' if x.kind == 'f' else 'vi'}_{op}({{0}}, {{1}})"


class Translator(LinalgRules):
    def __init__(self):
        self.out = Emitter()
        # hexajax.fusion.share's barrier x / (x == x) is x exactly: it only steers XLA's
        # fusion, and a divide per element is what it would cost here.
        self.self_equal: dict[str, str] = {}  # mask name -> x, for (x == x)
        self.one_unless_nan: dict[str, str] = {}  # float name -> x, for float(x == x)

    # -- jaxpr walking ------------------------------------------------------------------------
    def run(self, jaxpr, consts, args) -> list[Val]:
        env: dict = {}

        def read(atom):
            if isinstance(atom, jcore.Literal):
                dtype = atom.aval.dtype  # type: ignore[attr-defined]
                return Val(kind_of(dtype), (), [literal(atom.val, dtype)])
            return env[atom]

        for var, value in zip(jaxpr.constvars, consts):
            env[var] = value
        for var, value in zip(jaxpr.invars, args):
            env[var] = value
        for eqn in jaxpr.eqns:
            ins = [read(a) for a in eqn.invars]
            outs = self.primitive(eqn, ins)
            for var, value in zip(eqn.outvars, outs):
                if not isinstance(var, jcore.DropVar):
                    env[var] = value
        return [read(a) for a in jaxpr.outvars]

    def closed(self, closed_jaxpr, args) -> list[Val]:
        consts = [constant(c) for c in closed_jaxpr.consts]
        return self.run(closed_jaxpr.jaxpr, consts, args)

    def primitive(self, eqn, ins: list[Val]) -> list[Val]:
        name, p = eqn.primitive.name, eqn.params
        out_avals = [v.aval for v in eqn.outvars]
        for aval in out_avals:
            kind_of(aval.dtype)  # raises Unsupported for float64 and other dtypes
        if name in ("pjit", "jit", "closed_call", "core_call", "remat", "checkpoint"):
            sub = p.get("jaxpr", p.get("call_jaxpr"))
            return self._call(sub, ins)
        if name in ("custom_jvp_call", "custom_vjp_call", "custom_vjp_call_jaxpr"):
            sub = p.get("call_jaxpr", p.get("fun_jaxpr"))
            return self._call(sub, ins)
        if name == "scan":
            return self._scan(p, ins)
        if name == "cond":
            return self._cond(p, ins)
        multi = getattr(self, "m_" + name, None)  # rules with several results
        if multi is not None:
            return multi(out_avals, p, *ins)
        rule = getattr(self, "p_" + name, None)
        if rule is not None:
            return [rule(out_avals[0], p, *ins)]
        if name in _IDENTITY:
            return list(ins[: len(out_avals)])
        if name == "div" and all(
            self.one_unless_nan.get(d) == x for x, d in zip(*self._columns(out_avals[0], ins))
        ):
            return [ins[0]]
        if name in _BINARY:
            return [self._map(out_avals[0], _BINARY[name], ins)]
        if name in _COMPARE:
            value = self._map(out_avals[0], "({0} " + _COMPARE[name] + " {1})", ins, kind="b")
            if name == "eq":
                for out, x, y in zip(value.elems, *self._columns(out_avals[0], ins)):
                    if x == y:
                        self.self_equal[out] = x
            return [value]
        if name in _BITWISE:
            return [self._map(out_avals[0], "({0} " + _BITWISE[name] + " {1})", ins)]
        if name in _FLOAT_UNARY and ins[0].kind == "f":
            return [self._map(out_avals[0], _FLOAT_UNARY[name] + "({0})", ins)]
        if name in _FLOAT_BINARY and ins[0].kind == "f":
            return [self._map(out_avals[0], _FLOAT_BINARY[name] + "({0}, {1})", ins)]
        raise Unsupported(f"primitive {name}")

    def _call(self, sub, ins):
        if hasattr(sub, "consts"):
            return self.closed(sub, ins)
        return self.run(sub, [], ins)

    def _scan(self, p, ins):
        if p["length"] > 64:
            raise Unsupported(f"scan of length {p['length']} inside the step")
        n_consts, n_carry = p["num_consts"], p["num_carry"]
        consts, carry, xs = (
            ins[:n_consts],
            ins[n_consts : n_consts + n_carry],
            ins[n_consts + n_carry :],
        )
        body = p["jaxpr"]
        ys_steps = []
        order = range(p["length"] - 1, -1, -1) if p["reverse"] else range(p["length"])
        for i in order:
            x_i = [self._index_leading(x, i) for x in xs]
            outs = self.closed(body, consts + carry + x_i)
            carry, ys = outs[:n_carry], outs[n_carry:]
            ys_steps.append(ys)
        if p["reverse"]:
            ys_steps.reverse()
        ys = [
            Val(y0.kind, (p["length"],) + y0.shape, [e for step in ys_steps for e in step[j].elems])
            for j, y0 in enumerate(ys_steps[0] if ys_steps else [])
        ]
        return carry + ys

    @staticmethod
    def _index_leading(v: Val, i: int) -> Val:
        size = math.prod(v.shape[1:])
        return Val(v.kind, v.shape[1:], v.elems[i * size : (i + 1) * size])

    def _cond(self, p, ins):
        index, operands = ins[0], ins[1:]
        branches = [self.closed(b, operands) for b in p["branches"]]
        if index.kind == "b":
            index = Val("i", (), [self.out.let("i", f"({index.elems[0]} & bi(1))")])
        results = branches[0]
        for k, branch in enumerate(branches[1:], start=1):
            mask = self.out.let("b", f"({index.elems[0]} >= bi({k}))")
            results = [
                Val(
                    r.kind,
                    r.shape,
                    [self._select(r.kind, mask, b, a) for a, b in zip(r.elems, q.elems)],
                )
                for r, q in zip(results, branch)
            ]
        return results

    # -- helpers ------------------------------------------------------------------------------
    def _select(self, kind, mask, if_true, if_false):
        if if_true == if_false:
            return if_true
        return self.out.let(kind, f"({mask} ? {if_true} : {if_false})")

    @staticmethod
    def _columns(aval, ins):
        n = math.prod(aval.shape)
        return [v.elems if len(v.elems) == n else v.elems * n for v in ins]

    def _map(self, aval, template, ins, kind=None):
        kind = kind or kind_of(aval.dtype)
        cols = self._columns(aval, ins)
        elems = [self.out.let(kind, template.format(*args)) for args in zip(*cols)]
        return Val(kind, aval.shape, elems)

    # -- rules with parameters ----------------------------------------------------------------
    def p_neg(self, aval, p, x):
        return self._map(aval, "(-{0})", [x])

    def p_not(self, aval, p, x):
        return self._map(aval, "(~{0})", [x])

    def p_abs(self, aval, p, x):
        return self._map(aval, "v_abs({0})" if x.kind == "f" else "vi_abs({0})", [x])

    def p_sign(self, aval, p, x):
        return self._map(aval, "v_sign({0})" if x.kind == "f" else "vi_sign({0})", [x])

    def p_max(self, aval, p, x, y):
        return self._map(aval, _extremum("max", x), [x, y])

    def p_min(self, aval, p, x, y):
        return self._map(aval, _extremum("min", x), [x, y])

    def p_rem(self, aval, p, x, y):
        return self._map(aval, "v_fmod({0}, {1})" if x.kind == "f" else "({0} % {1})", [x, y])

    def p_square(self, aval, p, x):
        return self._map(aval, "({0} * {0})", [x])

    def p_is_finite(self, aval, p, x):
        return self._map(aval, "(({0} - {0}) == bf(0.0f))", [x], kind="b")

    def p_round(self, aval, p, x):
        away = int(p["rounding_method"]) == 0
        return self._map(aval, "v_round({0})" if away else "v_rint({0})", [x])

    def p_clamp(self, aval, p, lo, x, hi):
        if x.kind == "f":
            return self._map(aval, "v_min(v_max({1}, {0}), {2})", [lo, x, hi])
        return self._map(aval, "vi_min(vi_max({1}, {0}), {2})", [lo, x, hi])

    def p_integer_pow(self, aval, p, x):
        y = int(p["y"])
        if y == 0:
            return Val(x.kind, x.shape, [literal(1, aval.dtype)] * len(x.elems))
        # jax's own lowering (square and multiply), so the rounding is the same as XLA's.
        elems = []
        for e in x.elems:
            base, acc, k = e, None, abs(y)
            while k > 0:
                if k & 1:
                    acc = base if acc is None else self.out.let(x.kind, f"({acc} * {base})")
                k >>= 1
                if k > 0:
                    base = self.out.let(x.kind, f"({base} * {base})")
            if y < 0:
                acc = self.out.let(x.kind, f"(bf(1.0f) / {acc})")
            elems.append(acc)
        return Val(x.kind, x.shape, elems)

    def p_select_n(self, aval, p, which, *cases):
        n = math.prod(aval.shape)
        cols = [c.elems if len(c.elems) == n else c.elems * n for c in cases]
        preds = which.elems if len(which.elems) == n else which.elems * n
        kind = cases[0].kind
        elems = []
        for i in range(n):
            if which.kind == "b":
                elems.append(self._select(kind, preds[i], cols[1][i], cols[0][i]))
                continue
            value = cols[-1][i]
            for k in range(len(cases) - 2, -1, -1):
                mask = self.out.let("b", f"({preds[i]} == bi({k}))")
                value = self._select(kind, mask, cols[k][i], value)
            elems.append(value)
        return Val(kind, aval.shape, elems)

    def p_convert_element_type(self, aval, p, x):
        to = kind_of(p["new_dtype"])
        if to == x.kind:
            return Val(to, aval.shape, x.elems)
        template = {
            ("i", "f"): "__builtin_convertvector({0}, vf)",
            ("b", "f"): "__builtin_convertvector(({0} & bi(1)), vf)",
            ("f", "i"): "v_to_int({0})",
            ("b", "i"): "({0} & bi(1))",
            ("f", "b"): "({0} != bf(0.0f))",
            ("i", "b"): "({0} != bi(0))",
        }[(x.kind, to)]
        value = self._map(aval, template, [x], kind=to)
        if (x.kind, to) == ("b", "f"):
            for out, mask in zip(value.elems, x.elems):
                if mask in self.self_equal:
                    self.one_unless_nan[out] = self.self_equal[mask]
        return value

    def p_iota(self, aval, p):
        index = np.indices(aval.shape)[p["dimension"]]
        return Val(kind_of(aval.dtype), aval.shape, [literal(i, aval.dtype) for i in index.ravel()])

    def p_reshape(self, aval, p, x, *dynamic):
        return Val(x.kind, aval.shape, x.elems)

    def p_squeeze(self, aval, p, x):
        return Val(x.kind, aval.shape, x.elems)

    def p_expand_dims(self, aval, p, x):
        return Val(x.kind, aval.shape, x.elems)

    def p_broadcast_in_dim(self, aval, p, x, *dynamic):
        src = index_map(x.shape)
        dims = p["broadcast_dimensions"]
        shape = [1] * len(aval.shape)
        for axis, d in zip(dims, x.shape):
            shape[axis] = d
        return rearranged(x, np.broadcast_to(src.reshape(shape), aval.shape))

    def p_transpose(self, aval, p, x):
        return rearranged(x, index_map(x.shape).transpose(p["permutation"]))

    def p_slice(self, aval, p, x):
        strides = p["strides"] or (1,) * len(x.shape)
        index = tuple(
            slice(s, e, st) for s, e, st in zip(p["start_indices"], p["limit_indices"], strides)
        )
        return rearranged(x, index_map(x.shape)[index])

    def p_rev(self, aval, p, x):
        return rearranged(x, np.flip(index_map(x.shape), p["dimensions"]))

    def p_concatenate(self, aval, p, *xs):
        offset, parts = 0, []
        for x in xs:
            parts.append(index_map(x.shape) + offset)
            offset += len(x.elems)
        index = np.concatenate(parts, axis=p["dimension"])
        return rearranged(Val(xs[0].kind, (offset,), [e for x in xs for e in x.elems]), index)

    def p_stack(self, aval, p, *xs):
        flat = Val(xs[0].kind, (sum(len(x.elems) for x in xs),), [e for x in xs for e in x.elems])
        index = np.stack(
            [index_map(x.shape) + i * len(x.elems) for i, x in enumerate(xs)], p["axis"]
        )
        return rearranged(flat, index)

    def p_pad(self, aval, p, x, fill):
        out = np.full(aval.shape, len(x.elems), dtype=np.int64)
        index = []
        for (lo, hi, interior), d in zip(p["padding_config"], x.shape):
            if lo < 0 or hi < 0:
                raise Unsupported("pad with negative padding")
            index.append(slice(lo, lo + (d - 1) * (interior + 1) + 1 if d else lo, interior + 1))
        out[tuple(index)] = index_map(x.shape)
        return rearranged(Val(x.kind, (len(x.elems) + 1,), x.elems + fill.elems), out)

    def _reduce(self, aval, p, x, combine):
        axes = tuple(p["axes"])
        kept = [a for a in range(len(x.shape)) if a not in axes]
        index = (
            index_map(x.shape)
            .transpose(kept + list(axes))
            .reshape([x.shape[a] for a in kept] + [-1])
        )
        elems = []
        for row in index.reshape(-1, index.shape[-1]):
            acc = x.elems[row[0]]
            for i in row[1:]:
                acc = self.out.let(x.kind, combine.format(acc, x.elems[i]))
            elems.append(acc)
        return Val(x.kind, aval.shape, elems)

    def p_reduce_sum(self, aval, p, x):
        return self._reduce(aval, p, x, "({0} + {1})")

    def p_reduce_prod(self, aval, p, x):
        return self._reduce(aval, p, x, "({0} * {1})")

    def p_reduce_max(self, aval, p, x):
        return self._reduce(aval, p, x, _extremum("max", x))

    def p_reduce_min(self, aval, p, x):
        return self._reduce(aval, p, x, _extremum("min", x))

    def p_reduce_and(self, aval, p, x):
        return self._reduce(aval, p, x, "({0} & {1})")

    def p_reduce_or(self, aval, p, x):
        return self._reduce(aval, p, x, "({0} | {1})")

    def _cumulative(self, aval, p, x, combine):
        index = np.moveaxis(index_map(x.shape), p["axis"], -1)
        out = list(x.elems)
        for row in index.reshape(-1, index.shape[-1]):
            row = row[::-1] if p["reverse"] else row
            for prev, i in zip(row[:-1], row[1:]):
                out[i] = self.out.let(x.kind, combine.format(out[prev], x.elems[i]))
        return Val(x.kind, aval.shape, out)

    def p_cumsum(self, aval, p, x):
        return self._cumulative(aval, p, x, "({0} + {1})")

    def p_cumprod(self, aval, p, x):
        return self._cumulative(aval, p, x, "({0} * {1})")

    def p_cummax(self, aval, p, x):
        return self._cumulative(aval, p, x, _extremum("max", x))

    def p_cummin(self, aval, p, x):
        return self._cumulative(aval, p, x, _extremum("min", x))

    def p_dot_general(self, aval, p, x, y):
        (cx, cy), (bx, by) = p["dimension_numbers"]
        fx = [a for a in range(len(x.shape)) if a not in cx and a not in bx]
        fy = [a for a in range(len(y.shape)) if a not in cy and a not in by]
        ix = index_map(x.shape).transpose(list(bx) + fx + list(cx))
        iy = index_map(y.shape).transpose(list(by) + fy + list(cy))
        nb = math.prod(x.shape[a] for a in bx)
        nc = math.prod(x.shape[a] for a in cx)
        ix = ix.reshape(nb, -1, nc)
        iy = iy.reshape(nb, -1, nc)
        elems = []
        for b in range(nb):
            for i in range(ix.shape[1]):
                for j in range(iy.shape[1]):
                    acc = None
                    for k in range(nc):
                        term = self.out.let(
                            "f", f"({x.elems[ix[b, i, k]]} * {y.elems[iy[b, j, k]]})"
                        )
                        acc = term if acc is None else self.out.let("f", f"({acc} + {term})")
                    elems.append(acc if acc is not None else literal(0.0, np.float32))
        return Val("f", aval.shape, elems)

    def _starts(self, operand_shape, sizes, starts):
        """Per dimension: the possible clamped starts and, for each, a mask that it is taken."""
        options = []
        for dim, size, s in zip(operand_shape, sizes, starts):
            top = dim - size
            clamped = self.out.let("i", f"vi_min(vi_max({s.elems[0]}, bi(0)), bi({top}))")
            options.append(
                [(k, self.out.let("b", f"({clamped} == bi({k}))")) for k in range(top + 1)]
            )
        return options

    def p_dynamic_slice(self, aval, p, x, *starts):
        sizes = p["slice_sizes"]
        options = self._starts(x.shape, sizes, starts)
        src = index_map(x.shape)
        out = None
        for combo in itertools.product(*options):
            window = tuple(slice(k, k + size) for (k, _), size in zip(combo, sizes))
            elems = [x.elems[i] for i in src[window].ravel()]
            if out is None:
                out = elems
                continue
            mask = combo[0][1]
            for _, m in combo[1:]:
                mask = self.out.let("b", f"({mask} & {m})")
            out = [self._select(x.kind, mask, e, o) for e, o in zip(elems, out)]
        return Val(x.kind, aval.shape, out)

    def p_dynamic_update_slice(self, aval, p, x, update, *starts):
        options = self._starts(x.shape, update.shape, starts)
        src = index_map(x.shape)
        out = list(x.elems)
        for combo in itertools.product(*options):
            window = tuple(slice(k, k + size) for (k, _), size in zip(combo, update.shape))
            mask = combo[0][1] if combo else "bi(-1)"
            for _, m in combo[1:]:
                mask = self.out.let("b", f"({mask} & {m})")
            for u, i in zip(update.elems, src[window].ravel()):
                out[i] = self._select(x.kind, mask, u, out[i])
        return Val(x.kind, aval.shape, out)
