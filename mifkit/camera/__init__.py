"""Camera motion: ECC estimation between consecutive frames and the per-frame GMC file format."""

from mifkit.camera.ecc import EccCameraMotion, auto_downscale, identity_warp, is_identity, warp_boxes, warp_points
from mifkit.camera.files import (
    ablation_first_frame,
    camera_motion_filename,
    find_camera_motion,
    format_camera_motion,
    read_camera_motion,
    write_camera_motion,
)

__all__ = [
    "EccCameraMotion", "auto_downscale", "identity_warp", "is_identity", "warp_boxes", "warp_points",
    "ablation_first_frame", "camera_motion_filename", "find_camera_motion", "format_camera_motion",
    "read_camera_motion", "write_camera_motion",
]
