"""Regenerates results/TUD-Campus.txt: a synthetic tracker output derived from the TUD-Campus gt.

Run from the repository root: `python tests/data/eval/make_tud_campus_results.py`.
Deterministic (fixed seed): about 10% of the boxes dropped, every box jittered, track 3 takes a
new id from frame 40, tracks 4 and 5 exchange ids from frame 35, and a false track (id 900) in
frames 10-20.
"""

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def main() -> None:
    rng = np.random.default_rng(2024)
    gt = HERE / "gt" / "TUD-Campus" / "gt" / "gt.txt"
    rows = [line.strip().split(",") for line in gt.read_text().splitlines() if line.strip()]
    out = []
    for r in rows:
        f, i = int(r[0]), int(r[1])
        x, y, w, h = map(float, r[2:6])
        if rng.random() < 0.1:
            continue                      # missed box
        if i == 3 and f >= 40:
            i = 103                       # identity switch
        elif i in (4, 5) and f >= 35:
            i = 9 - i                     # two tracks exchange identities
        x += rng.normal(0, 4)
        y += rng.normal(0, 4)
        w *= 1 + rng.normal(0, 0.05)
        h *= 1 + rng.normal(0, 0.05)
        out.append((f, i, x, y, w, h))
    for f in range(10, 21):
        out.append((f, 900, 560.0, 40.0, 50.0, 120.0))   # a false track
    out.sort()
    text = "".join(f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},1,-1,-1,-1\n" for f, i, x, y, w, h in out)
    (HERE / "results" / "TUD-Campus.txt").write_text(text)


if __name__ == "__main__":
    main()
