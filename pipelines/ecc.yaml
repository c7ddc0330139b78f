# Table 1, row "ECC": camera motion only - boxes carried by the frame's warp, no pedestrian motion.
name: ecc
description: Boxes moved by the camera warp only (no velocity); otherwise as mi.yaml.
extends: mi.yaml
motion:
  use: ecc
