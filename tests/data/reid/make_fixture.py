"""Regenerate the re-id test fixture from TUD-Campus (MOTChallenge, CC BY-NC-SA 3.0).

Writes ten 64x128 (width x height) person crops (`crops/<id>_<frame>.jpg`, identities 1-5 at two frames each),
one half-resolution frame (`frame_000001_half.jpg`, 320x240) and its gt boxes scaled by 0.5 (`frame_boxes.txt`,
x1,y1,x2,y2 per line).  Run: python tests/data/reid/make_fixture.py /work/shared/data/frames/TUD-Campus
"""
import sys
from pathlib import Path

import cv2

seq = Path(sys.argv[1] if len(sys.argv) > 1 else "/work/shared/data/frames/TUD-Campus")
here = Path(__file__).resolve().parent
rows = [l.strip().split(",") for l in open(seq / "gt" / "gt.txt") if l.strip()]
(here / "crops").mkdir(exist_ok=True)
wanted = {(1, i) for i in range(1, 6)} | {(40, i) for i in range(1, 6)}
for r in rows:
    f, tid = int(r[0]), int(r[1])
    if (f, tid) not in wanted:
        continue
    x, y, w, h = (float(v) for v in r[2:6])
    img = cv2.imread(str(seq / "img1" / f"{f:06d}.jpg"))
    H, W = img.shape[:2]
    crop = img[max(int(y), 0):min(int(y + h), H), max(int(x), 0):min(int(x + w), W)]
    cv2.imwrite(str(here / "crops" / f"{tid}_{f:06d}.jpg"), cv2.resize(crop, (64, 128), interpolation=cv2.INTER_AREA),
                [cv2.IMWRITE_JPEG_QUALITY, 90])
img = cv2.imread(str(seq / "img1" / "000001.jpg"))
cv2.imwrite(str(here / "frame_000001_half.jpg"), cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA),
            [cv2.IMWRITE_JPEG_QUALITY, 85])
with open(here / "frame_boxes.txt", "w") as fh:
    for r in rows:
        if int(r[0]) == 1:
            x, y, w, h = (float(v) * 0.5 for v in r[2:6])
            fh.write(f"{x:.1f},{y:.1f},{x + w:.1f},{y + h:.1f}\n")
