# MIFT with Algorithm 1's Regress_and_Classify step (paper Sec. 3, Tracktor's regression): after the
# motion prediction, each confirmed track's box is regressed onto the person in the new image by the
# refine head trained here (mifkit/weights/refine_head.pt, `mifkit refine train`, docs/paper.md)
# and scored as person or not. Refined boxes steer blocking and association; a track scored below
# min_person_score that no detection matches ends; detections on a refined track start no new one.
# update_unmatched is off here: Tracktor's carrying of missed tracks on their regressed boxes gave
# 2.3 MOTA less over the held-out folds with this small head, whose boxes are too loose for a
# reported row (docs/results.md, "Refine": both policies, and this one chosen on those figures).
#   mifkit run pipelines/mift_refine.yaml --data examples/data/TUD-Campus --out runs/refine
name: mift_refine
description: MIFT + refine head (Regress_and_Classify and NMS([B_t, D_t]) of Algorithm 1).
extends: mift.yaml
refine:
  use: head
  params:
    num_threads: 1
    min_person_score: 0.5   # Tracktor's sigma_active
    birth_iou: 0.5
    update_unmatched: false
    max_lost: 0
