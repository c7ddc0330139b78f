"""`mifkit report`: the HTML page opened in a real headless browser (Debian's chromium).

The browser check injects a small script at the top of a copy of the page: it records console
errors and failed loads, and after `load` writes every image's decoded width and those errors into
the DOM, which `--dump-dom` returns. The screenshot must not be blank, and the tables must hold
the same numbers as `mifkit eval --json`."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from helpers import ROOT, SHARED_DATA, needs_shared

TUD = ROOT / "examples" / "data" / "TUD-Campus"
TUD_RESULT = ROOT / "tests" / "data" / "eval" / "results" / "TUD-Campus.txt"
CHECK_SCRIPT = """<script>
window.__errors = [];
(function () {
  const original = console.error;
  console.error = function () { window.__errors.push("console.error: " + [...arguments].join(" "));
                                 original.apply(console, arguments); };
  window.addEventListener("error", function (e) {
    window.__errors.push("error: " + (e.message || (e.target && (e.target.src || e.target.href)) || "?"));
  }, true);
  window.addEventListener("load", function () {
    const out = document.createElement("pre");
    out.id = "mifkit-check";
    out.textContent = JSON.stringify({images: [...document.images].map(i => [i.complete, i.naturalWidth]),
                                      errors: window.__errors});
    document.body.appendChild(out);
  });
})();
</script>"""


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("CI") == "true":  # CI must run the browser check, not skip it
        pytest.fail("chromium is not installed on CI: scripts/setup.sh should have installed Debian's chromium")
    pytest.skip("chromium is not installed (scripts/setup.sh installs Debian's chromium when run as root)")


def _browse(page: Path, tmp: Path) -> tuple[dict, np.ndarray, str]:
    """(the check's JSON, the screenshot, chromium's stderr) for `page`."""
    browser = _chromium()
    html = page.read_text(encoding="utf-8")
    checked = tmp / "checked.html"
    checked.write_text(html.replace("<head>", "<head>" + CHECK_SCRIPT, 1), encoding="utf-8")
    common = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
              "--disable-extensions", "--enable-logging=stderr", "--v=0", f"--user-data-dir={tmp / 'profile'}"]
    shot = tmp / "shot.png"
    # one launch does both: the DOM after the check script ran, and a screenshot of the page
    dom = subprocess.run([*common, "--virtual-time-budget=10000", "--window-size=1280,2000",
                          f"--screenshot={shot}", "--dump-dom", checked.as_uri()],
                         capture_output=True, text=True, timeout=120)
    match = re.search(r'<pre id="mifkit-check">(.*?)</pre>', dom.stdout, re.S)
    assert match, dom.stderr[-2000:]
    check = json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    image = cv2.imread(str(shot))
    assert image is not None, dom.stderr[-2000:]
    return check, image, dom.stderr


class _Tables(HTMLParser):
    """{run: {sequence: {key: cell text}}} from the report's metrics tables."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict = {}
        self.run = self.seq = self.key = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and "metrics" in (a.get("class") or ""):
            self.run = a["data-run"]
            self.tables[self.run] = {}
        elif tag == "tr" and self.run and "data-seq" in a:
            self.seq = a["data-seq"]
            self.tables[self.run][self.seq] = {}
        elif tag == "td" and self.seq and "data-key" in a:
            self.key = a["data-key"]

    def handle_endtag(self, tag):
        if tag == "table":
            self.run = self.seq = None
        if tag == "td":
            self.key = None

    def handle_data(self, data):
        if self.key:
            self.tables[self.run][self.seq][self.key] = data.strip()


def _assert_tables_match_eval(cli, page: Path, runs: dict[str, Path], gt: Path, tmp: Path) -> None:
    from mifkit.evaluation import INT_KEYS, TABLE_COLUMNS

    parser = _Tables()
    parser.feed(page.read_text(encoding="utf-8"))
    assert set(parser.tables) == set(runs)
    for name, folder in runs.items():
        out = tmp / f"{name}.json"
        code, _, err = cli("eval", folder, "--gt", gt, "--json", out)
        assert code == 0, err
        figures = json.loads(out.read_text())
        assert set(parser.tables[name]) == set(figures)
        for seq, values in figures.items():
            for key in TABLE_COLUMNS:
                expected = str(int(values[key])) if key in INT_KEYS else f"{values[key]:.2f}"
                assert parser.tables[name][seq][key] == expected, (name, seq, key)


def _assert_page_ok(check: dict, image: np.ndarray, stderr: str, min_images: int) -> None:
    assert len(check["images"]) >= min_images
    assert all(complete and width > 0 for complete, width in check["images"]), check["images"]
    assert check["errors"] == []
    assert "CONSOLE" not in stderr, [l for l in stderr.splitlines() if "CONSOLE" in l]
    assert image.shape[0] > 500 and float(image.std()) > 20  # not blank
    assert (image < 128).mean() > 0.01  # there is ink on the page


def _no_network_references(page: Path) -> None:
    html = page.read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", html, re.I)
    assert "url(" not in html and "@import" not in html


