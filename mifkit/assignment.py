"""Linear assignment over a sparse candidate graph (what association stages call).

Objective (the `lap.lapjv(..., extend_cost=True, cost_limit=max_cost)` convention): choose a
matching M among the allowed pairs minimising

    sum_{(r, c) in M} cost[r, c]  +  max_cost / 2 * (#unmatched rows + #unmatched cols),

i.e. each match is worth ``max_cost - cost``: a pair above ``max_cost`` is never taken, and one at
exactly ``max_cost`` is worth nothing (it may or may not be taken). With ``max_cost = inf`` this
becomes: a maximum-cardinality matching of minimum total cost. NaN and infinite costs are
impossible pairs.

`solve_sparse` splits the bipartite graph of the allowed pairs into connected components and
solves each on its own: blocking makes the graph fall apart into many small pieces, most of them a
single row or a single column (solved by one argmin, vectorised over all of them), and the rest
are far cheaper as several small dense problems than as one large one.
"""

from __future__ import annotations

import lap
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["solve_sparse", "solve_dense"]

_DENSE_CELLS = 4096  # below this many rows x cols, one dense lapjv beats the component split


def _empty() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)


def _effective_limit(cost: np.ndarray, max_cost: float, n: int) -> tuple[np.ndarray, float]:
    """(costs, finite limit) with the same optimal matchings as (cost, max_cost), all of order 1.

    Shifting costs and limit by one constant, or scaling both by one positive factor, leaves every
    match's worth (limit - cost) in proportion, so the optimum stays. The costs end up in [0, 1]:
    lap's lapjv treats values near 1e6 as infinite and then returns wrong matchings. For
    max_cost = inf the limit is set above n times the cost range, so one more match always
    outweighs any difference in cost: maximum cardinality first.
    """
    if cost.size == 0:
        return cost, 1.0
    lo = float(cost.min())
    if np.isfinite(max_cost):
        span = float(max_cost) - lo
        if span <= 0:  # every allowed pair costs exactly max_cost: all worth nothing
            return np.zeros_like(cost), 0.0
        return (cost - lo) / span, 1.0
    span = float(cost.max()) - lo
    shifted = (cost - lo) / span if span > 0 else np.zeros_like(cost)
    return shifted, float(n + 1)


