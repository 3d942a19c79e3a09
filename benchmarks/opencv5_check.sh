#!/usr/bin/env bash
# Run cropline's OpenCV-dependent tests under OpenCV 5.x in a throwaway venv (the project venv pins 4.x).
#
#   bash benchmarks/opencv5_check.sh            # venv in .venv-cv5 (repo root), reused when it exists
#   CV5_VENV=/somewhere bash benchmarks/opencv5_check.sh
#
# torch is pinned to the CPU build (an unpinned torch pulls a multi-GB CUDA build); every other pin comes from
# constraints.txt minus its opencv line. The result of the last run is in docs/opencv5.md.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
VENV="${CV5_VENV:-$REPO/.venv-cv5}"
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
    grep -v '^opencv' "$REPO/constraints.txt" > "$VENV/constraints-no-opencv.txt"
    "$VENV/bin/pip" install -q 'opencv-python-headless>=5,<6' -c "$VENV/constraints-no-opencv.txt" numpy
    "$VENV/bin/pip" install -q torch==2.13.0
    "$VENV/bin/pip" install -q -e "$REPO[dev]" -c "$VENV/constraints-no-opencv.txt"
fi
"$VENV/bin/python" -c 'import cv2; print("OpenCV", cv2.__version__)'
cd "$REPO"
status=0
# One pytest per folder: tests/calib and tests/export each have a conftest imported by name.
for tests in "tests/geometry tests/detect" "tests/calib" "tests/export" "tests/models tests/misc/test_resources.py"; do
    echo "== $tests"
    # shellcheck disable=SC2086
    OMP_NUM_THREADS=1 "$VENV/bin/python" -m pytest -q $tests -p no:cacheprovider || status=1
done
exit $status
