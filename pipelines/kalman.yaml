# A first complete tracker: Kalman motion (Eq. 2 without camera warp), IoU association, birth/death.
name: kalman
description: SORT-like baseline - fading-memory Kalman filter, IoU assignment, min hits / max age.
detections:
  min_score_per_detector: {DPM: 0.0, FRCNN: 0.5, SDP: 0.5}
motion:
  use: kalman
association:
  use: iou
  params: {min_iou: 0.3}
lifecycle:
  use: default
  params: {min_hits: 3, max_age: 30, min_length: 5}
