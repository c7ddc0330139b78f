# Table 2 row "ReID(fusion)": as mift_avg.yaml, the adaptive fusion of the history (Eq. 8-9).
name: mift_fusion
extends: mift.yaml
camera: {use: none}
motion: {use: kalman}
appearance: {use: fusion}
