#!/usr/bin/env bash
# Screenshot of the rerun viewer for the README (docs/images/rerun_viewer.png), headless.
# Needs what a display-less Linux box lacks, from Debian's packages: xvfb, xdotool and
# mesa-vulkan-drivers (the viewer's GL path needs R32Float render targets that Mesa's GL
# lacks; Vulkan's lavapipe has them). Not part of the build or the tests.
#   viz/rerun_screenshot.sh results/full.rrd docs/images/rerun_viewer.png
set -euo pipefail
rrd=${1:-results/full.rrd}
out=${2:-docs/images/rerun_viewer.png}
export XDG_CONFIG_HOME=$(mktemp -d)  # a private rerun config: analytics off, user config untouched
.venv/bin/rerun analytics disable >/dev/null
Xvfb :97 -screen 0 2000x1000x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $xvfb' EXIT
sleep 2
DISPLAY=:97 xdotool mousemove 1999 999  # keep the pointer off the views (no hover tooltip)
DISPLAY=:97 WGPU_BACKEND=vulkan .venv/bin/rerun "$rrd" --renderer vulkan --window-size 2000x1000 \
    --screenshot-to /tmp/rerun_full.png
# Keep the left 80 %: the viewer's start-up notifications cover the top right corner.
.venv/bin/python - "$out" <<'PY'
import sys
from PIL import Image
im = Image.open("/tmp/rerun_full.png")
im = im.crop((0, 0, int(im.width * 0.8), im.height))
im.resize((im.width // 2, im.height // 2), Image.LANCZOS).save(sys.argv[1])
PY
echo "$out"
