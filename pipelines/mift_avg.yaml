# Table 2 row "ReID(avg)": the ReID model alone (plain Kalman motion, no camera warp / MI), the
# track history averaged.
name: mift_avg
extends: mift.yaml
camera: {use: none}
motion: {use: kalman}
appearance: {use: avg}
