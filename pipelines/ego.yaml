# Table 1, row "Ego" (Eq. 1): boxes moved onto the epipolar lines of a fundamental matrix estimated
# from tracked corners between consecutive frames. Needs images: MOT17 train has only its first
# frames under ../shared/data/frames, so this row runs on image sequences only.
name: ego
description: Epipolar-geometry box prediction (Eq. 1) from GFTT + LK + RANSAC fundamental matrix; otherwise as mi.yaml.
extends: mi.yaml
motion:
  use: ego
