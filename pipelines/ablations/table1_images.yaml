# Table 1 on sequences with images (e.g. TUD-Campus + TUD-Stadtmitte), where the Ego row can run:
# camera motion comes from the `ecc` camera stage on the frames instead of GMC files.
#   mifkit ablate pipelines/ablations/table1_images.yaml --data DIR_OF_IMAGE_SEQUENCES --out OUT
name: table1_images
description: Ablation of the motion model on image sequences, camera motion by ECC
rows:
  - {label: Ego, pipeline: ../ego.yaml}
  - {label: ECC, pipeline: ../ecc.yaml, set: ["camera.use=ecc"]}
  - {label: Kalman, pipeline: ../kalman_mif.yaml}
  - {label: Kalman+ECC, pipeline: ../kalman_ecc.yaml, set: ["camera.use=ecc"]}
  - {label: MI, pipeline: ../mi.yaml, set: ["camera.use=ecc"]}
  # Algorithm 1's Regress_and_Classify on top of MI: the refine head (docs/paper.md); weights
  # default to the shipped head, which saw every image sequence: pass a fold's checkpoint with
  # --set refine.params.weights=... for held-out figures (docs/results.md, "Refine")
  - {label: MI+Refine, pipeline: ../mi.yaml, set: ["camera.use=ecc", "refine.use=head", "refine.params.num_threads=1"]}
