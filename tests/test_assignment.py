"""solve_sparse / solve_dense against lap.lapjv on the full matrix, on random sparse problems."""

from __future__ import annotations

import lap
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mifkit.assignment as assignment
from mifkit.assignment import solve_dense, solve_sparse

BIG = 1e3  # lap.lapjv mistakes values near 1e6 for infinity; every cost here is in [0, 1]


def reference(n_rows, n_cols, rows, cols, cost, max_cost):
    """Plain dense lapjv with absent pairs priced out; the objective of its matching."""
    matrix = np.full((n_rows, n_cols), BIG)
    np.minimum.at(matrix, (rows, cols), cost)
    if n_rows == 0 or n_cols == 0:
        return objective([], max_cost, n_rows, n_cols), 0
    x = lap.lapjv(matrix, extend_cost=True, cost_limit=max_cost, return_cost=False)[0]
    r = np.flatnonzero(x >= 0)
    c = x[r]
    ok = matrix[r, c] <= max_cost
    return objective(matrix[r[ok], c[ok]], max_cost, n_rows, n_cols), int(ok.sum())


def objective(matched_costs, max_cost, n_rows, n_cols):
    k = len(matched_costs)
    return float(np.sum(matched_costs)) + max_cost / 2 * (n_rows - k + n_cols - k)


def check_matching(n_rows, n_cols, rows, cols, cost, max_cost, mr, mc):
    """A valid matching over allowed pairs, sorted by row; returns the cost of each match."""
    assert mr.dtype == np.intp and mc.dtype == np.intp and mr.shape == mc.shape
    assert np.all(np.diff(mr) > 0), "rows not sorted or matched twice"
    assert len(set(mc.tolist())) == len(mc), "a column matched twice"
    best = {}
    for r, c, v in zip(rows.tolist(), cols.tolist(), cost.tolist()):
        if np.isfinite(v):
            best[(r, c)] = min(v, best.get((r, c), np.inf))
    out = []
    for r, c in zip(mr.tolist(), mc.tolist()):
        assert (r, c) in best, f"({r}, {c}) is not a given pair"
        assert best[(r, c)] <= max_cost
        out.append(best[(r, c)])
    return np.array(out)


