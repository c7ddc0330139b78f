# The repository's Kalman baseline with one stage swapped: `radius` blocking from this plugin
# (mifkit-example-plugin) instead of the default `none` (every track-detection pair is a candidate).
# `extends:` is resolved relative to this file, so run it from anywhere:
#   mifkit run examples/mifkit-example-plugin/pipelines/kalman_radius.yaml --data SEQ_DIR --out OUT
extends: ../../../pipelines/kalman.yaml
name: kalman_radius
description: kalman baseline with radius blocking (candidates within 1.5 box heights) from the example plugin.
blocking:
  use: radius
  params: {k: 1.5}
