"""mifkit.assignment cases that the random (hypothesis) tests never draw: ties, single cells,
negative or large costs with no limit, duplicates in sorted input, the index checks and which
solver settles which component. Each one was a surviving mutant of `scripts/mutation_testing.py`."""

from __future__ import annotations

import numpy as np
import pytest

import mifkit.assignment as assignment
from mifkit.assignment import solve_dense, solve_sparse


def pairs(mr, mc):
    return list(zip(mr.tolist(), mc.tolist()))


@pytest.fixture
def lapjv_shapes(monkeypatch):
    """The shape of every dense problem handed to lapjv (one per component that no shortcut settles)."""
    shapes = []
    real = assignment._lapjv

    def counting(matrix, limit):
        shapes.append(matrix.shape)
        return real(matrix, limit)

    monkeypatch.setattr(assignment, "_lapjv", counting)
    return shapes


def test_tied_cheapest_columns_go_to_the_lowest_column_once():
    # Row 0: one pair; row 1: two columns at the same cost; row 2: three. Each row is matched once,
    # to its lowest tied column, whatever order the pairs come in.
    rows = np.array([0, 1, 1, 2, 2, 2])
    cols = np.array([0, 1, 2, 3, 4, 5])
    cost = np.array([0.3, 0.5, 0.5, 0.2, 0.2, 0.2])
    want = [(0, 0), (1, 1), (2, 3)]
    assert pairs(*solve_sparse(3, 6, rows, cols, cost, 1.0)) == want
    order = np.array([5, 2, 0, 4, 1, 3])
    dup = np.r_[order, 0]  # a duplicate forces the de-duplicating sort
    assert pairs(*solve_sparse(3, 6, rows[dup], cols[dup], cost[dup], 1.0)) == want


def test_duplicate_pair_in_sorted_input_counts_with_its_lowest_cost():
    # Sorted by (row, col) with (0, 0) given twice, cheap copy first. Both shortcuts collide, so
    # lapjv decides: with (0, 0) at 0.0, {(0,0), (1,1)} = 0.6 beats {(0,1), (1,0)} = 0.7; with the
    # dear copy (0.9) it would not.
    rows = np.array([0, 0, 0, 1, 1])
    cols = np.array([0, 0, 1, 0, 1])
    cost = np.array([0.0, 0.9, 0.5, 0.2, 0.6])
    assert pairs(*solve_sparse(2, 2, rows, cols, cost, 1.0)) == [(0, 0), (1, 1)]


def test_single_cell_and_single_allowed_entry():
    assert pairs(*solve_dense(np.array([[0.5]]), 1.0)) == [(0, 0)]
    # One allowed entry of any scale is matched (no limit of 1 left over from a normalisation).
    assert pairs(*solve_dense(np.array([[5.0, np.inf], [np.inf, 20.0]]), 10.0)) == [(0, 0)]


@pytest.mark.parametrize("split", [False, True])
def test_no_limit_with_negative_equal_or_large_costs_is_max_cardinality_then_min_cost(split, monkeypatch):
    if split:
        monkeypatch.setattr(assignment, "_DENSE_CELLS", 0)
    rows = np.array([0, 0, 1, 1, 2])
    cols = np.array([0, 1, 0, 1, 1])
    # Both rows 0, 1 prefer column 0 and both columns prefer row 0: lapjv decides. Row 2 only has
    # column 1, so a maximum matching (two pairs) leaves one row out.
    for base in (-3.0, 0.0, 100.0):
        cost = base + np.array([0.1, 0.25, 0.2, 0.3, 0.9])
        got = pairs(*solve_sparse(3, 2, rows, cols, cost, np.inf))
        assert got == [(0, 0), (1, 1)], base  # 0.1 + 0.3 < 0.25 + 0.2 < anything with row 2
    # All costs equal: any maximum matching, and no division by a zero span.
    with np.errstate(all="raise"):
        mr, mc = solve_sparse(2, 2, np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]), np.full(4, 0.7), np.inf)
    assert len(mr) == 2 and sorted(mc.tolist()) == [0, 1]


@pytest.mark.parametrize("split", [False, True])
def test_every_allowed_pair_exactly_at_max_cost(split, monkeypatch):
    # All pairs are worth nothing: taking some or none is optimal, but the call must not fail or
    # divide by zero on the empty cost span.
    if split:
        monkeypatch.setattr(assignment, "_DENSE_CELLS", 0)
    with np.errstate(all="raise"):
        mr, mc = solve_sparse(3, 3, np.array([0, 0, 1, 1, 2]), np.array([0, 1, 0, 1, 2]), np.full(5, 0.4), 0.4)
    assert len(set(mr.tolist())) == len(mr) and len(set(mc.tolist())) == len(mc)
    assert set(pairs(mr, mc)) <= {(0, 0), (0, 1), (1, 0), (1, 1), (2, 2)}