@st.composite
def problems(draw, max_side=14):
    n_rows = draw(st.integers(0, max_side))
    n_cols = draw(st.integers(0, max_side))
    density = draw(st.sampled_from([0.05, 0.2, 0.5, 1.0]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    present = rng.random((n_rows, n_cols)) < density
    rows, cols = np.nonzero(present)
    cost = rng.random(rows.size)
    if draw(st.booleans()):  # shuffled order and a few duplicate pairs
        dup = rng.integers(0, max(rows.size, 1), size=rows.size // 4) if rows.size else np.zeros(0, int)
        rows, cols = np.r_[rows, rows[dup]], np.r_[cols, cols[dup]]
        cost = np.r_[cost, rng.random(dup.size)]
        perm = rng.permutation(rows.size)
        rows, cols, cost = rows[perm], cols[perm], cost[perm]
    max_cost = draw(st.sampled_from([0.2, 0.5, 0.9, 1.5]))
    return n_rows, n_cols, rows, cols, cost, max_cost


@settings(max_examples=200, deadline=None)
@given(problems(), st.booleans())
def test_sparse_matches_dense_lapjv_objective(problem, split):
    n_rows, n_cols, rows, cols, cost, max_cost = problem
    old = assignment._DENSE_CELLS
    assignment._DENSE_CELLS = 0 if split else old  # force the component split, or the dense fast path
    try:
        mr, mc = solve_sparse(n_rows, n_cols, rows, cols, cost, max_cost)
    finally:
        assignment._DENSE_CELLS = old
    got = check_matching(n_rows, n_cols, rows, cols, cost, max_cost, mr, mc)
    want, _ = reference(n_rows, n_cols, rows, cols, cost, max_cost)
    assert objective(got, max_cost, n_rows, n_cols) == pytest.approx(want, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(problems())
def test_dense_matches_lapjv_and_sparse(problem):
    n_rows, n_cols, rows, cols, cost, max_cost = problem
    matrix = np.full((n_rows, n_cols), np.inf)
    np.minimum.at(matrix, (rows, cols), cost)
    mr, mc = solve_dense(matrix, max_cost)
    got = check_matching(n_rows, n_cols, rows, cols, cost, max_cost, mr, mc)
    want, _ = reference(n_rows, n_cols, rows, cols, cost, max_cost)
    assert objective(got, max_cost, n_rows, n_cols) == pytest.approx(want, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(problems(max_side=9), st.booleans())
def test_infinite_max_cost_is_max_cardinality_then_min_cost(problem, split):
    n_rows, n_cols, rows, cols, cost, _ = problem
    old = assignment._DENSE_CELLS
    assignment._DENSE_CELLS = 0 if split else old
    try:
        mr, mc = solve_sparse(n_rows, n_cols, rows, cols, cost, np.inf)
    finally:
        assignment._DENSE_CELLS = old
    got = check_matching(n_rows, n_cols, rows, cols, cost, np.inf, mr, mc)
    # Reference: a perfect matching on the padded square matrix, absent pairs at a price that
    # outweighs any cost, so it first maximises the number of real pairs.
    n = max(n_rows, n_cols)
    if n == 0:
        assert len(got) == 0
        return
    matrix = np.full((n, n), BIG)
    matrix[n_rows:, :] = 0.0
    matrix[:, n_cols:] = 0.0
    np.minimum.at(matrix, (rows, cols), cost)
    x = lap.lapjv(matrix, return_cost=False)[0]
    real = [(r, x[r]) for r in range(n_rows) if x[r] < n_cols and matrix[r, x[r]] < BIG]
    assert len(got) == len(real)
    assert got.sum() == pytest.approx(sum(matrix[r, c] for r, c in real), abs=1e-9)


def test_large_sparse_problem_uses_components():
    # 600 x 600 with a few neighbours each: many components, stars and proper blocks alike.
    rng = np.random.default_rng(7)
    n = 600
    rows = np.repeat(np.arange(n), 3)
    cols = np.clip(rows + rng.integers(-2, 3, rows.size), 0, n - 1)
    cost = rng.random(rows.size)
    mr, mc = solve_sparse(n, n, rows, cols, cost, 0.8)
    got = check_matching(n, n, rows, cols, cost, 0.8, mr, mc)
    want, k = reference(n, n, rows, cols, cost, 0.8)
    assert objective(got, 0.8, n, n) == pytest.approx(want, abs=1e-9)
    assert len(got) == k


def test_hand_checked():
    # Row 0 prefers col 0, but giving col 0 to row 1 (its only option) is better overall.
    rows = np.array([0, 0, 1, 2])
    cols = np.array([0, 1, 0, 2])
    cost = np.array([0.1, 0.3, 0.2, 0.95])
    mr, mc = solve_sparse(3, 3, rows, cols, cost, 0.9)
    assert mr.tolist() == [0, 1] and mc.tolist() == [1, 0]  # (2, 2) costs more than max_cost
    mr, mc = solve_sparse(3, 3, rows, cols, cost, 1.0)
    assert mr.tolist() == [0, 1, 2] and mc.tolist() == [1, 0, 2]
    # Absent pairs are impossible even where the dense problem would want them.
    mr, mc = solve_sparse(2, 2, np.array([0]), np.array([0]), np.array([0.5]), 1.0)
    assert mr.tolist() == [0] and mc.tolist() == [0]


def test_empty_inputs():
    z = np.zeros(0)
    for args in [(0, 0), (5, 0), (0, 5), (5, 5)]:
        mr, mc = solve_sparse(*args, z.astype(int), z.astype(int), z, 1.0)
        assert mr.size == 0 and mc.size == 0 and mr.dtype == np.intp
    mr, mc = solve_dense(np.zeros((0, 4)), 1.0)
    assert mr.size == 0 and mc.size == 0
    mr, mc = solve_dense(np.full((3, 4), 2.0), 1.0)  # nothing allowed
    assert mr.size == 0
    mr, mc = solve_sparse(3, 3, np.array([0, 1]), np.array([1, 2]), np.array([np.nan, np.inf]), np.inf)
    assert mr.size == 0  # NaN and inf are impossible, even with no limit


def test_deterministic_and_input_checked():
    rng = np.random.default_rng(0)
    rows = rng.integers(0, 80, 400)
    cols = rng.integers(0, 80, 400)
    cost = rng.random(400).round(1)  # many ties
    a = solve_sparse(80, 80, rows, cols, cost, 0.5)
    b = solve_sparse(80, 80, rows.copy(), cols.copy(), cost.copy(), 0.5)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    with pytest.raises(ValueError):
        solve_sparse(2, 2, np.array([0, 2]), np.array([0, 0]), np.array([0.1, 0.1]), 1.0)
    with pytest.raises(ValueError):
        solve_sparse(2, 2, np.array([0]), np.array([0, 1]), np.array([0.1]), 1.0)


@pytest.mark.parametrize("scale", [1e-6, 1e7])
def test_cost_scale_does_not_matter(scale):
    # lapjv itself fails on values near 1e6; solve_sparse normalises before calling it.
    rng = np.random.default_rng(11)
    n = 40
    rows = rng.integers(0, n, 300)
    cols = rng.integers(0, n, 300)
    cost = rng.random(300)
    for max_cost in (0.6, np.inf):
        a = solve_sparse(n, n, rows, cols, cost, max_cost)
        b = solve_sparse(n, n, rows, cols, cost * scale + 5 * scale, max_cost * scale + 5 * scale)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        d = solve_dense(np.where(np.eye(n) > 0, cost[:n, None] * scale, np.inf), max_cost * scale)
        assert d[0].tolist() == np.flatnonzero(cost[:n] <= max_cost).tolist()
