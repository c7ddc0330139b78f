# The first complete tracker (formerly pipelines/kalman.yaml): SORT-like, fading-memory Kalman filter
# without camera motion, one IoU assignment, birth/death. Kept as the speed and accuracy baseline.
name: sort
description: SORT-like baseline - fading-memory Kalman filter, IoU assignment, min hits / max age.
detections:
  min_score_per_detector: {DPM: 0.0, FRCNN: 0.5, SDP: 0.5}
motion:
  use: kalman
  params: {std_position: 0.05, std_velocity: 0.00625, std_measurement: 0.05}
association:
  use: iou
  params: {min_iou: 0.3}
lifecycle:
  use: default
  params: {min_hits: 3, max_age: 30, min_length: 5}