def test_index_arrays_of_any_shape_and_integer_type_give_intp():
    rows = np.array([[0], [1]], dtype=np.int32)
    cols = np.array([[1], [0]], dtype=np.int32)
    cost = np.array([[0.2], [0.3]])
    mr, mc = solve_sparse(2, 2, rows, cols, cost, 1.0)
    assert mr.dtype == np.intp and mc.dtype == np.intp and mr.ndim == 1
    assert pairs(mr, mc) == [(0, 1), (1, 0)]


def test_input_errors_name_the_problem():
    one = np.array([0])
    with pytest.raises(ValueError, match=r"pair indices out of range for a 2 x 2 problem"):
        solve_sparse(2, 2, np.array([0, 1]), np.array([0, 2]), np.array([0.1, 0.1]), 1.0)  # column == n_cols
    with pytest.raises(ValueError, match=r"differ in length: 1, 2, 1"):
        solve_sparse(2, 2, one, np.array([0, 1]), np.array([0.1]), 1.0)
    with pytest.raises(ValueError, match=r"^max_cost is NaN$"):
        solve_sparse(2, 2, one, one, np.array([0.1]), float("nan"))
    with pytest.raises(ValueError, match=r"^max_cost is NaN$"):
        solve_dense(np.zeros((2, 2)), float("nan"))
    with pytest.raises(ValueError, match=r"cost must be 2-D, got shape \(3,\)"):
        solve_dense(np.zeros(3), 1.0)


def test_shortcut_components_never_reach_lapjv(lapjv_shapes, monkeypatch):
    monkeypatch.setattr(assignment, "_DENSE_CELLS", 0)
    # A: row 0 with columns 0, 1 (the row shortcut settles it; both columns want row 0).
    # B: column 2 with rows 1, 2 (the column shortcut settles it; both rows want column 2).
    rows = np.array([0, 0, 1, 2])
    cols = np.array([0, 1, 2, 2])
    cost = np.array([0.4, 0.1, 0.3, 0.2])
    assert pairs(*solve_sparse(3, 3, rows, cols, cost, 1.0)) == [(0, 1), (2, 2)]
    assert lapjv_shapes == []


def test_global_shortcuts_need_no_lapjv(lapjv_shapes):
    # The rows' cheapest columns are distinct (the columns' cheapest rows collide): taken at once.
    got = solve_sparse(2, 2, np.array([0, 0, 1]), np.array([0, 1, 1]), np.array([0.1, 0.15, 0.2]), 1.0)
    assert pairs(*got) == [(0, 0), (1, 1)]
    # The columns' cheapest rows are distinct (the rows' cheapest columns collide).
    got = solve_sparse(2, 2, np.array([0, 1, 1]), np.array([0, 0, 1]), np.array([0.1, 0.15, 0.2]), 1.0)
    assert pairs(*got) == [(0, 0), (1, 1)]
    assert lapjv_shapes == []


def test_large_problem_solves_each_hard_component_apart(lapjv_shapes):
    # 40 disjoint 2 x 2 blocks (80 x 80 > _DENSE_CELLS) where both shortcuts collide: 40 lapjv calls
    # on 2 x 2 matrices, not one on the whole problem nor one on all hard blocks together.
    block_rows = np.array([0, 0, 1, 1])
    block_cols = np.array([0, 1, 0, 1])
    block_cost = np.array([0.1, 0.2, 0.15, 0.5])  # both rows and both columns want (., 0) / (0, .)
    n_blocks = 40
    offset = 2 * np.repeat(np.arange(n_blocks), 4)
    rows = np.tile(block_rows, n_blocks) + offset
    cols = np.tile(block_cols, n_blocks) + offset
    cost = np.tile(block_cost, n_blocks)
    mr, mc = solve_sparse(2 * n_blocks, 2 * n_blocks, rows, cols, cost, 1.0)
    assert 2 * n_blocks * 2 * n_blocks > assignment._DENSE_CELLS
    assert lapjv_shapes == [(2, 2)] * n_blocks
    # each block: (0,1) + (1,0) = 0.35 beats (0,0) + (1,1) = 0.6
    assert pairs(mr, mc) == [(2 * b + i, 2 * b + 1 - i) for b in range(n_blocks) for i in (0, 1)]


def test_no_limit_keeps_max_cardinality_over_a_wide_negative_range():
    # Costs -1 .. 3: two expensive matches (0, 1) + (1, 0) must beat the single cheap (0, 0). A cost
    # range measured wrongly (max + min instead of max - min) lets the single match win.
    mr, mc = solve_sparse(2, 2, np.array([0, 0, 1]), np.array([0, 1, 0]), np.array([-1.0, 3.0, 3.0]), np.inf)
    assert pairs(mr, mc) == [(0, 1), (1, 0)]
