"""Issue 12: every careless or hostile input found there, reproduced; each is a one-line exit 2
(MifkitError) or accepted for a documented reason (docs/reliability.md)."""

from __future__ import annotations

import errno
import importlib.metadata as md
import os
import shutil
import stat
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mifkit.io.atomic as atomic
import mifkit.io.paths as paths
import mifkit.plugins as plugins
from helpers import MINI_SEQ, ROOT
from mifkit.errors import MifkitError
from mifkit.io.mot import (MAX_SEQ_LENGTH, check_image_size, check_sequence_names, read_detections,
                           read_seqinfo, write_results)
from mifkit.io.paths import check_output_dir, safe_output_path
from mifkit.plugins import build_registry, hookimpl

KALMAN = ROOT / "pipelines" / "kalman.yaml"
SEQINFO = ("[Sequence]\nname={name}\nimDir=img1\nframeRate=30\nseqLength={length}\nimWidth={w}\n"
           "imHeight={h}\nimExt=.jpg\n")
DET_ROWS = "".join(f"{f},-1,{100 + 3 * f},200,50,120,0.9\n" for f in range(1, 11))


def make_seq(root: Path, folder: str, *, name: str | None = None, length="10", w="640", h="480",
             det: str = DET_ROWS) -> Path:
    seq = root / folder
    (seq / "det").mkdir(parents=True)
    (seq / "seqinfo.ini").write_text(SEQINFO.format(name=name or folder, length=length, w=w, h=h))
    (seq / "det" / "det.txt").write_text(det)
    return seq


def one_line_error(err: str) -> None:
    assert err.startswith("mifkit: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err


# ----------------------------------------------------------------------------- 1. names and --out


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/absolute", "det/det", "..", ".hidden", "a\\b", "x" * 300])
def test_unsafe_sequence_name_is_refused_before_writing(cli, tmp_path, name):
    seq = make_seq(tmp_path / "data", "seq", name=name)
    out = seq  # the worst case of the issue: --out is the sequence folder itself
    before = sorted(p for p in tmp_path.rglob("*"))
    code, _, err = cli("run", KALMAN, "--data", seq, "--out", out, "--quiet")
    assert code == 2
    one_line_error(err)
    assert "seqinfo.ini" in err and "name" in err
    assert sorted(p for p in tmp_path.rglob("*")) == before
    assert (seq / "det" / "det.txt").read_text() == DET_ROWS


NAMES = st.one_of(
    st.text(max_size=40),
    st.text(alphabet="./\\\x00ab", max_size=12),
    st.sampled_from(["..", ".", "/", "/etc/passwd", "C:\\x", "a/../../b", "..\\..", "\x00", "a\x00b", " x",
                     "x" * 201, "é" * 101, "MOT17-05-FRCNN", "ok.name"]),
    st.builds(lambda parts: "/".join(parts), st.lists(st.sampled_from(["..", ".", "a", ""]), max_size=6)),
)


@settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=NAMES)
def test_safe_output_path_never_leaves_out_dir(tmp_path_factory, name):
    """Property: whatever the name, the path is refused or lies directly inside out_dir."""
    out = tmp_path_factory.mktemp("out")
    try:
        target = safe_output_path(out, name, ".txt")
    except MifkitError:
        return
    assert os.path.dirname(os.path.realpath(target)) == os.path.realpath(out)
    assert target.name == name + ".txt" and len(name.encode()) <= paths.MAX_NAME_BYTES


@settings(max_examples=100, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=NAMES)
def test_read_seqinfo_only_returns_safe_names(tmp_path_factory, name):
    seq = tmp_path_factory.mktemp("seq")
    try:
        (seq / "seqinfo.ini").write_text(SEQINFO.format(name=name, length=5, w=64, h=48), encoding="utf-8",
                                         errors="surrogatepass")
    except (ValueError, UnicodeEncodeError):
        return
    try:
        info = read_seqinfo(seq)
    except MifkitError as err:
        assert "seqinfo.ini" in str(err)
        return
    assert paths.name_problem(info.name) is None
    assert os.path.dirname(os.path.realpath(safe_output_path(seq, info.name, ".txt"))) == os.path.realpath(seq)


def test_out_is_a_file_or_under_a_file(cli, tmp_path):
    afile = tmp_path / "file.txt"
    afile.write_text("keep me\n")
    for out in (afile, afile / "sub"):
        code, _, err = cli("run", KALMAN, "--data", MINI_SEQ, "--out", out, "--quiet")
        assert code == 2 and "--out" in err and "file" in err
        one_line_error(err)
    assert afile.read_text() == "keep me\n"


