#!/usr/bin/env bash
# pbvs's LED detector beside OpenCV's and ViSP's, on the very same images: the shipped image log
# (saturated LEDs) and one recorded with LEDs that never saturate (peers/unsaturated.toml).
# Prints one markdown table per log (docs/led-imaging.md, "Beside OpenCV and ViSP").
#
#   peers/run.sh [WORK_DIR]      (default target/peers)
#
# Installs OpenCV and the MCAP reader from PyPI into a virtual environment under WORK_DIR. ViSP
# is a system library: on Debian or Ubuntu, `apt-get install libvisp-blob-dev`; without it the
# vpDot2 rows are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-target/peers}
mkdir -p "$work"

cargo build --release -q -p pbvs_cli
pbvs=target/release/pbvs

[ -x "$work/venv/bin/python3" ] || python3 -m venv "$work/venv"
"$work/venv/bin/pip" install -q mcap==1.6.0 numpy==2.4.6 opencv-python-headless==5.1.0.95

"$pbvs" run --config peers/unsaturated.toml --record "$work/unsaturated.mcap" > /dev/null

visp=()
header=$(find /usr/include -name vpDot2.h -path '*visp3/blob/*' 2>/dev/null | head -1 || true)
if [ -n "$header" ]; then
  include=${header%/visp3/blob/vpDot2.h}
  g++ -O2 -std=c++17 -I"$include" peers/visp_dot2.cpp -lvisp_blob -lvisp_core -o "$work/visp_dot2"
  visp=(--visp "$work/visp_dot2")
else
  echo "ViSP's vpDot2.h not found (apt-get install libvisp-blob-dev): the vpDot2 rows are skipped" >&2
fi

"$work/venv/bin/python3" peers/compare_detectors.py --pbvs "$pbvs" "${visp[@]}" \
  datasets/data/images-exp1.mcap "$work/unsaturated.mcap"
