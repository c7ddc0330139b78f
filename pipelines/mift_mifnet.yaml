# Table 2 row "ReID+MI" with the paper's occlusion-aware ReID model (checkpoint mifkit/weights/mifnet_market.pt).
name: mift_mifnet
extends: mift.yaml
reid: {use: mifnet, params: {num_threads: 1}}
