"""Camera motion files: the per-frame GMC format that `mifkit run` reads and caches warps in.

The ECC estimator itself is a stage (`mifkit_plugins.camera`); the file format is core because the
runner and the CLI read and write it whatever camera stage produced the warps."""

from mifkit.camera.files import (
    ablation_first_frame,
    camera_motion_filename,
    find_camera_motion,
    format_camera_motion,
    read_camera_motion,
    write_camera_motion,
)

__all__ = [
    "ablation_first_frame", "camera_motion_filename", "find_camera_motion", "format_camera_motion",
    "read_camera_motion", "write_camera_motion",
]
