# Table 2 of the paper: the appearance model. The ReID rows use the ReID features with a plain
# Kalman filter (no camera warp, no motion integration) and differ only in how a track's feature
# history is turned into one feature (avg / latest / adaptive fusion); ReID+MI is the full tracker
# (mift.yaml). Reference rows: MI alone (mift.yaml without ReID) and ReID+MI with each extractor.
#   mifkit ablate pipelines/ablations/table2.yaml --data DIR_WITH_TUD_SEQUENCES --out OUT
# (the sequences need images: ReID and ECC read them)
name: table2
description: Ablation of the appearance model (paper Table 2)
rows:
  - {label: ReID(avg), pipeline: ../mift_avg.yaml}
  - {label: ReID(latest), pipeline: ../mift_latest.yaml}
  - {label: ReID(fusion), pipeline: ../mift_fusion.yaml}
  - {label: ReID+MI, pipeline: ../mift.yaml}
  - {label: MI (motion only), pipeline: ../mift_mi.yaml}
  - {label: ReID+MI (osnet), pipeline: ../mift_osnet.yaml}
  - {label: ReID+MI (mifnet), pipeline: ../mift_mifnet.yaml}