def test_read_only_out_is_found_before_tracking(cli, tmp_path, monkeypatch):
    """Root ignores permission bits, so a read-only file system is simulated at os.access/statvfs."""
    import mifkit.runner

    real_statvfs = os.statvfs

    class ReadOnly:
        def __init__(self, real):
            self.f_flag = real.f_flag | os.ST_RDONLY

    monkeypatch.setattr(paths.os, "access", lambda p, mode: False)
    monkeypatch.setattr(paths.os, "statvfs", lambda p: ReadOnly(real_statvfs(p)))
    monkeypatch.setattr(mifkit.runner, "run", lambda *a, **k: pytest.fail("tracking started"))
    code, _, err = cli("run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path / "out", "--quiet")
    assert code == 2 and "read-only file system" in err
    one_line_error(err)


def test_full_disk_is_a_clean_error_and_leaves_no_part_file(tmp_path, monkeypatch):
    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", no_space)
    target = tmp_path / "out" / "seq.txt"
    with pytest.raises(MifkitError, match="seq.txt: cannot write output file: no space left on device") as info:
        write_results(target, np.array([[1, 1, 0, 0, 10, 10, 0.9]]))
    assert isinstance(info.value, OSError)  # callers that tolerate a failed cache write still can
    assert not target.exists() and list((tmp_path / "out").iterdir()) == []


def test_full_disk_in_cli_is_exit_2(cli, tmp_path, monkeypatch):
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full")))
    code, _, err = cli("run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path / "out", "--quiet")
    assert code == 2 and "no space left on device" in err
    one_line_error(err)


def test_eval_json_at_a_folder_is_refused_before_evaluating(cli, tmp_path, monkeypatch):
    import mifkit.evaluation

    monkeypatch.setattr(mifkit.evaluation, "evaluate", lambda *a, **k: pytest.fail("evaluation started"))
    code, _, err = cli("eval", tmp_path, "--gt", MINI_SEQ, "--json", tmp_path)
    assert code == 2 and "--json" in err and "is a folder" in err
    one_line_error(err)


def test_check_output_dir_accepts_a_new_nested_folder(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # checking creates nothing


# ----------------------------------------------------------------------------- 2. bounds


def test_seq_length_bound_and_fraction(tmp_path):
    for length, message in ((str(MAX_SEQ_LENGTH + 1), "larger than the limit"), ("1e9", "larger than the limit"),
                            ("1e20", "larger than the limit"), ("600.7", "expected a whole number")):
        seq = make_seq(tmp_path, f"s{abs(hash(length))}", length=length)
        with pytest.raises(MifkitError, match=message) as info:
            read_seqinfo(seq)
        assert "seqinfo.ini: seqLength" in str(info.value)
    assert read_seqinfo(make_seq(tmp_path, "ok", length="600.0")).length == 600  # a whole number as float


def test_image_side_bound(tmp_path):
    with pytest.raises(MifkitError, match="imWidth: 100000 is larger than the limit 16384"):
        read_seqinfo(make_seq(tmp_path, "wide", w="100000"))


@pytest.mark.parametrize("override,message", [
    ("appearance.params.history=1000000", "appearance.params.history: expected a value <= 256"),
    ("lifecycle.params.max_age=1000000000", "lifecycle.params.max_age: expected a value <= 1000"),
])
def test_history_and_max_age_bounds(cli, override, message):
    code, _, err = cli("show", ROOT / "pipelines" / "mift.yaml", "--set", override)
    assert code == 2 and message in err
    one_line_error(err)


# ----------------------------------------------------------------------------- 3. image size


def test_first_image_size_must_match_seqinfo(tmp_path):
    cv2 = pytest.importorskip("cv2")
    seq = make_seq(tmp_path, "img", w="640", h="480")
    (seq / "img1").mkdir()
    cv2.imwrite(str(seq / "img1" / "000001.jpg"), np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(MifkitError, match=r"000001.jpg: image is 64x48, but seqinfo.ini says imWidth=640 "
                                          r"imHeight=480"):
        check_image_size(read_seqinfo(seq))
    cv2.imwrite(str(seq / "img1" / "000001.jpg"), np.zeros((480, 640, 3), np.uint8))
    check_image_size(read_seqinfo(seq))  # matching size: no error
    (seq / "img1" / "000001.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(MifkitError, match="cannot read image"):
        check_image_size(read_seqinfo(seq))


# ----------------------------------------------------------------------------- 4. naming


def test_duplicate_names_across_folders_name_both(tmp_path):
    a = make_seq(tmp_path, "A", name="same")
    b = make_seq(tmp_path, "B", name="same")
    with pytest.raises(MifkitError, match="'same' is used by two folders") as info:
        check_sequence_names([a, b])
    assert str(a) in str(info.value) and str(b) in str(info.value)
    assert [s.name for s in check_sequence_names([a, make_seq(tmp_path, "C")])] == ["same", "C"]


def test_eval_finds_results_by_seqinfo_name(tmp_path):
    """run names result files by `name=`; eval looks for that name first, then the folder name."""
    pytest.importorskip("trackeval")
    from mifkit.evaluation import evaluate

    gt_seq = tmp_path / "gt" / "folder-name"
    shutil.copytree(MINI_SEQ, gt_seq)
    info = (gt_seq / "seqinfo.ini").read_text().replace("name=MOT17-09-FRCNN-mini", "name=info-name")
    (gt_seq / "seqinfo.ini").write_text(info)
    results = tmp_path / "results"
    results.mkdir()
    gt_rows = np.loadtxt(gt_seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
    rows = gt_rows[gt_rows[:, 6] == 1][:, :6]
    (results / "info-name.txt").write_text("".join(f"{int(r[0])},{int(r[1])},{r[2]},{r[3]},{r[4]},{r[5]},1,-1,-1,-1\n"
                                                   for r in rows))
    figures = evaluate(results, gt_seq)
    assert figures["folder-name"]["MOTA"] > 99.0


# ----------------------------------------------------------------------------- 6. umask


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(tmp_path, umask, mode):
    from mifkit.camera.files import write_camera_motion
    from mifkit.evaluation import write_json

    old = os.umask(umask)
    try:
        existing = tmp_path / "r.txt"
        existing.write_text("old")
        os.chmod(existing, 0o600 if mode != 0o600 else 0o644)  # an existing mode is not kept
        write_results(existing, np.zeros((0, 7)))
        write_json({"x": {"HOTA": 1.0}}, tmp_path / "e.json")
        write_camera_motion(tmp_path / "GMC-x.txt", np.tile(np.eye(2, 3), (2, 1, 1)))
        for name in ("r.txt", "e.json", "GMC-x.txt"):
            assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode, name
    finally:
        os.umask(old)


def test_current_umask_is_read_without_changing_it():
    old = os.umask(0o027)
    try:
        assert atomic.current_umask() == 0o027
        assert os.umask(0o027) == 0o027
    finally:
        os.umask(old)


# ----------------------------------------------------------------------------- 7. values run would not eval


@pytest.mark.parametrize("row,message", [
    ("1,-1,100,200,50,120,1e308", "score beyond"),
    ("1,-1,1e308,200,50,120,0.9", "box coordinate beyond"),
    ("1,-1,100,200,50,1e308,0.9", "box coordinate beyond"),
    ("1e300,-1,100,200,50,120,0.9", "frame number beyond"),
])
def test_huge_values_in_det_are_refused_at_read(tmp_path, row, message):
    path = tmp_path / "det.txt"
    path.write_text(DET_ROWS + row + "\n")
    with pytest.raises(MifkitError, match=message) as info:
        read_detections(path)
    assert f"det.txt:{DET_ROWS.count(chr(10)) + 1}" in str(info.value)


# ----------------------------------------------------------------------------- 8. more tracebacks


def test_latin1_seqinfo(tmp_path):
    seq = make_seq(tmp_path, "s")
    (seq / "seqinfo.ini").write_bytes(SEQINFO.format(name="caf\xe9", length=10, w=64, h=48).encode("latin-1"))
    with pytest.raises(MifkitError, match=r"seqinfo.ini:2: seqinfo.ini is not UTF-8 text"):
        read_seqinfo(seq)


def test_bom_seqinfo_and_det_are_accepted(tmp_path):
    """Windows editors write a UTF-8 BOM; eval accepts one, so run does too."""
    seq = make_seq(tmp_path, "s")
    (seq / "seqinfo.ini").write_bytes(b"\xef\xbb\xbf" + (seq / "seqinfo.ini").read_bytes())
    (seq / "det" / "det.txt").write_bytes(b"\xef\xbb\xbf" + DET_ROWS.encode())
    assert read_seqinfo(seq).name == "s"
    table = read_detections(seq / "det" / "det.txt")
    assert len(table) == 10 and table.frames[0] == 1


def test_dev_zero_as_det_txt(tmp_path):
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero")
    seq = make_seq(tmp_path, "s")
    (seq / "det" / "det.txt").unlink()
    (seq / "det" / "det.txt").symlink_to("/dev/zero")
    with pytest.raises(MifkitError, match="det.txt: detection file det/det.txt is a device, not a file"):
        read_detections(seq / "det" / "det.txt")


def test_oversized_text_file_is_refused_without_reading_it_all(tmp_path, monkeypatch):
    import mifkit.errors

    path = tmp_path / "det.txt"
    path.write_text(DET_ROWS * 10)
    with pytest.raises(MifkitError, match="larger than 100 bytes"):
        mifkit.errors.read_text_file(path, "detection file", max_bytes=100)


def test_fifo_is_read_with_the_bound(tmp_path):
    import threading

    import mifkit.errors

    fifo = tmp_path / "det.txt"
    os.mkfifo(fifo)

    def feed():
        with open(fifo, "wb") as handle:
            try:
                handle.write(b"1" * 5000)
            except BrokenPipeError:
                pass

    thread = threading.Thread(target=feed)
    thread.start()
    with pytest.raises(MifkitError, match="larger than 1000 bytes"):
        mifkit.errors.read_text_file(fifo, "detection file", max_bytes=1000)
    thread.join(timeout=10)


@pytest.mark.parametrize("text,message", [
    ("name: a\x07b\nmotion: {use: kalman}\n", "p.yaml:1: invalid YAML: control character '\\x07'"),
    ("x: " + "[" * 10000 + "]" * 10000 + "\n", "p.yaml:1: YAML nested deeper than 64 levels"),
    ("? !!python/object/apply:os.system [ls]\n: 1\n", "p.yaml:1: invalid YAML key: could not determine a constructor"),
    ("name: !!python/name:os.system x\n", "p.yaml:1: invalid YAML value: could not determine a constructor"),
    ("extends: " + "a" * 5000 + ".yaml\n", "p.yaml:1: extends: expected a path of at most 1024 bytes"),
    ("extends: " + "a" * 300 + ".yaml\n", "p.yaml:1: extends: base pipeline"),
    ("extends: /etc/passwd\n", "p.yaml:1: extends: expected a .yaml or .yml pipeline file, got '/etc/passwd'"),
    ("extends: sub.yaml\n", "p.yaml:1: extends: base pipeline 'sub.yaml' not found"),
    ("name: 2001-13-45\n", "p.yaml:1: invalid YAML value: month must be in 1..12"),
    ("a: &a [x,x,x,x,x,x,x,x,x,x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{','.join(['*' + chr(97 + i)] * 10)}]\n" for i in range(9)),
     "YAML expands to more than 100000 nodes"),
])
def test_hostile_pipeline_yaml(cli, tmp_path, text, message):
    (tmp_path / "sub.yaml").mkdir()  # a folder named like a pipeline: unreadable as one
    path = tmp_path / "p.yaml"
    path.write_text(text)
    code, _, err = cli("show", path)
    assert code == 2 and message in err, err
    one_line_error(err)
    assert "root:" not in err  # never echoes a foreign file


def test_hostile_set_values(cli):
    for value, message in (("[" * 5000, "nested deeper"), ("!!python/object:os.system x", "not valid YAML"),
                           ("&a [1,1,1,1,1,1,1,1,1,1]", None)):
        code, _, err = cli("show", KALMAN, "--set", f"motion.params.alpha={value}")
        assert code == 2
        one_line_error(err)
        if message:
            assert message in err


def test_huge_track_id_in_eval_is_refused_with_file_and_line(tmp_path):
    from mifkit.evaluation import evaluate

    results = tmp_path / "results"
    results.mkdir()
    (results / "MOT17-09-FRCNN-mini.txt").write_text("1,1,10,10,5,5,1,-1,-1,-1\n2,1e300,10,10,5,5,1,-1,-1,-1\n")
    with pytest.raises(MifkitError, match=r"MOT17-09-FRCNN-mini.txt:2: track id must be a non-negative integer "
                                          r"of at most 10000000"):
        evaluate(results, MINI_SEQ)


def _plugin(register):
    module = types.ModuleType("hostile_plugin")
    module.register_stages = hookimpl(register)
    return module


@pytest.mark.parametrize("returned", [42, "stages", {"a": 1}])
def test_register_stages_returning_a_non_list(returned):
    with pytest.raises(MifkitError, match=f"register_stages\\(\\) returned {type(returned).__name__}; expected a list"):
        build_registry([_plugin(lambda: returned)], use_entry_points=False)


def test_plugin_calling_sys_exit_in_register():
    with pytest.raises(MifkitError, match=r"register_stages\(\) failed: SystemExit: 3"):
        build_registry([_plugin(lambda: sys.exit(3))], use_entry_points=False)


def test_plugin_calling_sys_exit_at_import(monkeypatch, cli):
    monkeypatch.delenv("MIFKIT_PLUGINS", raising=False)
    ep = md.EntryPoint(name="exits", value="hostile_exit_module", group="mifkit")
    monkeypatch.setattr(plugins, "_entry_points", lambda: [ep])

    class Finder:
        @staticmethod
        def find_spec(name, path=None, target=None):
            if name != "hostile_exit_module":
                return None
            from importlib.machinery import ModuleSpec

            class Loader:
                def create_module(self, spec):
                    return None

                def exec_module(self, module):
                    sys.exit(3)

            return ModuleSpec(name, Loader())

    monkeypatch.setattr(sys, "meta_path", [Finder, *sys.meta_path])
    code, _, err = cli("stages")
    assert code == 2 and "plugin 'exits'" in err and "SystemExit: 3" in err
    one_line_error(err)


# ----------------------------------------------------------------------------- 9. silent acceptance


@pytest.mark.parametrize("jobs", ["0", "-3", "two"])
def test_jobs_below_one_is_refused(cli, tmp_path, jobs):
    for command in (["run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path / "o", "--quiet"],
                    ["eval", tmp_path, "--gt", MINI_SEQ]):
        code, _, err = cli(*command, "--jobs", jobs)
        assert code == 2 and "--jobs" in err and "expected a whole number >= 1" in err
        one_line_error(err)


def test_allow_list_matching_nothing_names_it(cli, monkeypatch):
    monkeypatch.setenv("MIFKIT_PLUGINS", "no-such-plugin")
    code, _, err = cli("show", KALMAN)
    assert code == 2 and "MIFKIT_PLUGINS='no-such-plugin' matches no installed plugin" in err
    assert "builtin_motion" in err
    one_line_error(err)


# ----------------------------------------------------------------------------- 10. leftovers


def test_stale_part_files_of_the_target_are_removed(tmp_path):
    target = tmp_path / "seq.txt"
    stale = tmp_path / ".seq.txt.ab12_x9z.part"
    other_target = tmp_path / ".other.txt.ab12_x9z.part"
    not_ours = tmp_path / ".seq.txt.notours.part.bak"
    for p in (stale, other_target, not_ours):
        p.write_text("half")
    write_results(target, np.zeros((0, 7)))
    assert not stale.exists() and other_target.exists() and not_ours.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([".other.txt.ab12_x9z.part",
                                                                  ".seq.txt.notours.part.bak", "seq.txt"])


def test_a_killed_write_leaves_a_part_file_that_the_next_write_removes(tmp_path):
    """A real kill -9 in the middle of a write, then a second write of the same target."""
    import signal
    import subprocess

    target = tmp_path / "seq.txt"
    code = ("import os, sys\nimport mifkit.io.atomic as a\n"
            "a.os.fsync = lambda fd: os.kill(os.getpid(), 9)\n"
            f"a.atomic_write_text({str(target)!r}, 'x' * 1000)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    parts = [p.name for p in tmp_path.iterdir()]
    assert len(parts) == 1 and parts[0].startswith(".seq.txt.") and parts[0].endswith(".part")
    write_results(target, np.zeros((0, 7)))
    assert [p.name for p in tmp_path.iterdir()] == ["seq.txt"]


def test_json_errors_message_roundtrip(tmp_path):
    """write_json goes through the same writer: a folder in the way is one clean error."""
    from mifkit.evaluation import write_json

    (tmp_path / "e.json").mkdir()
    with pytest.raises(MifkitError, match="e.json: cannot write output file: a folder is in the way"):
        write_json({"a": {"HOTA": 1.0}}, tmp_path / "e.json")
