"""Rank-1 / mAP on hand-built distance matrices with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.reid.metrics import all_vs_all, rank_map_from_distance


def test_known_ranks_and_average_precision():
    # 2 queries, gallery of 5. Query 0 (id A, cam 1): gallery ranks by distance: g1(B) g0(A) g3(A) g2(C) g4(A, cam 1)
    # g4 has the query's id and camera -> removed.  Matches at ranks 2 and 3 -> AP = (1/2 + 2/3) / 2.
    dist = np.array([[0.2, 0.1, 0.5, 0.3, 0.0],
                     [0.9, 0.8, 0.1, 0.7, 0.6]])
    g_pids = ["A", "B", "C", "A", "A"]
    g_cams = [2, 2, 2, 3, 1]
    q_pids = ["A", "C"]
    q_cams = [1, 1]
    r = rank_map_from_distance(dist, q_pids, g_pids, q_cams, g_cams)
    ap0 = (1 / 2 + 2 / 3) / 2
    ap1 = 1.0  # query 1 (C): g2 is nearest and the only match
    assert r["num_queries"] == 2
    assert r["rank1"] == pytest.approx(0.5)
    assert r["rank5"] == pytest.approx(1.0)
    assert r["mAP"] == pytest.approx((ap0 + ap1) / 2)


def test_query_without_cross_camera_match_is_skipped():
    dist = np.array([[0.1, 0.2]])
    r = rank_map_from_distance(dist, ["A"], ["A", "B"], [1], [1, 2])
    assert r["num_queries"] == 0


def test_ties_are_broken_by_gallery_order():
    dist = np.zeros((1, 3))
    r = rank_map_from_distance(dist, ["A"], ["B", "A", "A"], [1], [2, 2, 3])
    assert r["rank1"] == 0.0
    assert r["mAP"] == pytest.approx((1 / 2 + 2 / 3) / 2)


def test_all_vs_all_perfect_and_swapped_features():
    # 3 identities x 2 cameras; features are one-hot per identity -> perfect retrieval
    pids = np.array([0, 0, 1, 1, 2, 2])
    cams = np.array([1, 2, 1, 2, 1, 2])
    f = np.eye(3, dtype=np.float32)[pids]
    r = all_vs_all(f, pids, cams, chunk=4)
    assert r["rank1"] == 1.0 and r["mAP"] == 1.0 and r["num_queries"] == 6
    # give identity 2's camera-2 image the feature of identity 0: queries 4 and 5 fail, 0 and 1 get a distractor
    f2 = f.copy()
    f2[5] = f[0]
    r2 = all_vs_all(f2, pids, cams, chunk=4)
    assert r2["rank1"] == pytest.approx(4 / 6)
    # queries 0-3 still find their own identity first (AP 1).  Queries 4 and 5 (identity 2) now have all their
    # cross-camera gallery at distance 1 (ties, stable order): their only match comes 5th -> AP 1/5 each.
    assert r2["mAP"] == pytest.approx((4 + 2 / 5) / 6)
