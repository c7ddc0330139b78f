"""Linear assignment over a sparse candidate graph (what association stages call).

Objective (the `lap.lapjv(..., extend_cost=True, cost_limit=max_cost)` convention): choose a
matching M among the allowed pairs minimising

    sum_{(r, c) in M} cost[r, c]  +  max_cost / 2 * (#unmatched rows + #unmatched cols),

i.e. each match is worth ``max_cost - cost``: a pair above ``max_cost`` is never taken, and one at
exactly ``max_cost`` is worth nothing (it may or may not be taken). With ``max_cost = inf`` this
becomes: a maximum-cardinality matching of minimum total cost. NaN and infinite costs are
impossible pairs.

`solve_sparse` splits the bipartite graph of the allowed pairs into connected components. Where
the rows' (or the columns') cheapest pairs do not collide, taking them is optimal, which settles
most components at once, vectorised (after blocking and gating the graph falls apart into small
pieces, mostly single pairs and stars); the rest are solved one by one with lapjv, far cheaper as
several small dense problems than as one large one.
"""

from __future__ import annotations

import lap
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["solve_sparse", "solve_checked", "solve_dense", "cheapest_pairs"]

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
    rows = (x >= 0).nonzero()[0]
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
    """Minimum-cost matching over the given (row, col, cost) pairs only; pairs with cost > max_cost
    and absent pairs are impossible. Returns matched (rows, cols), sorted by row. Deterministic.

    The objective is the module's (lapjv's cost_limit convention). A pair given more than once
    counts with its lowest cost.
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
    return solve_checked(rows, cols, cost, max_cost)


def solve_checked(rows: np.ndarray, cols: np.ndarray, cost: np.ndarray,
                  max_cost: float) -> tuple[np.ndarray, np.ndarray]:
    """`solve_sparse` for callers that already guarantee its input checks: intp index arrays of one
    length, distinct (row, col) pairs sorted by row then column (as candidate graphs are), finite
    costs all <= max_cost. The checks cost more than the matching itself on a typical frame, so the
    association's hot path skips them."""
    n = rows.size
    if n <= 1:
        return (rows, cols) if n else _empty()
    # Shortcut: every allowed match is worth max_cost - cost >= 0, so sum over rows of (max_cost - the
    # row's cheapest cost) bounds any matching's worth. If the rows' cheapest pairs use distinct
    # columns, taking them all reaches the bound: optimal. The same holds with rows and columns
    # swapped. Blocking makes this the common case; it is decided per component further down.
    row_best = _sorted_row_minima(rows, cost)  # one pair per row (ties: lowest column), rows ascending
    best_cols = cols if row_best is None else cols[row_best]
    if np.bincount(best_cols).max() <= 1:
        return (rows, cols) if row_best is None else (rows[row_best], best_cols)
    col_best = cheapest_pairs(cols, rows, cost)  # one pair per column (ties: lowest row)
    best_rows = rows[col_best]
    if np.bincount(best_rows).max() <= 1:
        pick = col_best[np.argsort(best_rows, kind="stable")]
        return rows[pick], cols[pick]

    # Relabel the rows and columns that have a pair, densely, in increasing order.
    urows, r = _relabel(rows)
    ucols, c = _relabel(cols)
    nr, nc = urows.size, ucols.size
    if row_best is None:
        row_best = np.arange(n)
    row_claims = np.bincount(c[row_best], minlength=nc)
    col_claims = np.bincount(r[col_best], minlength=nr)
    cost, limit = _effective_limit(cost, max_cost, min(nr, nc))
    if nr * nc <= _DENSE_CELLS:
        mr, mc = _dense_block(r, c, cost, nr, nc, limit)
        return urows[mr], ucols[mc]

    graph = coo_matrix((np.ones(r.size, dtype=np.int8), (r, nr + c)), shape=(nr + nc, nr + nc)).tocsr()
    n_comp, label = connected_components(graph, directed=False)
    # A column claimed twice spoils the row shortcut for its component; likewise a row claimed twice.
    row_ok = np.ones(n_comp, dtype=bool)
    row_ok[label[nr + np.flatnonzero(row_claims > 1)]] = False
    col_ok = np.ones(n_comp, dtype=bool)
    col_ok[label[np.flatnonzero(col_claims > 1)]] = False
    col_ok &= ~row_ok

    by_rows = row_best[row_ok[label[r[row_best]]]]
    by_cols = col_best[col_ok[label[r[col_best]]]]
    out_r, out_c = [r[by_rows], r[by_cols]], [c[by_rows], c[by_cols]]
    hard = ~(row_ok | col_ok)
    if hard.any():
        comp = label[r]
        rest = np.flatnonzero(hard[comp])
        rest = rest[np.argsort(comp[rest], kind="stable")]
        cut = np.flatnonzero(np.diff(comp[rest])) + 1
        for block in np.split(rest, cut):
            lr, li = np.unique(r[block], return_inverse=True)
            lc, lj = np.unique(c[block], return_inverse=True)
            mr, mc = _dense_block(li, lj, cost[block], lr.size, lc.size, limit)
            out_r.append(lr[mr])
            out_c.append(lc[mc])
    mr = np.concatenate(out_r)
    mc = np.concatenate(out_c)
    order = np.argsort(mr, kind="stable")
    return urows[mr[order]], ucols[mc[order]]


def _sorted_row_minima(rows: np.ndarray, cost: np.ndarray) -> np.ndarray | None:
    """Index of the cheapest pair of each row for pairs sorted by (row, column), ties to the lowest
    column; None when every row has one pair (all of them are the minima). A segmented minimum: no
    sort, unlike `cheapest_pairs`, which the few dozen pairs of a frame notice."""
    n = rows.size
    new_row = np.empty(n, dtype=bool)
    new_row[0] = True
    np.not_equal(rows[1:], rows[:-1], out=new_row[1:])
    starts = new_row.nonzero()[0]
    if len(starts) == n:
        return None
    seg = np.cumsum(new_row) - 1
    at_min = (cost == np.minimum.reduceat(cost, starts)[seg]).nonzero()[0]
    first = np.empty(len(at_min), dtype=bool)
    first[0] = True
    np.not_equal(seg[at_min[1:]], seg[at_min[:-1]], out=first[1:])
    return at_min[first]


def _relabel(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(x, return_inverse=True)`` for small non-negative indices, without a sort (a
    presence mask over 0..max): several times faster on the few dozen pairs of a frame."""
    n = int(x.max()) + 1
    present = np.zeros(n, dtype=bool)
    present[x] = True
    values = present.nonzero()[0]
    label = np.empty(n, dtype=np.intp)
    label[values] = np.arange(values.size)
    return values, label[x]


def cheapest_pairs(a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Index of the cheapest pair of each a = 0..max (ties: lowest b), in order of a."""
    order = np.lexsort((b, cost, a))
    first = np.ones(order.size, dtype=bool)
    first[1:] = a[order[1:]] != a[order[:-1]]
    return order[first]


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