@pytest.fixture(scope="module")
def tud_runs(tmp_path_factory):
    """Two runs on TUD-Campus: the kalman pipeline (with a run record) and a fixture result."""
    from mifkit.cli import main

    tmp = tmp_path_factory.mktemp("runs")
    assert main(["run", "pipelines/kalman.yaml", "--data", str(TUD), "--out", str(tmp / "kalman"), "--quiet"]) == 0
    (tmp / "synthetic").mkdir()
    shutil.copy(TUD_RESULT, tmp / "synthetic" / "TUD-Campus.txt")
    return {"kalman": tmp / "kalman", "synthetic": tmp / "synthetic"}


def test_report_of_two_runs_passes_the_browser_check(cli, tmp_path, tud_runs):
    page = tmp_path / "report.html"
    code, out, err = cli("report", tud_runs["kalman"], tud_runs["synthetic"], "--gt", TUD, "--out", page)
    assert code == 0, err
    _no_network_references(page)
    html = page.read_text(encoding="utf-8")
    assert "Identity switches" in html and "image/jpeg" in html  # TUD has frames: switch crops
    assert "resolved from pipelines/kalman.yaml" in html
    _assert_tables_match_eval(cli, page, tud_runs, TUD, tmp_path)
    check, image, stderr = _browse(page, tmp_path)
    _assert_page_ok(check, image, stderr, min_images=3)


def test_the_browser_check_sees_a_broken_image_and_a_console_error(tmp_path):
    """The check itself can fail: a page with a broken image and a console error is caught."""
    page = tmp_path / "broken.html"
    page.write_text('<!DOCTYPE html><html><head></head><body><p>x</p><img src="data:image/png;base64,AAAA">'
                    '<script>console.error("boom")</script></body></html>', encoding="utf-8")
    check, image, stderr = _browse(page, tmp_path)
    assert check["images"] == [[True, 0]]
    assert any("boom" in e for e in check["errors"])
    with pytest.raises(AssertionError):
        _assert_page_ok(check, image, stderr, min_images=1)


def test_report_is_deterministic_and_rejects_no_runs(cli, tmp_path, tud_runs):
    a, b = tmp_path / "a.html", tmp_path / "b.html"
    for page in (a, b):
        assert cli("report", tud_runs["synthetic"], "--gt", TUD, "--out", page)[0] == 0
    assert a.read_bytes() == b.read_bytes()
    code, _, err = cli("report", "--gt", TUD, "--out", tmp_path / "none.html")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "at least one run" in err
    assert not (tmp_path / "none.html").exists()
    code, _, err = cli("report", tmp_path / "missing", "--gt", TUD, "--out", tmp_path / "none.html")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "missing" in err
    assert not (tmp_path / "none.html").exists()


@pytest.mark.heavy
def test_mot17_report_of_mi_and_kalman_passes_the_browser_check(cli, tmp_path):
    """The must-show report: mi and kalman on three MOT17 train sequences with the GMC files."""
    train = needs_shared(SHARED_DATA / "MOT17" / "train")
    gmc = needs_shared(SHARED_DATA / "gmc" / "MOTChallenge")
    data = tmp_path / "data"
    data.mkdir()
    for seq in ("MOT17-02-FRCNN", "MOT17-05-FRCNN", "MOT17-09-FRCNN"):
        (data / seq).symlink_to(train / seq)
    runs = {}
    for name in ("mi", "kalman"):
        code, _, err = cli("run", f"pipelines/{name}.yaml", "--data", data, "--camera-motion", gmc,
                           "--out", tmp_path / name, "--quiet")
        assert code == 0, err
        runs[name] = tmp_path / name
    page = tmp_path / "report.html"
    code, _, err = cli("report", runs["mi"], runs["kalman"], "--gt", data, "--out", page)
    assert code == 0, err
    _no_network_references(page)
    _assert_tables_match_eval(cli, page, runs, data, tmp_path)
    check, image, stderr = _browse(page, tmp_path)
    _assert_page_ok(check, image, stderr, min_images=2)


def test_ablate_report_has_the_table_as_bars_and_passes_the_browser_check(tmp_path, capsys):
    from mifkit.cli import main
    from test_ablate import DATA as MOTION_SEQS, GMC, write_setup

    ab = write_setup(tmp_path)
    ab.write_text("name: tiny\nrows:\n  - {label: Kalman, pipeline: base.yaml}\n"
                  "  - {label: Kalman+ECC, pipeline: kecc.yaml}\n  - {label: MI no camera, pipeline: mi_nocam.yaml}\n")
    out = tmp_path / "o"
    assert main(["ablate", str(ab), "--data", str(MOTION_SEQS), "--camera-motion", str(GMC), "--out", str(out),
                 "--quiet", "--report"]) == 0
    page = out / "tiny.html"
    html = page.read_text(encoding="utf-8")
    assert 'alt="ablation bars"' in html and '<table class="ablation">' in html
    assert html.count('<table class="metrics"') == 3  # one per row (all three ran: camera motion from files)
    _no_network_references(page)
    check, image, stderr = _browse(page, tmp_path)
    _assert_page_ok(check, image, stderr, min_images=3)
