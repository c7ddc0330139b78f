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
