"""Detection files for any frame source: MOT det.txt, CSV with a header, and JSON lines.

All three read into a `DetectionFile` (a `mifkit.io.mot.DetectionTable` that also remembers the
line of each row), sorted stably by frame, boxes x1, y1, x2, y2 in pixels, scores as given. Every
bad row is a MifkitError naming file:line. Schemas (docs/track-your-own-video.md):

  mot    frame, id, x, y, w, h, score[, x, y, z]        (what mifkit.io.mot.read_detections reads)
  csv    header `frame,x1,y1,x2,y2,score[,class]`, columns by name in any order, extra columns ignored
  jsonl  one object per line, either one detection  {"frame": 1, "box": [x1, y1, x2, y2], "score": 0.9}
         or one frame  {"frame": 1, "boxes": [[x1, y1, x2, y2], ...], "scores": [0.9, ...]}

A `class` column / key (`classes` for a frame object) is optional; when present only people are
kept: class 0 (COCO's person) or the string "person" (any case).
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mifkit.errors import MifkitError, read_text_file
from mifkit.io.mot import DetectionTable, read_detections

FORMATS = ("auto", "mot", "csv", "jsonl")
CSV_REQUIRED = ("frame", "x1", "y1", "x2", "y2", "score")
PERSON_CLASSES = ("0", "person")


@dataclass
class DetectionFile(DetectionTable):
    """A DetectionTable read from a file: `lines[i]` is the 1-based line row i came from."""

    lines: np.ndarray  # (R,) int64
    path: Path
    format: str

    def select(self, mask: np.ndarray) -> "DetectionFile":
        return DetectionFile(self.frames[mask], self.boxes[mask], self.scores[mask], self.lines[mask], self.path,
                             self.format)

    def frame_slices(self) -> tuple[np.ndarray, np.ndarray]:
        """(frame numbers, start offsets + end): rows of frame f are `starts[k]:starts[k + 1]`."""
        frames, starts = np.unique(self.frames, return_index=True)
        return frames, np.append(starts, len(self.frames))


def read_detection_file(path: str | Path, *, format: str = "auto") -> DetectionFile:
    """Read `path` in `format` (auto: by extension, else by the first non-empty line)."""
    path = Path(path)
    if format not in FORMATS:
        raise MifkitError(f"unknown detection format {format!r}; expected one of {', '.join(FORMATS)}", key="format")
    text = read_text_file(path, "detection file", encoding="utf-8-sig")  # a BOM is accepted, as the MOT reader does
    if not text.strip():
        raise MifkitError("no detections: the file is empty", file=path, line=1)
    chosen = detect_format(path, text) if format == "auto" else format
    if chosen == "mot":
        table = _read_mot(path, text)
    elif chosen == "csv":
        table = _read_csv(path, text)
    else:
        table = _read_jsonl(path, text)
    return table


def detect_format(path: Path, text: str) -> str:
    """`.csv` -> csv, `.jsonl`/`.ndjson`/`.json` -> jsonl; otherwise the first non-empty line decides:
    an object is jsonl, a number first is MOT, anything else is a CSV header."""
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix in (".jsonl", ".ndjson", ".json"):
        return "jsonl"
    first = next(line.strip() for line in text.splitlines() if line.strip())
    if first.startswith("{"):
        return "jsonl"
    head = re.split(r"[,\t]", first, maxsplit=1)[0].strip()
    return "mot" if _is_number(head) else "csv"


def _read_mot(path: Path, text: str) -> DetectionFile:
    table = read_detections(path)  # the strict, located MOT parser
    # Lines of the rows in file order, then permuted like read_detections' stable sort by frame.
    numbered = [(i, line) for i, line in enumerate(text.splitlines(), start=1) if line.strip()]
    lines = np.fromiter((i for i, _ in numbered), dtype=np.int64, count=len(numbered))
    frames = np.array([float(re.split(r"[,\t]", line.strip(), maxsplit=1)[0]) for _, line in numbered])
    order = np.argsort(frames, kind="stable")
    return DetectionFile(table.frames, table.boxes, table.scores, lines[order], path, "mot")


def _read_csv(path: Path, text: str) -> DetectionFile:
    rows = csv.reader(text.splitlines())
    header: list[str] | None = None
    header_line = 0
    frames: list[str] = []
    boxes: list[list[str]] = []
    scores: list[str] = []
    lines: list[int] = []
    classes: list[str] = []
    class_col: int | None = None
    for cells in rows:
        if not cells or all(not c.strip() for c in cells):
            continue
        lineno = rows.line_num
        if header is None:
            header = [c.strip().lower() for c in cells]
            header_line = lineno
            if _is_number(header[0]):
                raise MifkitError(f"expected a header line {','.join(CSV_REQUIRED)}[,class], got a row of numbers "
                                  "(MOT det.txt rows? use format mot)", file=path, line=lineno)
            missing = [name for name in CSV_REQUIRED if name not in header]
            if missing:
                raise MifkitError(f"header lacks the column(s) {', '.join(missing)}; expected "
                                  f"{','.join(CSV_REQUIRED)}[,class] in any order", file=path, line=lineno)
            dup = sorted({h for h in header if header.count(h) > 1 and h in CSV_REQUIRED + ("class",)})
            if dup:
                raise MifkitError(f"column(s) {', '.join(dup)} appear more than once in the header", file=path,
                                  line=lineno)
            col = {name: header.index(name) for name in CSV_REQUIRED}
            class_col = header.index("class") if "class" in header else None
            continue
        if len(cells) != len(header):
            raise MifkitError(f"expected {len(header)} columns like the header (line {header_line}), got "
                              f"{len(cells)}", file=path, line=lineno)
        frames.append(cells[col["frame"]])
        boxes.append([cells[col["x1"]], cells[col["y1"]], cells[col["x2"]], cells[col["y2"]]])
        scores.append(cells[col["score"]])
        if class_col is not None:
            classes.append(cells[class_col])
        lines.append(lineno)
    if header is None:  # found by tests/test_fuzz_parsers.py: a file of empty cells (",")
        raise MifkitError(f"no header line: expected {','.join(CSV_REQUIRED)}[,class]", file=path, line=1)
    line_arr = np.asarray(lines, dtype=np.int64)
    frame_arr = _numbers(frames, line_arr, path, "frame")
    box_arr = _numbers(boxes, line_arr, path, "box coordinate").reshape(-1, 4)
    score_arr = _numbers(scores, line_arr, path, "score")
    keep = None
    if class_col is not None:
        keep = np.array([_is_person(c, path, int(n)) for c, n in zip(classes, lines)], dtype=bool)
    return _finish(frame_arr, box_arr, score_arr, line_arr, keep, path, "csv")


def _numbers(cells: list, lines: np.ndarray, path: Path, what: str) -> np.ndarray:
    """Strings to float64 in one numpy call; on failure the first bad cell's line is found."""
    try:
        return np.asarray(cells, dtype=str).astype(np.float64) if cells else np.zeros((0,), dtype=np.float64)
    except ValueError:
        for cell, line in zip(cells, lines.tolist()):
            for value in (cell if isinstance(cell, list) else [cell]):
                if not _is_number(value):
                    raise MifkitError(f"expected a number for the {what}, got {value!r}", file=path,
                                      line=line) from None
        raise