def _lapjv(matrix: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """lapjv on a dense matrix whose impossible entries already exceed `limit`."""
    x = lap.lapjv(matrix, extend_cost=True, cost_limit=limit, return_cost=False)[0]
    rows = np.flatnonzero(x >= 0)
    cols = x[rows].astype(np.intp)
    keep = matrix[rows, cols] <= limit
    return rows[keep].astype(np.intp), cols[keep]


def solve_dense(cost: np.ndarray, max_cost: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching on a dense (T, D) matrix; entries > max_cost (or not finite) are impossible.

    Returns matched (rows, cols), sorted by row. Deterministic.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost must be 2-D, got shape {cost.shape}")
    if cost.size == 0:
        return _empty()
    if np.isnan(max_cost):
        raise ValueError("max_cost is NaN")
    allowed = (cost <= max_cost) & np.isfinite(cost)
    if not allowed.any():
        return _empty()
    values, limit = _effective_limit(cost[allowed], max_cost, min(cost.shape))
    matrix = np.full(cost.shape, limit + 1.0 + abs(limit))
    matrix[allowed] = values
    return _lapjv(matrix, limit)


def solve_sparse(n_rows: int, n_cols: int, rows: np.ndarray, cols: np.ndarray, cost: np.ndarray,
                 max_cost: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching over the given (row, col, cost) pairs only; pairs with cost > max_cost and absent pairs are impossible. Returns matched (rows, cols), sorted by row. Deterministic.

    A pair given more than once counts with its lowest cost.
    """
    rows = np.asarray(rows, dtype=np.intp).reshape(-1)
    cols = np.asarray(cols, dtype=np.intp).reshape(-1)
    cost = np.asarray(cost, dtype=np.float64).reshape(-1)
    if not (rows.shape == cols.shape == cost.shape):
        raise ValueError(f"rows, cols and cost differ in length: {rows.shape[0]}, {cols.shape[0]}, {cost.shape[0]}")
    if np.isnan(max_cost):
        raise ValueError("max_cost is NaN")
    if rows.size and (rows.min() < 0 or rows.max() >= n_rows or cols.min() < 0 or cols.max() >= n_cols):
        raise ValueError(f"pair indices out of range for a {n_rows} x {n_cols} problem")
    keep = (cost <= max_cost) & np.isfinite(cost)
    if not keep.all():
        rows, cols, cost = rows[keep], cols[keep], cost[keep]
    if rows.size == 0:
        return _empty()
    rows, cols, cost = _dedupe(rows, cols, cost, n_cols)

    # Relabel the rows and columns that have a pair, densely, in increasing order.
    urows, r = np.unique(rows, return_inverse=True)
    ucols, c = np.unique(cols, return_inverse=True)
    nr, nc = urows.size, ucols.size
    cost, limit = _effective_limit(cost, max_cost, min(nr, nc))
    if nr * nc <= _DENSE_CELLS:
        mr, mc = _dense_block(r, c, cost, nr, nc, limit)
        return urows[mr], ucols[mc]

    graph = coo_matrix((np.ones(r.size, dtype=np.int8), (r, nr + c)), shape=(nr + nc, nr + nc)).tocsr()
    _, label = connected_components(graph, directed=False)
    comp = label[r]  # component of each pair
    n_comp = int(label.max()) + 1
    comp_rows = np.bincount(label[:nr], minlength=n_comp)
    comp_cols = np.bincount(label[nr:], minlength=n_comp)

    out_r, out_c = [], []
    # A component with one row or one column matches exactly one pair: its cheapest (the lowest
    # index wins a tie), for all such components at once.
    star = (comp_rows == 1) | (comp_cols == 1)
    on_star = star[comp]
    if on_star.any():
        idx = np.flatnonzero(on_star)
        order = idx[np.lexsort((c[idx], r[idx], cost[idx], comp[idx]))]
        first = np.ones(order.size, dtype=bool)
        first[1:] = comp[order[1:]] != comp[order[:-1]]
        best = order[first]
        out_r.append(r[best])
        out_c.append(c[best])
    rest = np.flatnonzero(~on_star)
    if rest.size:
        # Group the remaining pairs by component; within each, local dense indices.
        rest = rest[np.argsort(comp[rest], kind="stable")]
        cut = np.flatnonzero(np.diff(comp[rest])) + 1
        for block in np.split(rest, cut):
            br, bc = r[block], c[block]
            lr, li = np.unique(br, return_inverse=True)
            lc, lj = np.unique(bc, return_inverse=True)
            mr, mc = _dense_block(li, lj, cost[block], lr.size, lc.size, limit)
            out_r.append(lr[mr])
            out_c.append(lc[mc])
    mr = np.concatenate(out_r)
    mc = np.concatenate(out_c)
    order = np.argsort(mr, kind="stable")
    return urows[mr[order]], ucols[mc[order]]


def _dense_block(r: np.ndarray, c: np.ndarray, cost: np.ndarray, nr: int, nc: int,
                 limit: float) -> tuple[np.ndarray, np.ndarray]:
    matrix = np.full((nr, nc), limit + 1.0 + abs(limit))
    matrix[r, c] = cost
    return _lapjv(matrix, limit)


def _dedupe(rows: np.ndarray, cols: np.ndarray, cost: np.ndarray, n_cols: int):
    """Keep the cheapest copy of each (row, col); cheap when the pairs are already sorted and unique."""
    key = rows * n_cols + cols
    if key.size < 2:
        return rows, cols, cost
    step = np.diff(key)
    if (step > 0).all():
        return rows, cols, cost
    order = np.lexsort((cost, key))
    key = key[order]
    first = np.ones(key.size, dtype=bool)
    first[1:] = key[1:] != key[:-1]
    pick = order[first]
    return rows[pick], cols[pick], cost[pick]
