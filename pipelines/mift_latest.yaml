# Table 2 row "ReID(latest)": as mift_avg.yaml, the newest history feature.
name: mift_latest
extends: mift.yaml
camera: {use: none}
motion: {use: kalman}
appearance: {use: latest}