def _is_person(value: object, path: Path, line: int) -> bool:
    if isinstance(value, bool):
        raise MifkitError(f"expected a class (0 or 'person'), got {value!r}", file=path, line=line)
    if isinstance(value, (int, float)):
        if not (math.isfinite(value) and value == int(value)):
            raise MifkitError(f"expected an integer class, got {value!r}", file=path, line=line)
        return int(value) == 0
    if not isinstance(value, str):
        raise MifkitError(f"expected a class (0 or 'person'), got {value!r}", file=path, line=line)
    text = value.strip().lower()
    if not text:
        raise MifkitError("the class is empty (expected 0 or 'person', or no class column)", file=path, line=line)
    if _is_number(text):
        return _is_person(float(text), path, line)
    return text == "person"


def _read_jsonl(path: Path, text: str) -> DetectionFile:
    frames: list[float] = []
    boxes: list[list[float]] = []
    scores: list[float] = []
    lines: list[int] = []
    keep: list[bool] = []
    any_class = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as err:
            hint = " (a JSON array or pretty-printed JSON? expected one object per line)" if lineno == 1 else ""
            raise MifkitError(f"not valid JSON: {err.msg} at column {err.colno}{hint}", file=path,
                              line=lineno) from None
        except RecursionError:  # found by tests/test_fuzz_parsers.py: "[[[[..." thousands deep
            raise MifkitError("not valid JSON: nested too deeply", file=path, line=lineno) from None
        if not isinstance(obj, dict):
            raise MifkitError(f"expected a JSON object per line, got {type(obj).__name__}", file=path, line=lineno)
        frame = _json_frame(obj, path, lineno)
        if "box" in obj and "boxes" in obj:
            raise MifkitError("an object has either 'box' (one detection) or 'boxes' (one frame), not both",
                              file=path, line=lineno)
        if "box" in obj:
            box_list = [obj["box"]]
            score_list = [_json_key(obj, "score", path, lineno)]
            class_list = [obj["class"]] if "class" in obj else None
        elif "boxes" in obj:
            box_list = obj["boxes"]
            score_list = _json_key(obj, "scores", path, lineno)
            class_list = obj.get("classes")
            if not isinstance(box_list, list) or not isinstance(score_list, list):
                raise MifkitError("'boxes' and 'scores' must be lists", file=path, line=lineno)
            if len(score_list) != len(box_list):
                raise MifkitError(f"{len(box_list)} boxes but {len(score_list)} scores", file=path, line=lineno)
            if class_list is not None and (not isinstance(class_list, list) or len(class_list) != len(box_list)):
                raise MifkitError("'classes' must be a list with one class per box", file=path, line=lineno)
        else:
            raise MifkitError("expected a 'box' and a 'score' (one detection) or 'boxes' and 'scores' (one frame)",
                              file=path, line=lineno)
        for k, (box, score) in enumerate(zip(box_list, score_list)):
            if not (isinstance(box, list) and len(box) == 4 and all(_json_number(v) for v in box)):
                raise MifkitError(f"expected a box of 4 numbers [x1, y1, x2, y2], got {json.dumps(box)}", file=path,
                                  line=lineno)
            if not _json_number(score):
                raise MifkitError(f"expected a number for the score, got {json.dumps(score)}", file=path,
                                  line=lineno)
            frames.append(frame)
            boxes.append([float(v) for v in box])
            scores.append(float(score))
            lines.append(lineno)
            if class_list is not None:
                any_class = True
                keep.append(_is_person(class_list[k], path, lineno))
            else:
                keep.append(True)
    line_arr = np.asarray(lines, dtype=np.int64)
    return _finish(np.asarray(frames, dtype=np.float64), np.asarray(boxes, dtype=np.float64).reshape(-1, 4),
                   np.asarray(scores, dtype=np.float64), line_arr, np.asarray(keep, bool) if any_class else None,
                   path, "jsonl")


