# MIFT with Algorithm 1's Regress_and_Classify step (paper Sec. 3, Tracktor's regression): after the
# motion prediction, each confirmed track's box is regressed onto the person in the new image by the
# refine head trained here (mifkit/weights/refine_head.pt, `mifkit refine train`, docs/paper.md).
# The policy below is the best of 76 candidates (the 52 of docs/results.md, "Refine", plus 24 that carry
# missed tracks) over the ten image sequences by the score that the cross-validation by sequence uses,
# each sequence run with the head of the fold that held it out (mift on the flow camera; held-out
# figures and the unseen-detector check: docs/results.md, "Refine with mift's flow camera"):
# - update_unmatched true with trust_score 0.9: a track no detection matched is carried on its refined
#   box (Tracktor), but only while the head scores that box 0.9 or more; below, the track keeps its
#   motion prediction and ages as without refine (carrying every box, trust 0.5, doubled the false
#   positives on ADL-Rundle-6; at 0.9 they rise 14 % while the misses fall 8 % over the ten);
# - box_weight 1: a trusted box replaces the prediction (0.7 without carrying);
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
    max_lost: 0
