"""Built-in camera-motion stages: `none` (identity) and `ecc` (Enhanced Correlation Coefficient, Sec. 3.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mifkit.params import param
from mifkit.plugins import hookimpl
from mifkit.stages import CameraStage, Detections, Frame


class NoCameraMotion(CameraStage):
    """No camera motion: identity warp (static cameras, or motion stages that ignore the camera)."""

    name = "none"
    active = False

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        return np.eye(2, 3)


@dataclass(frozen=True)
class EccParams:
    downscale: float | None = param(None, "work on the grayscale image shrunk by this factor; null = automatic "
                                          "(width brought to <= 480 px: 2 for 640x480, 4 for 1080p)", ge=1.0)
    warp_mode: Literal["translation", "euclidean", "affine"] = param(
        "euclidean", "ECC motion model: translation, euclidean (rotation + translation) or affine")
    max_iter: int = param(100, "ECC termination: maximum iterations", ge=1)
    eps: float = param(1e-5, "ECC termination: minimum correlation increment", gt=0.0)
    gauss_filt_size: int = param(5, "Gaussian blur applied by ECC to both images (odd); the estimator class "
                                    "defaults to 3 (see docs/motion.md, camera motion from images)", ge=1)
    mask_detections: bool = param(False, "leave this frame's (and the previous frame's) detections out of the "
                                         "alignment, so walking people do not drag the estimate (more accurate "
                                         "camera motion; for tracking, see docs/motion.md)")
    min_correlation: float = param(0.7, "a final correlation below this counts as a non-convergence "
                                        "(identity returned); 0 disables the check", ge=0.0, le=1.0)


class EccCamera(CameraStage):
    """Frame-to-frame camera warp by ECC maximisation (cv2.findTransformECC); identity on failure."""

    name = "ecc"
    Params = EccParams
    needs_images = True

    def __init__(self, params: EccParams, sequence) -> None:
        super().__init__(params, sequence)
        from mifkit.camera.ecc import EccCameraMotion

        if params.gauss_filt_size % 2 == 0:
            from mifkit.errors import MifkitError

            raise MifkitError(f"expected an odd number, got {params.gauss_filt_size}",
                              key="camera.params.gauss_filt_size")
        self.ecc = EccCameraMotion(downscale=params.downscale, warp_mode=params.warp_mode,
                                   max_iter=params.max_iter, eps=params.eps,
                                   gauss_filt_size=params.gauss_filt_size, mask_boxes=params.mask_detections,
                                   min_correlation=params.min_correlation)

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        return self.ecc.estimate(frame.image(), detections.boxes)

    def stats(self) -> dict[str, float | int]:
        return {"ecc_calls": self.ecc.calls, "ecc_nonconvergences": self.ecc.failures}


@hookimpl
def register_stages():
    return [NoCameraMotion, EccCamera]
