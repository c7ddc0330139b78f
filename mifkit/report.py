"""`mifkit report`: one self-contained HTML page comparing runs (and `mifkit ablate --report`).

The page has no network reference at all: styles are inline, plots are matplotlib (Agg) PNGs
embedded as base64 data URIs, identity-switch crops the same. Figures come from the same
TrackEval evaluation as `mifkit eval` (`mifkit.evaluation.evaluate_raw`, flattened by the same
code), formatted like `mifkit eval`'s table, so the page and `mifkit eval --json` agree.

A run folder is what `mifkit run --out` wrote: `<sequence>.txt` files, and `mifkit-run.json`
(pipeline as `mifkit show` prints it, per-stage timing) when the run came from mifkit.
"""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mifkit.errors import MifkitError

__all__ = ["RUN_RECORD", "write_run_record", "build_report", "write_report", "RunData"]

RUN_RECORD = "mifkit-run.json"
STAGE_KINDS = ("camera", "motion", "blocking", "reid", "appearance", "association", "lifecycle")
GALLERY_PER_RUN = 6
_CSS = """
body{font-family:DejaVu Sans,Arial,sans-serif;margin:24px;color:#222;background:#fff;max-width:1300px}
h1{font-size:22px}h2{font-size:18px;border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}
h3{font-size:15px}table{border-collapse:collapse;font-size:12px;margin:8px 0}
td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}th{background:#f0f0f0}
td:first-child,th:first-child{text-align:left}tr.combined td{font-weight:bold;background:#fafafa}
pre{background:#f6f6f6;padding:8px;font-size:11px;overflow-x:auto}
.row{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}figure{margin:0}
figcaption{font-size:11px;color:#555}img{max-width:100%}.note{color:#777;font-size:12px}
"""


# --------------------------------------------------------------------------------------------
# run records


def write_run_record(out_dir: Path, pipeline_text: str, results) -> Path:
    """`OUT/mifkit-run.json`: what the report needs from a run besides its result files."""
    from mifkit.io.atomic import atomic_write_text

    frames = sum(r.frames for r in results)
    loop = sum(r.loop_seconds for r in results)
    record = {
        "pipeline": pipeline_text,
        "frames": int(frames),
        "loop_seconds": float(loop),
        "stage_ms_per_frame": {k: 1000.0 * sum(r.stage_seconds.get(k, 0.0) for r in results) / max(frames, 1)
                               for k in STAGE_KINDS},
        "sequences": sorted(r.name for r in results),
    }
    return atomic_write_text(Path(out_dir) / RUN_RECORD, json.dumps(record, indent=2, sort_keys=True) + "\n")


@dataclass
class RunData:
    name: str
    folder: Path
    metrics: dict[str, dict[str, float]]       # flattened, as `mifkit eval` gives them
    hota_curves: dict[str, np.ndarray]         # COMBINED HOTA / DetA / AssA over alpha
    record: dict | None = None
    gallery: list[tuple[str, bytes]] = field(default_factory=list)  # caption, JPEG


def _read_record(folder: Path) -> dict | None:
    path = folder / RUN_RECORD
    if not path.is_file():
        return None
    from mifkit.errors import read_text_file

    try:
        record = json.loads(read_text_file(path, "run record"))
    except json.JSONDecodeError as err:
        raise MifkitError(f"not valid JSON: {err.msg}", file=path, line=err.lineno) from None
    if not isinstance(record, dict):
        raise MifkitError("expected a JSON object", file=path)
    return record


def load_run(folder: str | Path, gt: Path, *, name: str | None = None, frames_dir: Path | None = None) -> RunData:
    """Evaluate one run folder on the gt sequences it has results for; collect its switch crops."""
    from mifkit.evaluation import COMBINED, _find_sequences, _flatten, _result_file, evaluate_raw

    folder = Path(folder)
    if not folder.is_dir():
        raise MifkitError("run folder not found (expected a folder of <sequence>.txt result files)", file=folder)
    available = _find_sequences(gt)
    sequences = sorted(s.name for s in available if _result_file(folder, s) is not None)
    if not sequences:
        raise MifkitError(f"no result file for any ground-truth sequence of {gt} (expected e.g. "
                          f"{available[0].name}.txt)", file=folder)
    raw = evaluate_raw(folder, gt, sequences=sequences)
    metrics = {seq: _flatten(res) for seq, res in raw.items()}
    curves = {k: 100.0 * np.asarray(raw[COMBINED]["HOTA"][k], dtype=np.float64) for k in ("HOTA", "DetA", "AssA")}
    run = RunData(name or folder.name, folder, metrics, curves, _read_record(folder))
    run.gallery = _switch_gallery(folder, gt, sequences, frames_dir or gt)
    return run


# --------------------------------------------------------------------------------------------
# identity-switch crops