def _json_frame(obj: dict, path: Path, line: int) -> float:
    value = _json_key(obj, "frame", path, line)
    if not _json_number(value):
        raise MifkitError(f"expected an integer frame number, got {json.dumps(value)}", file=path, line=line)
    return float(value)


def _json_key(obj: dict, key: str, path: Path, line: int):
    if key not in obj:
        raise MifkitError(f"missing key '{key}'", file=path, line=line)
    return obj[key]


def _json_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finish(frames: np.ndarray, boxes: np.ndarray, scores: np.ndarray, lines: np.ndarray, keep: np.ndarray | None,
            path: Path, fmt: str) -> DetectionFile:
    """Validate every row (vectorised; the first bad row is reported), keep people, sort by frame."""
    for bad, message in (
        (~np.isfinite(frames), "the frame number is NaN or infinite"),
        (frames != np.round(frames), "the frame number is not an integer"),
        (frames < 1, "frame numbers start at 1"),
        (~np.isfinite(boxes).all(axis=1), "a box coordinate is NaN or infinite"),
        (~np.isfinite(scores), "the score is NaN or infinite"),
        (boxes[:, 2] < boxes[:, 0], "x2 < x1: boxes are x1, y1, x2, y2 (right edge before left edge)"),
        (boxes[:, 3] < boxes[:, 1], "y2 < y1: boxes are x1, y1, x2, y2 (bottom edge above top edge)"),
    ):
        with np.errstate(invalid="ignore"):
            hit = np.asarray(bad, dtype=bool)
        if hit.any():
            i = int(np.argmax(hit))
            detail = f" (frame {frames[i]:g})" if "frame" in message and np.isfinite(frames[i]) else ""
            raise MifkitError(message + detail, file=path, line=int(lines[i]))
    if keep is not None:
        frames, boxes, scores, lines = frames[keep], boxes[keep], scores[keep], lines[keep]
    order = np.argsort(frames, kind="stable")
    return DetectionFile(frames[order].astype(np.int64), boxes[order], scores[order], lines[order], path, fmt)


def check_frames(table: DetectionTable, n_frames: int, path: str | Path) -> None:
    """MifkitError when the detections name frames beyond a source's `n_frames` (its known length).

    The error names the first offending row in file order (its line, when the table knows lines),
    that row's frame and the source's frame count."""
    if len(table) == 0 or n_frames <= 0:
        return
    beyond = np.flatnonzero(table.frames > n_frames)
    if len(beyond) == 0:
        return
    lines = getattr(table, "lines", None)
    first = beyond[int(np.argmin(lines[beyond]))] if lines is not None else beyond[0]
    line = int(lines[first]) if lines is not None else None
    raise MifkitError(f"detection for frame {int(table.frames[first])}, but the source has only {n_frames} frames "
                      f"(last detection frame {int(table.frames.max())})", file=path, line=line)


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
