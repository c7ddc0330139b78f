# The space mi.yaml's shipped thresholds and lifetimes were re-chosen in (docs/results.md,
# "Cross-validated defaults"): `mifkit tune mi --space examples/tune/mi_defaults_space.yaml
# --data ../shared/data/MOT17/train --camera-motion ../shared/data/gmc/MOTChallenge --folds 3 --trials 16`.
# Every score is on the normalised scale (docs/pipelines.md, "Score thresholds").
description: detection, association and birth thresholds, track lifetime, gap filling
params:
  detections.min_score: {low: 0.05, high: 0.3}
  association.params.high_score: {low: 0.4, high: 0.8}
  lifecycle.params.min_birth_score: {low: 0.4, high: 0.8}
  lifecycle.params.max_age: {low: 20, high: 80, step: 10}
  lifecycle.params.interpolate_max_gap: {low: 0, high: 40, step: 10}
  lifecycle.params.interpolate_min_score: {low: 0.0, high: 0.7}