def _switch_gallery(folder: Path, gt: Path, sequences: list[str], frames_dir: Path) -> list[tuple[str, bytes]]:
    """Before/after crops of the first identity switches, for sequences whose frames exist."""
    import cv2

    from mifkit.events import clear_events
    from mifkit.render import SWITCH_COLOUR, id_colours

    with_images = [s for s in sequences if _frame_path(frames_dir, s, 1) is not None]
    if not with_images:
        return []
    events = clear_events(folder, gt, sequences=with_images)
    crops: list[tuple[str, bytes]] = []
    for seq in with_images:
        for sw in events[seq].switches:
            if len(crops) >= GALLERY_PER_RUN:
                return crops
            frame, gt_id, old, new = (int(v) for v in sw[:4])
            before_frame = int(sw[8])
            pair = []
            for f, tid, box in ((before_frame, old, sw[9:13]), (frame, new, sw[4:8])):
                path = _frame_path(frames_dir, seq, f)
                image = cv2.imread(str(path)) if path is not None else None
                if image is None:
                    break
                colour = tuple(int(c) for c in id_colours(np.array([tid]))[0])
                pair.append(_crop(image, box, colour, f"frame {f}: id {tid}"))
            if len(pair) != 2:
                continue
            height = max(p.shape[0] for p in pair)
            pair = [cv2.copyMakeBorder(p, 0, height - p.shape[0], 0, 4, cv2.BORDER_CONSTANT, value=(255, 255, 255))
                    for p in pair]
            strip = cv2.copyMakeBorder(np.hstack(pair), 3, 3, 3, 3, cv2.BORDER_CONSTANT, value=SWITCH_COLOUR)
            ok, jpeg = cv2.imencode(".jpg", strip, [cv2.IMWRITE_JPEG_QUALITY, 85])
            if ok:
                crops.append((f"{seq} frame {frame}: gt {gt_id} id {old} > {new}", jpeg.tobytes()))
    return crops


def _frame_path(frames_dir: Path, seq: str, frame: int) -> Path | None:
    """img1/<frame>.jpg of `seq` under a folder of sequences, or of `frames_dir` if it is `seq` itself."""
    folders = [frames_dir / seq] + ([frames_dir] if frames_dir.name == seq else [])
    for folder in folders:
        for ext in (".jpg", ".png"):
            path = folder / "img1" / f"{frame:06d}{ext}"
            if path.is_file():
                return path
    return None


def _crop(image: np.ndarray, box: np.ndarray, colour, caption: str) -> np.ndarray:
    """The box with a margin of half its size, 160 px high, the box drawn in the id's colour."""
    import cv2

    x1, y1, x2, y2 = (float(v) for v in box)
    mw, mh = 0.5 * (x2 - x1), 0.25 * (y2 - y1)
    h, w = image.shape[:2]
    cx1, cy1 = int(max(0, x1 - mw)), int(max(0, y1 - mh))
    cx2, cy2 = int(min(w, x2 + mw)), int(min(h, y2 + mh))
    crop = image[cy1:max(cy2, cy1 + 2), cx1:max(cx2, cx1 + 2)].copy()
    cv2.rectangle(crop, (int(x1) - cx1, int(y1) - cy1), (int(x2) - cx1, int(y2) - cy1), colour, 2)
    scale = 160.0 / crop.shape[0]
    crop = cv2.resize(crop, (max(1, round(crop.shape[1] * scale)), 160), interpolation=cv2.INTER_AREA)
    crop = cv2.copyMakeBorder(crop, 0, 18, 0, 0, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(crop, caption, (2, 172), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return crop


# --------------------------------------------------------------------------------------------
# plots


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "svg.hashsalt": "mifkit"})
    return plt


