"""Rules for the small dense algebra a step may hold: ``custom_linear_solve``, ``lu`` (partial
pivoting, as LAPACK's getrf), ``triangular_solve``, ``gather`` with runtime indices, and
``sort``. Every value is a lane vector, so a data-dependent choice (a pivot row, an index, an
order) is a chain of selects over the few possible answers: the arrays are tiny (a 4 × 4 or
6 × 6 allocation system), and every lane takes its own answer.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from hexajax.kernel.values import Unsupported, Val, index_map, literal


class LinalgRules:
    """Mixed into ``codegen.Translator`` (which supplies ``out``, ``_select`` and ``closed``)."""

    out: Any
    _select: Any
    closed: Any

    def m_custom_linear_solve(self, avals, p, *ins):
        lengths = p["const_lengths"]
        counts = [lengths.matvec, lengths.vecmat, lengths.solve, lengths.transpose_solve]
        start = sum(counts[:2])
        solve_consts = list(ins[start : start + lengths.solve])
        b = list(ins[sum(counts) :])
        return self.closed(p["jaxprs"].solve, solve_consts + b)

    def m_lu(self, avals, p, a):
        if len(a.shape) != 2:
            raise Unsupported("batched lu")
        m, n = a.shape
        rows = [list(a.elems[i * n : (i + 1) * n]) for i in range(m)]
        perm = [literal(i, np.int32) for i in range(m)]
        pivots = []
        for k in range(min(m, n)):
            best, best_abs = literal(k, np.int32), self.out.let("f", f"v_abs({rows[k][k]})")
            for i in range(k + 1, m):
                size = self.out.let("f", f"v_abs({rows[i][k]})")
                larger = self.out.let("b", f"({size} > {best_abs})")  # the first largest
                best = self._select("i", larger, literal(i, np.int32), best)
                best_abs = self._select("f", larger, size, best_abs)
            pivots.append(best)
            old_k, old_perm_k = rows[k], perm[k]
            for i in range(k + 1, m):  # swap rows k and best
                taken = self.out.let("b", f"({best} == {literal(i, np.int32)})")
                rows[k] = [self._select("f", taken, x, y) for x, y in zip(rows[i], rows[k])]
                perm[k] = self._select("i", taken, perm[i], perm[k])
                rows[i] = [self._select("f", taken, x, y) for x, y in zip(old_k, rows[i])]
                perm[i] = self._select("i", taken, old_perm_k, perm[i])
            inverse = self.out.let("f", f"(bf(1.0f) / {rows[k][k]})")
            for i in range(k + 1, m):
                factor = self.out.let("f", f"({rows[i][k]} * {inverse})")
                rows[i][k] = factor
                for j in range(k + 1, n):
                    rows[i][j] = self.out.let("f", f"({rows[i][j]} - {factor} * {rows[k][j]})")
        lu = Val("f", a.shape, [e for row in rows for e in row])
        return [lu, Val("i", (len(pivots),), pivots), Val("i", (m,), perm)]

    def p_triangular_solve(self, aval, p, a, b):
        if len(a.shape) != 2 or len(b.shape) != 2 or p.get("conjugate_a"):
            raise Unsupported("batched or complex triangular_solve")
        n = a.shape[0]
        t = [[a.elems[i * n + j] for j in range(n)] for i in range(n)]
        lower = bool(p["lower"])
        if p["transpose_a"]:
            t, lower = [list(col) for col in zip(*t)], not lower
        rows, cols = b.shape
        grid = [[b.elems[r * cols + c] for c in range(cols)] for r in range(rows)]
        if not p["left_side"]:  # x·T = b  ⇔  Tᵀ·xᵀ = bᵀ
            t, lower = [list(col) for col in zip(*t)], not lower
            grid = [list(col) for col in zip(*grid)]
        order = range(n) if lower else range(n - 1, -1, -1)
        solved: dict[int, list[str]] = {}
        for i in order:
            row = []
            for c in range(len(grid[0])):
                acc = grid[i][c]
                for j in solved:
                    acc = self.out.let("f", f"({acc} - {t[i][j]} * {solved[j][c]})")
                if not p["unit_diagonal"]:
                    acc = self.out.let("f", f"({acc} / {t[i][i]})")
                row.append(acc)
            solved[i] = row
        x = [solved[i] for i in range(n)]
        if not p["left_side"]:
            x = [list(col) for col in zip(*x)]
        return Val("f", aval.shape, [e for row in x for e in row])

    def p_gather(self, aval, p, operand, indices):
        dn = p["dimension_numbers"]
        if dn.operand_batching_dims or "FILL" in str(p["mode"]):
            raise Unsupported("gather with batching dimensions or fill mode")
        offset_dims = tuple(int(d) for d in dn.offset_dims)
        collapsed = tuple(int(d) for d in dn.collapsed_slice_dims)
        start_map = tuple(int(d) for d in dn.start_index_map)
        sizes = p["slice_sizes"]
        batch_shape = indices.shape[:-1]
        window_dims = [d for d in range(len(operand.shape)) if d not in collapsed]
        src = index_map(operand.shape)
        idx = index_map(indices.shape)
        elems = []
        for out_index in np.ndindex(*aval.shape):
            batch = tuple(v for k, v in enumerate(out_index) if k not in offset_dims)
            offsets = [out_index[k] for k in offset_dims]
            base = [0] * len(operand.shape)
            for d, off in zip(window_dims, offsets):
                base[d] = off
            starts = []  # per mapped dimension: its clamped runtime start
            for k, d in enumerate(start_map):
                value = indices.elems[idx[batch + (k,)] if batch_shape else idx[k]]
                top = operand.shape[d] - sizes[d]
                starts.append(
                    (d, top, self.out.let("i", f"vi_min(vi_max({value}, bi(0)), bi({top}))"))
                )
            value = None
            for combo in itertools.product(*(range(top + 1) for _, top, _ in starts)):
                position = list(base)
                masks = []
                for (d, _, start), s in zip(starts, combo):
                    position[d] += s
                    masks.append(f"({start} == bi({s}))")
                elem = operand.elems[src[tuple(position)]]
                if value is None:
                    value = elem
                    continue
                mask = self.out.let("b", " & ".join(masks))
                value = self._select(operand.kind, mask, elem, value)
            elems.append(value)
        return Val(operand.kind, aval.shape, elems)

    def m_sort(self, avals, p, *operands):
        """Odd–even transposition: stable, and NaN after every number, as XLA's sort."""
        if p["num_keys"] != 1:
            raise Unsupported("sort on several keys")
        axis = p["dimension"]
        index = np.moveaxis(index_map(operands[0].shape), axis, -1)
        columns = [list(op.elems) for op in operands]
        key = operands[0]
        for row in index.reshape(-1, index.shape[-1]):
            n = len(row)
            for rnd in range(n):
                for i in range(rnd % 2, n - 1, 2):
                    a, b = row[i], row[i + 1]
                    x, y = columns[0][a], columns[0][b]
                    if key.kind == "f":  # b before a: b < a, or a is NaN and b is not
                        swap = self.out.let("b", f"(({y} < {x}) | (({x} != {x}) & ({y} == {y})))")
                    else:
                        swap = self.out.let("b", f"({y} < {x})")
                    for col, op in zip(columns, operands):
                        col[a], col[b] = (
                            self._select(op.kind, swap, col[b], col[a]),
                            self._select(op.kind, swap, col[a], col[b]),
                        )
        return [Val(op.kind, op.shape, col) for op, col in zip(operands, columns)]
