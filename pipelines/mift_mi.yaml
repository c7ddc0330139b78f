# Table 2 reference row "MI": mift.yaml without ReID - the same motion, blocking, association
# rounds and lifecycle, w = 1 (motion only).
name: mift_mi
extends: mift.yaml
reid: {use: none}
appearance: {use: none}
