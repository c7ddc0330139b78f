"""Per-frame camera-motion files (``GMC-<base>.txt``), the format of the shared MOTChallenge GMC data.

One line per frame, tab-separated with a trailing tab::

    idx<TAB>a00<TAB>a01<TAB>a02<TAB>a10<TAB>a11<TAB>a12<TAB>

Line ``i`` (0-based, ``idx == i``) holds the 2x3 warp ``A`` into the i-th frame the file covers; it maps a
pixel of the previous frame to the current one, ``x_cur = A[:, :2] @ x_prev + A[:, 2]``, in full-resolution
pixels. The first line is the identity (there is no previous frame).

A normal file starts at MOT frame 1, so line ``i`` is frame ``i + 1``. The ``gmc/MOT17_ablation`` files cover
only the second half of a train sequence: their line ``j`` is frame ``floor(N/2) + 2 + j`` (N = seqLength);
read them with ``first_frame=ablation_first_frame(N)``.

A file the runner computed (a cache) has a *source* file beside it, ``GMC-<base>.source.json``, naming
the camera stage and parameters that produced it, so a run with other camera settings recomputes
instead of reading stale warps. A file without one (the shared GMC data, a user's own estimates) is an
input, used as given.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np

from mifkit.errors import MifkitError, read_text_file
from mifkit.io.atomic import atomic_write_text
from mifkit.io.paths import check_name

_DETECTOR_SUFFIX = re.compile(r"-(DPM|FRCNN|SDP)$")
_N_COLUMNS = 7  # idx + six matrix entries


def camera_motion_filename(sequence_name: str) -> str:
    """``MOT17-05-FRCNN`` -> ``GMC-MOT17-05.txt``: the camera moves the same whatever the detector."""
    name = check_name(str(sequence_name).strip(), key="name")  # the one rule for names that become files
    return f"GMC-{_DETECTOR_SUFFIX.sub('', name)}.txt"


def ablation_first_frame(seq_length: int) -> int:
    """First MOT frame covered by a ``gmc/MOT17_ablation`` file of a sequence with `seq_length` frames."""
    if seq_length < 1:
        raise ValueError(f"seq_length must be >= 1, got {seq_length}")
    return seq_length // 2 + 2


def find_camera_motion(directory: str | os.PathLike, sequence_name: str) -> Path | None:
    """The camera-motion file of `sequence_name` in `directory`, or None when there is none.

    Looks for the suffix-free name first (``GMC-MOT17-05.txt``), then for the full sequence name
    (``GMC-MOT17-05-FRCNN.txt``), so caches written either way are found.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return None
    candidates = [camera_motion_filename(sequence_name), f"GMC-{str(sequence_name).strip()}.txt"]
    for name in dict.fromkeys(candidates):
        path = directory / name
        if path.is_file():
            return path
    return None


def _parse_float(text: str, path: Path, lineno: int, column: int) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MifkitError(f"column {column}: {text!r} is not a number", file=path, line=lineno) from None
    if not math.isfinite(value):
        raise MifkitError(f"column {column}: {text!r} is not finite", file=path, line=lineno)
    return value


