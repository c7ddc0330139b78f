# A first complete tracker: Kalman motion (Eq. 2 without camera warp), IoU association, birth/death.
# The noise fractions are pinned to the values this baseline was measured with (the `kalman` stage's
# defaults changed since, see docs/motion.md), so the baseline stays what it was.
# Table 1's "Kalman" row is pipelines/kalman_mif.yaml.
name: kalman
description: SORT-like baseline - fading-memory Kalman filter, IoU assignment, min hits / max age.
detections:
  min_score: 0.5   # normalised scale: DPM margin 0.0, probability 0.5
motion:
  use: kalman
  params: {std_position: 0.05, std_velocity: 0.00625, std_measurement: 0.05}
association:
  use: iou
  params: {min_iou: 0.3}
lifecycle:
  use: default
  params: {min_hits: 3, max_age: 30, min_length: 5}
