# MIFT with Algorithm 1's Regress_and_Classify step (paper Sec. 3, Tracktor's regression): after the
# motion prediction, each confirmed track's box is regressed onto the person in the new image by the
# refine head trained here (mifkit/weights/refine_head.pt, `mifkit refine train`, docs/paper.md).
# The policy below is the best of 52 candidates over the ten image sequences by the score that the
# cross-validation by sequence uses, each sequence run with the head of the fold that held it out
# (the second-recipe heads, runs/refine_folds_v2; held-out figures: docs/results.md, "Refine"):
# - box_weight 0.7: a track's box moves 70 % of the way from its motion prediction to the refined
#   box (0.5 with the first heads; the new heads move boxes closer to the gt, held-out IoU
#   0.71-0.77 against the first heads' 0.67-0.76);
# - min_person_score 0, trust_score 0: the person score ends no track and every refined box is used
#   (ending tracks on the head's score cost IDF1 on the held-out folds);
# - birth_iou 0.3: an unmatched detection overlapping a refined track box by more starts no track
#   (NMS([B_t, D_t])), the main source of the MOTA gain (fewer false positives);
# - update_unmatched false: a missed track is not carried on its refined box (carrying doubled the
#   false positives on ADL-Rundle-6, 1080p).
#   mifkit run pipelines/mift_refine.yaml --data examples/data/TUD-Campus --out runs/refine
name: mift_refine
description: MIFT + refine head (Regress_and_Classify and NMS([B_t, D_t]) of Algorithm 1).
extends: mift.yaml
refine:
  use: head
  params:
    num_threads: 1
    min_person_score: 0.0   # Tracktor's sigma_active is 0.5
    trust_score: 0.0
    min_refine_iou: 0.0
    kill_frames: 1
    box_weight: 0.7
    birth_iou: 0.3
    update_unmatched: false
    max_lost: 0
