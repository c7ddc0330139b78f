# A search space for pipelines/mi.yaml: `mifkit tune mi --space examples/tune/mi_space.yaml ...`
# (docs/tuning.md). Keys are dotted pipeline keys; the range's type follows the parameter's.
description: association thresholds, track lifetime and the MI fading factor
params:
  association.params.high_score: {low: 0.3, high: 0.8}
  association.params.min_iou: {low: 0.1, high: 0.5}
  lifecycle.params.max_age: {low: 10, high: 80, step: 10}
  lifecycle.params.interpolate_max_gap: {low: 0, high: 40, step: 10}
  motion.params.alpha: {low: 1.0, high: 1.6}
  association.params.second_round: {choices: [true, false]}
