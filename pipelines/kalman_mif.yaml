# Table 1, row "Kalman": pedestrian motion only (Eq. 2 without the warp); otherwise as mi.yaml.
# (pipelines/kalman.yaml is the SORT-like baseline other pipelines and plugins extend.)
name: kalman_mif
description: Fading-memory constant-velocity Kalman filter, no camera motion; otherwise as mi.yaml.
extends: mi.yaml
motion:
  use: kalman
