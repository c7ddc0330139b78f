# Table 2 reference row: ReID+MI with the pretrained OSNet x0.25 (MSMT17) as the ReID model.
name: mift_osnet
extends: mift.yaml
reid: {use: osnet}
