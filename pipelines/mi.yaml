# Table 1, row "MI": motion integration (Eq. 3-4), the paper's motion model, with the shared
# detection thresholds, association and lifecycle of every Table 1 row (the other rows extend
# this file and change only motion.use). Camera motion: pass --camera-motion DIR (GMC files) or
# set camera.use: flow (or the paper's ecc) on sequences with images; with neither, a static camera is assumed (identity
# warps, Ic = 0) and `mifkit run` says so in one line.
# The thresholds and lifetimes below were checked by cross-validation over MOT17 train (3 folds by
# video, `mifkit tune`, examples/tune/mi_defaults_space.yaml) and on held-out image sequences; the
# tuned values did not do better held out, so these stay (docs/results.md, "Cross-validated defaults").
name: mi
description: MIFT motion integration - Kalman with F_c = [[I, (dt+Ic) I], [0, I]], camera warp, Mahalanobis-gated rounds.
detections:
  # Every threshold is on the normalised score scale (docs/pipelines.md, "Score thresholds"):
  # probabilities as given, DPM margins through the dpm anchors (raw -0.5 / 0.3 are 0.1 / 0.6),
  # any other detector through the running rank of its scores. The low threshold keeps detections
  # for the second (low-score) association round.
  score_scale: auto
  min_score: 0.1
motion:
  use: mi
blocking:
  use: iou
  params: {margin: 0.0}   # only overlapping pairs: every round needs IoU >= 0.3, so nothing is lost
association:
  use: mif
  params:
    high_score: 0.6
    min_iou: 0.3
    low_min_iou: 0.5
lifecycle:
  use: default
  params:
    min_hits: 3
    max_age: 60          # frames a lost track is kept (matched again by IoU of its prediction)
    min_length: 5
    min_birth_score: 0.6
    interpolate_max_gap: 40   # post-processing, not in the paper: see docs/motion.md
    # gaps are filled only between rows owned by a detection (normalised score >= 0: never from a
    # predicted box); 0.3 cost 0.27 HOTA on MOT17 train and 0.21 on the held-out image sequences
    interpolate_min_score: 0.0
