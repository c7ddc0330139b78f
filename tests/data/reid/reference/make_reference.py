"""Re-record the reference embeddings of the shipped ReID checkpoints (labelled, not ground truth).

    .venv/bin/python tests/data/reid/reference/make_reference.py

Writes `<model>_1_000001.npy`: the (512,) float32 embedding of `crops/1_000001.jpg` by each shipped
model (osnet: mifkit/weights/osnet_x0_25_msmt17.pth, mifnet: mifkit/weights/mifnet_market.pt), one
torch thread, CPU. tests/test_reid_reference.py compares by cosine similarity (> 0.999), so random or
mis-loaded weights fail. Re-record only when a checkpoint is replaced on purpose.
"""
from pathlib import Path

import cv2
import numpy as np
import torch

from mifkit.reid.extract import ReidExtractor

HERE = Path(__file__).resolve().parent
CROP = HERE.parent / "crops" / "1_000001.jpg"

torch.set_num_threads(1)
crop = cv2.imread(str(CROP))
for model in ("osnet", "mifnet"):
    features, _ = ReidExtractor(model).embed_crops([crop])
    np.save(HERE / f"{model}_1_000001.npy", features[0].astype(np.float32))
    print(model, features.shape, float(np.linalg.norm(features[0])))
