#!/usr/bin/env bash
# Creates .venv and installs mifkit with everything it needs, from the package registry only.
#
# Two known traps are handled here:
#  - torch: an unpinned `torch` pulls a multi-GB CUDA build; the CPU build 2.13.0 is pinned first,
#    so the `torch>=2.1` requirement of mifkit is already satisfied and pip fetches nothing more.
#  - trackeval (official metrics) depends on opencv-python, which fights opencv-python-headless over
#    the `cv2` module. It is installed with --no-deps; the libraries it really imports (numpy, scipy,
#    matplotlib, pycocotools) come with mifkit itself. The script ends by checking that `import cv2`
#    works and that opencv-python is absent.
#  - supervision (the optional sv.Detections adapter, `mifkit[supervision]`) required opencv-python up
#    to 0.29; from 0.30 it does not (video goes through av), so `supervision>=0.30` is installed with
#    its own dependencies, and the opencv-python check below still guards the cv2 module.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
pip=(.venv/bin/python -m pip --disable-pip-version-check -q)
"${pip[@]}" install --upgrade pip setuptools wheel
"${pip[@]}" install "torch==2.13.0"
"${pip[@]}" install --no-build-isolation -e ".[test]"
"${pip[@]}" install --no-deps "trackeval==1.3.0"
# The HTML report's browser test (tests/test_report.py) opens it in Debian's headless chromium.
# Installed only as root where apt-get exists (CI runs .ci/run as root); elsewhere the test skips.
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  (DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core \
    >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >/dev/null 2>&1; }) \
    || echo "setup: chromium could not be installed; the report's browser test will skip" >&2
fi
"${pip[@]}" install "supervision>=0.30"
# mifkit[tune]: Optuna and Ray, for `mifkit tune` and `--executor ray` (tests/test_tune.py); about 30 s.
"${pip[@]}" install "optuna>=4.0" "ray>=2.30"
if .venv/bin/python -m pip show opencv-python >/dev/null 2>&1; then
  "${pip[@]}" uninstall -y opencv-python
  "${pip[@]}" install --force-reinstall --no-deps opencv-python-headless
fi
.venv/bin/python - <<'PY'
import cv2, trackeval, torch, lap, filterpy, pluggy, yaml  # noqa: F401
import mifkit_plugins, supervision, optuna, ray  # noqa: F401
print(f"mifkit environment ready: cv2 {cv2.__version__} (headless), torch {torch.__version__}")
PY
