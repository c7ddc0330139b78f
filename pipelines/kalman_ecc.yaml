# Table 1, row "Kalman+ECC" (Eq. 2): Kalman predict, then the camera warp on state and covariance.
name: kalman_ecc
description: Fading-memory Kalman filter followed by the camera warp (Eq. 2); otherwise as mi.yaml.
extends: mi.yaml
motion:
  use: kalman_ecc