def read_camera_motion(path: str | os.PathLike, n_frames: int | None = None,
                       first_frame: int = 1) -> np.ndarray:
    """Read a camera-motion file into a (F, 2, 3) float64 array; row ``f - first_frame`` is the warp into frame f.

    With the default ``first_frame=1``, row ``f - 1`` is the warp into MOT frame f. `first_frame` only says
    which MOT frame the file's first line belongs to (use `ablation_first_frame` for the ablation files); it
    changes the frame numbers in error messages, not the parsing. With `n_frames`, the file must cover at
    least that many frames (frames ``first_frame .. first_frame + n_frames - 1``) and exactly `n_frames` rows
    are returned; every line of the file is validated either way.

    Fields may be separated by any whitespace and the trailing tab is optional, so hand-edited files load.
    Raises MifkitError (with file and line) for a missing or unreadable file, a wrong column count, text or
    NaN/inf in a number field, an index that is not the line's 0-based position, or too few lines.
    """
    path = Path(path)
    if first_frame < 1:
        raise ValueError(f"first_frame must be >= 1, got {first_frame}")
    if n_frames is not None and n_frames < 0:
        raise ValueError(f"n_frames must be >= 0, got {n_frames}")
    text = read_text_file(path, "camera-motion file")

    lines = text.splitlines()
    while lines and not lines[-1].strip():  # blank lines at the end are harmless
        lines.pop()
    values = np.empty((len(lines), 6), dtype=np.float64)
    for i, line in enumerate(lines):
        lineno = i + 1
        fields = line.split()
        if len(fields) != _N_COLUMNS:
            raise MifkitError(f"expected {_N_COLUMNS} columns (idx a00 a01 a02 a10 a11 a12), found {len(fields)}",
                              file=path, line=lineno)
        try:
            idx = int(fields[0])
        except ValueError:
            raise MifkitError(f"column 1: frame index {fields[0]!r} is not an integer", file=path,
                              line=lineno) from None
        if idx != i:
            raise MifkitError(f"frame index {idx} out of order: line {lineno} must have index {i} "
                              f"(frame {first_frame + i})", file=path, line=lineno)
        for c in range(6):
            values[i, c] = _parse_float(fields[c + 1], path, lineno, c + 2)

    if n_frames is not None:
        if len(lines) < n_frames:
            covered = (f"frames {first_frame}..{first_frame + len(lines) - 1}" if lines else "no frames")
            raise MifkitError(f"camera-motion file has {len(lines)} lines ({covered}) but {n_frames} frames are "
                              f"needed (frames {first_frame}..{first_frame + n_frames - 1})", file=path)
        values = values[:n_frames]
    return values.reshape(-1, 2, 3)


def quantize_warp(warp: np.ndarray) -> np.ndarray:
    """The warp exactly as it reads back from a camera-motion file (six decimals).

    Tracking with a freshly computed warp and with the cached one must give the same bytes, so the
    runner uses computed warps at the file's precision."""
    return np.array([float(f"{v:.6f}") for v in np.asarray(warp, dtype=np.float64).ravel()]).reshape(2, 3)


def format_camera_motion(warps: np.ndarray) -> str:
    """The file text for (F, 2, 3) `warps`: six decimals and a trailing tab, like the shared GMC files."""
    warps = np.asarray(warps, dtype=np.float64)
    if warps.ndim != 3 or warps.shape[1:] != (2, 3):
        raise ValueError(f"warps must have shape (F, 2, 3), got {warps.shape}")
    if not np.isfinite(warps).all():
        bad = int(np.flatnonzero(~np.isfinite(warps).reshape(len(warps), -1).all(axis=1))[0])
        raise ValueError(f"warp {bad} has a NaN or infinite entry")
    flat = warps.reshape(len(warps), 6)
    return "".join(f"{i}\t" + "\t".join(f"{v:.6f}" for v in row) + "\t\n" for i, row in enumerate(flat))


def write_camera_motion(path: str | os.PathLike, warps: np.ndarray) -> Path:
    """Write (F, 2, 3) `warps` atomically in the shared GMC format; the same input gives the same bytes."""
    return atomic_write_text(path, format_camera_motion(warps))


def source_path(path: str | os.PathLike) -> Path:
    """``.../GMC-MOT17-05.txt`` -> ``.../GMC-MOT17-05.source.json``: where a cache records its producer."""
    return Path(path).with_suffix(".source.json")


def canonical_source(source: dict) -> dict:
    """`source` as it reads back from its JSON file (tuples become lists, paths strings), for comparison."""
    return json.loads(json.dumps(source, sort_keys=True, default=str))


def read_camera_source(path: str | os.PathLike) -> dict | None:
    """The recorded producer of the camera-motion file `path`; None when it has no source file (an input).

    A source file that cannot be read or parsed reads as an empty record, which matches no camera
    stage: the warps are then recomputed rather than trusted."""
    side = source_path(path)
    if not side.is_file():
        return None
    try:
        record = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def write_camera_source(path: str | os.PathLike, source: dict) -> Path:
    """Record (atomically) which camera stage and parameters produced the camera-motion file `path`."""
    text = json.dumps(canonical_source(source), sort_keys=True, indent=1) + "\n"
    return atomic_write_text(source_path(path), text)