def _bars_per_sequence(runs: list[RunData]) -> bytes:
    """HOTA, DetA, AssA per sequence (and COMBINED), one bar per run."""
    from mifkit.evaluation import COMBINED

    plt = _pyplot()
    seqs = sorted({s for r in runs for s in r.metrics if s != COMBINED}) + [COMBINED]
    fig, axes = plt.subplots(1, 3, figsize=(max(9.0, 1.1 * len(seqs) * 3), 3.4), sharey=True)
    width = 0.8 / len(runs)
    x = np.arange(len(seqs))
    for ax, key in zip(axes, ("HOTA", "DetA", "AssA")):
        for i, run in enumerate(runs):
            values = [run.metrics.get(s, {}).get(key, np.nan) for s in seqs]
            ax.bar(x + (i - (len(runs) - 1) / 2) * width, values, width, label=run.name)
        ax.set_title(key)
        ax.set_xticks(x, [s.replace("-", "-\n", 1) for s in seqs], fontsize=7)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("%")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def _alpha_curve(runs: list[RunData]) -> bytes:
    """COMBINED HOTA, DetA and AssA over TrackEval's 19 localisation thresholds alpha."""
    plt = _pyplot()
    alphas = np.arange(0.05, 0.99, 0.05)
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for i, run in enumerate(runs):
        colour = f"C{i}"
        for key, style in (("HOTA", "-"), ("DetA", "--"), ("AssA", ":")):
            ax.plot(alphas, run.hota_curves[key], style, color=colour, label=f"{run.name} {key}")
    ax.set_xlabel("alpha (localisation IoU threshold)")
    ax.set_ylabel("%")
    ax.set_title("HOTA vs alpha (COMBINED)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=max(1, len(runs)))
    fig.tight_layout()
    return _png(fig)


def _ablation_bars(table: list[dict]) -> bytes:
    """The ablation's rows as grouped bars: MOTA, IDF1, HOTA (and ID switches on their own axis)."""
    plt = _pyplot()
    rows = [r for r in table if r.get("figures")]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(9.5, 3.4), gridspec_kw={"width_ratios": [3, 1.3]})
    keys = ("MOTA", "IDF1", "HOTA")
    width = 0.8 / max(len(rows), 1)
    x = np.arange(len(keys))
    for i, row in enumerate(rows):
        ax.bar(x + (i - (len(rows) - 1) / 2) * width, [row["figures"][k] for k in keys], width, label=row["label"])
        ax2.bar(i, row["figures"]["IDSW"], 0.7, color=f"C{i}")
    ax.set_xticks(x, keys)
    ax.set_ylabel("%")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7)
    ax2.set_xticks(np.arange(len(rows)), [r["label"] for r in rows], rotation=30, ha="right", fontsize=7)
    ax2.set_title("ID Sw.")
    ax2.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


# --------------------------------------------------------------------------------------------
# HTML


def _img(data: bytes, alt: str, mime: str = "image/png") -> str:
    return f'<img alt="{html.escape(alt)}" src="data:{mime};base64,{base64.b64encode(data).decode("ascii")}">'


def _cell(key: str, value) -> str:
    from mifkit.evaluation import INT_KEYS

    if value is None:
        return "-"
    return str(int(value)) if key in INT_KEYS else f"{float(value):.2f}"


def _metrics_table(run: RunData) -> str:
    from mifkit.evaluation import COMBINED, TABLE_COLUMNS

    head = "".join(f"<th>{html.escape(k)}</th>" for k in ("Sequence", *TABLE_COLUMNS))
    body = []
    for seq in [s for s in run.metrics if s != COMBINED] + [COMBINED]:
        cls = ' class="combined"' if seq == COMBINED else ""
        cells = "".join(f'<td data-key="{k}">{_cell(k, run.metrics[seq].get(k))}</td>' for k in TABLE_COLUMNS)
        body.append(f'<tr{cls} data-seq="{html.escape(seq)}"><td>{html.escape(seq)}</td>{cells}</tr>')
    return (f'<table class="metrics" data-run="{html.escape(run.name)}"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>")


def _timing_table(runs: list[RunData]) -> str:
    recorded = [r for r in runs if r.record and "stage_ms_per_frame" in r.record]
    if not recorded:
        return '<p class="note">No run has a timing record (mifkit-run.json, written by mifkit run).</p>'
    head = "<th>stage (ms/frame)</th>" + "".join(f"<th>{html.escape(r.name)}</th>" for r in recorded)
    rows = []
    records = [r.record for r in recorded if r.record]
    for kind in STAGE_KINDS:
        cells = "".join(f"<td>{float(rec['stage_ms_per_frame'].get(kind, 0.0)):.3f}</td>" for rec in records)
        rows.append(f"<tr><td>{kind}</td>{cells}</tr>")
    fps = "".join(f"<td>{rec['frames'] / rec['loop_seconds']:.0f}</td>" if rec.get("loop_seconds")
                  else "<td>-</td>" for rec in records)
    rows.append(f'<tr class="combined"><td>loop frames/s</td>{fps}</tr>')
    missing = [r.name for r in runs if r not in recorded]
    note = (f'<p class="note">No timing record for: {html.escape(", ".join(missing))}.</p>' if missing else "")
    return f'<table class="timing"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>{note}'


def _ablation_section(ablation: dict) -> str:
    from mifkit.ablate import COLUMNS, RowResult, _cells

    rows = [RowResult(r["label"], r.get("figures") or {}, r.get("note", "")) for r in ablation["rows"]]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in COLUMNS)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in _cells(r)) + "</tr>" for r in rows)
    table = f'<table class="ablation"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'
    chart = _img(_ablation_bars(ablation["rows"]), "ablation bars") if any(r.figures for r in rows) else ""
    desc = f"<p>{html.escape(ablation.get('description') or '')}</p>"
    return (f"<h2>Ablation {html.escape(ablation['name'])}</h2>{desc}"
            f'<div class="row"><div>{table}</div><figure>{chart}</figure></div>')


