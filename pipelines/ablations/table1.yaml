# Table 1 of the paper: the motion models, each row differing from mi.yaml in motion.use only.
#   mifkit ablate pipelines/ablations/table1.yaml --data ../shared/data/MOT17/train \
#       --camera-motion ../shared/data/gmc/MOTChallenge --jobs 2 --out OUT
name: table1
description: Ablation of the motion model (paper Table 1)
rows:
  - {label: Ego, pipeline: ../ego.yaml}
  - {label: ECC, pipeline: ../ecc.yaml}
  - {label: Kalman, pipeline: ../kalman_mif.yaml}
  - {label: Kalman+ECC, pipeline: ../kalman_ecc.yaml}
  - {label: MI, pipeline: ../mi.yaml}
