# Table 1, row "Kalman": pedestrian motion only (Eq. 2 without the warp); otherwise as mi.yaml.
# The earlier SORT-like baseline that had this name is pipelines/sort.yaml.
name: kalman
description: Fading-memory constant-velocity Kalman filter, no camera motion; otherwise as mi.yaml.
extends: mi.yaml
motion:
  use: kalman