def build_report(runs: list[RunData], *, title: str = "mifkit report", ablation: dict | None = None) -> str:
    """The whole page as one string (deterministic: the same runs give the same bytes)."""
    if not runs:
        raise MifkitError("a report needs at least one run folder", key="RUN")
    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>",
             "<p>Runs: " + ", ".join(f"<b>{html.escape(r.name)}</b> ({html.escape(r.folder.name)})" for r in runs)
             + ". Figures are TrackEval's (HOTA, CLEAR, Identity), as <code>mifkit eval</code> prints them.</p>"]
    if ablation is not None:
        parts.append(_ablation_section(ablation))
    parts.append("<h2>Metrics</h2>")
    for run in runs:
        parts.append(f"<h3>{html.escape(run.name)}</h3>{_metrics_table(run)}")
    parts.append("<h2>HOTA, DetA, AssA per sequence</h2>")
    parts.append(f"<figure>{_img(_bars_per_sequence(runs), 'HOTA DetA AssA per sequence')}</figure>")
    parts.append("<h2>HOTA vs alpha</h2>")
    parts.append(f"<figure>{_img(_alpha_curve(runs), 'HOTA vs alpha')}<figcaption>Solid HOTA, dashed DetA, "
                 "dotted AssA; the tables average the 19 thresholds.</figcaption></figure>")
    parts.append("<h2>Per-stage timing</h2>" + _timing_table(runs))
    parts.append("<h2>Pipelines</h2>")
    for run in runs:
        text = (run.record or {}).get("pipeline")
        body = f"<pre>{html.escape(text)}</pre>" if text else '<p class="note">No pipeline record.</p>'
        parts.append(f"<h3>{html.escape(run.name)}</h3>{body}")
    parts.append("<h2>Identity switches</h2>")
    any_crops = False
    for run in runs:
        if run.gallery:
            any_crops = True
            figs = "".join(f"<figure>{_img(jpeg, cap, 'image/jpeg')}<figcaption>{html.escape(cap)}</figcaption>"
                           "</figure>" for cap, jpeg in run.gallery)
            parts.append(f'<h3>{html.escape(run.name)}</h3><div class="row">{figs}</div>')
    if not any_crops:
        parts.append('<p class="note">No crops: no identity switch in a sequence whose frames exist.</p>')
    parts.append("</body></html>\n")
    return "".join(parts)


def write_report(run_dirs: list[str | Path], gt: str | Path, out: str | Path, *, names: list[str] | None = None,
                 frames_dir: str | Path | None = None, title: str = "mifkit report",
                 ablation: dict | None = None) -> Path:
    """Evaluate every run folder, build the page and write it atomically to `out`."""
    from mifkit.io.atomic import atomic_write_text

    if not run_dirs:
        raise MifkitError("a report needs at least one run folder (mifkit report RUN... --gt DIR --out FILE)",
                          key="RUN")
    if names is not None and len(names) != len(run_dirs):
        raise MifkitError(f"got {len(names)} --name for {len(run_dirs)} runs", key="--name")
    out = Path(out)
    if out.is_dir():
        raise MifkitError("a folder is in the way (expected an .html file name)", file=out, key="--out")
    gt = Path(gt)
    if not gt.is_dir():
        raise MifkitError("ground-truth folder not found", file=gt, key="--gt")
    runs = [load_run(d, gt, name=names[i] if names else None, frames_dir=Path(frames_dir) if frames_dir else None)
            for i, d in enumerate(run_dirs)]
    text = build_report(runs, title=title, ablation=ablation)
    try:
        return atomic_write_text(out, text)
    except OSError as err:
        if isinstance(err, MifkitError):
            raise
        raise MifkitError(f"cannot write the report: {err.strerror or err}", file=out) from None


def cmd_report(args) -> int:
    out = write_report(args.runs, args.gt, args.out, names=args.name or None, frames_dir=args.data,
                       title=args.title)
    print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="one self-contained HTML page comparing runs (metrics, plots, "
                                             "timing, pipelines, identity-switch crops)")
    p.add_argument("runs", nargs="*", metavar="RUN", help="run folders (what mifkit run --out wrote)")
    p.add_argument("--gt", required=True, help="folder of sequences (or one sequence) with gt/gt.txt")
    p.add_argument("--out", required=True, help="the HTML file to write")
    p.add_argument("--data", help="where the sequences' img1/ frames are for switch crops (default: --gt)")
    p.add_argument("--name", action="append", help="a display name per run, in order (repeatable)")
    p.add_argument("--title", default="mifkit report")
    p.set_defaults(func=cmd_report)
