"""Re-identification metrics: CMC rank-k and mean average precision.

Protocol (the one of ``../shared/weights/README.md``): *all-vs-all across cameras*.  Every image is a query
against every other image; gallery images of the query's own identity seen by the query's own camera are removed
(they are trivial matches), as in the standard Market-1501 protocol.  Images of *other* identities from the same
camera stay in the gallery as distractors.  A query whose identity has no image in another camera is skipped.
"""

from __future__ import annotations

import numpy as np


def _codes(values) -> np.ndarray:
    _, inv = np.unique(np.asarray(values), return_inverse=True)
    return inv.astype(np.int64)


def rank_map_from_distance(dist: np.ndarray, q_pids, g_pids, q_cams, g_cams, *,
                           q_index: np.ndarray | None = None, ranks=(1, 5, 10)) -> dict:
    """CMC and mAP from a (Q, G) distance matrix (smaller = more similar).

    ``q_index[i]`` (optional) is the gallery column of query ``i`` itself; that column is always excluded
    (all-vs-all).  Gallery entries with the query's identity *and* camera are excluded.  Ties are broken by gallery
    order (stable sort), so results are deterministic.  Returns fractions in [0, 1]:
    ``{"rank1", "rank5", "rank10", "mAP", "num_queries"}``.
    """
    dist = np.asarray(dist, dtype=np.float64)
    allp = _codes(list(q_pids) + list(g_pids))
    allc = _codes(list(q_cams) + list(g_cams))
    Q, G = dist.shape
    qp, gp = allp[:Q], allp[Q:]
    qc, gc = allc[:Q], allc[Q:]
    cmc_hits = np.zeros(max(ranks), dtype=np.float64)
    aps = []
    for i in range(Q):
        keep = ~((gp == qp[i]) & (gc == qc[i]))
        if q_index is not None and q_index[i] >= 0:
            keep[q_index[i]] = False
        d = dist[i, keep]
        match = gp[keep] == qp[i]
        if not match.any():
            continue
        order = np.argsort(d, kind="stable")
        m = match[order]
        first = int(np.argmax(m))
        if first < len(cmc_hits):
            cmc_hits[first:] += 1
        hits = np.flatnonzero(m)
        precision = np.arange(1, len(hits) + 1) / (hits + 1)
        aps.append(precision.mean())
    n = len(aps)
    out: dict[str, float] = {"num_queries": n}
    for r in ranks:
        out[f"rank{r}"] = float(cmc_hits[r - 1] / n) if n else float("nan")
    out["mAP"] = float(np.mean(aps)) if n else float("nan")
    return out


def all_vs_all(features: np.ndarray, pids, cams, *, chunk: int = 1024, ranks=(1, 5, 10)) -> dict:
    """All-vs-all cosine-distance evaluation of L2-normalised features (chunked over queries)."""
    f = np.asarray(features, dtype=np.float32)
    pids = np.asarray(pids)
    cams = np.asarray(cams)
    n = len(f)
    hits = np.zeros(max(ranks))
    ap_sum, nq = 0.0, 0
    for s in range(0, n, chunk):
        e = min(s + chunk, n)
        d = 1.0 - f[s:e] @ f.T
        r = rank_map_from_distance(d, pids[s:e], pids, cams[s:e], cams, q_index=np.arange(s, e), ranks=ranks)
        k = r["num_queries"]
        if k:
            for j in ranks:
                hits[j - 1] += r[f"rank{j}"] * k
            ap_sum += r["mAP"] * k
            nq += k
    out: dict[str, float] = {"num_queries": nq, "num_images": n, "num_ids": int(len(np.unique(pids)))}
    for j in ranks:
        out[f"rank{j}"] = float(hits[j - 1] / nq) if nq else float("nan")
    out["mAP"] = float(ap_sum / nq) if nq else float("nan")
    return out
