# MIFT with Algorithm 1's Regress_and_Classify step (paper Sec. 3, Tracktor's regression): after the
# motion prediction, each confirmed track's box is regressed onto the person in the new image by the
# refine head trained here (mifkit/weights/refine_head.pt, `mifkit refine train`, docs/paper.md), and the
# detections left unmatched are scored by it for the birth rule.
# The policy below is the best of the 102 of benchmarks/refine_cv.py over the ten image sequences by the
# score that its cross-validation by fold uses, each sequence run with the head of the fold that held it
# out (held-out figures and the unseen-detector check: docs/results.md, "Births scored by the head"):
# - update_unmatched true with trust_score 0.9: a track no detection matched is carried on its refined
#   box (Tracktor), but only while the head scores that box 0.9 or more (carrying every box, trust 0.5,
#   doubled the false positives on ADL-Rundle-6), and for at most max_carry 2 frames in a row; then the
#   track keeps its motion prediction and ages as without refine;
# - vouch_score 0.98, vouch_max_iou 0.1: an unmatched detection the head scores 0.98 or more starts a
#   track even below the lifecycle's min_birth_score, unless it overlaps a track or a stronger detection
#   (the only rule that moved MOT16-05, whose errors are all misses);
# - box_weight 1: a trusted box replaces the prediction;
# - min_person_score 0: the person score ends no track (ending tracks on it cost IDF1 held out);
# - birth_iou 0.3: an unmatched detection overlapping a refined track box by more starts no track
#   (NMS([B_t, D_t])).
#   mifkit run pipelines/mift_refine.yaml --data examples/data/TUD-Campus --out runs/refine
name: mift_refine
description: MIFT + refine head (Regress_and_Classify and NMS([B_t, D_t]) of Algorithm 1).
extends: mift.yaml
refine:
  use: head
  params:
    num_threads: 1
    min_person_score: 0.0   # Tracktor's sigma_active is 0.5
    trust_score: 0.9
    min_refine_iou: 0.0
    kill_frames: 1
    box_weight: 1.0
    birth_iou: 0.3
    update_unmatched: true
    max_carry: 2
    max_lost: 0
    vouch_score: 0.98
    vouch_max_iou: 0.1
    veto_score: 0.0
    vouch_max_cover: 1.0        # no part test: it changed no figure of this policy (docs/results.md, 2026-12-25)
    regress_detections: false   # Tracktor regresses the detections; here it cost HOTA on YOLOv5l boxes
