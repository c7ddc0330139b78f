# The full MIFT tracker (paper Sec. 3): motion integration (MI Kalman + camera warp), the 3D
# integral-image blocking, ReID features fused adaptively per candidate pair (Eq. 10-11) and the
# combined cost d = w d_m + (1 - w) d_a, w = miss_rate ** time_gap (Eq. 13).
#   mifkit run pipelines/mift.yaml --data examples/data/TUD-Campus --out runs/demo
# ReID: the pretrained OSNet x0.25 shipped in the package. The paper's own model (reid: mifnet,
# checkpoint mifkit/weights/mifnet_market.pt) is the variant mift_mifnet.yaml: 3x faster, but its
# current checkpoint tracks worse on TUD (docs/results.md, Table 2), so OSNet stays the default here.
# Camera motion: sparse optical flow + RANSAC (`flow`), not the paper's ECC: walking people drag ECC's
# estimate on static cameras, and ECC from images cost up to 5 HOTA there held out, while `flow` is
# never below no camera motion held out and better on every moving clip (docs/results.md, "Camera motion
# from sparse flow"; docs/paper.md). `camera: {use: ecc}` gives the paper's reading.
name: mift
description: MIFT - MI motion + camera warp (sparse flow), integral blocking, adaptive appearance fusion, combined motion/appearance cost.
extends: mi.yaml
camera:
  use: flow
blocking:
  use: integral
  params: {margin: 1.0}
reid:
  use: osnet
  # the model runs on OpenVINO (the stage's default backend; ort_threads null = one share of a batch
  # per core); torch only loads and exports it, with one thread: on a 2-core machine
  # shared with other work torch's default (all cores) oversubscribes and ran 20x slower in our
  # measurements (docs/appearance.md; docs/results.md, "ReID cheap by design")
  params: {num_threads: 1}
appearance:
  use: fusion
association:
  use: mift
  params:
    miss_rate: 0.9
    appearance_gate: 0.25
lifecycle:
  params:
    # mi.yaml fills gaps of up to 40 frames by interpolation; with appearance a track is re-found
    # after long gaps far from where it was lost, and on TUD the straight-line fill is mostly false
    # positives, so MIFT leaves gaps open (see docs/appearance.md)
    interpolate_max_gap: 0
