#!/usr/bin/env bash
# Regenerate docs/gui-review.png: the review of the bundled demo's capture under Xvfb (wgpu on
# lavapipe): Next review, then "Accept all recommended…" to show its plan.
# Usage: bash docs/screenshot-review.sh
# Needs: xvfb xauth imagemagick xdotool mesa-vulkan-drivers libvulkan1, and a debug build. The
# clicks are at the buttons' places in the default 1500x1000 window.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${CARGO_TARGET_DIR:-target}/debug/skelcap
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}
export XDG_RUNTIME_DIR=$(mktemp -d); chmod 700 "$XDG_RUNTIME_DIR"
SHOT=$(mktemp --suffix .png)
xvfb-run -a -s "-screen 0 1600x1000x24" bash -c "
  \"$BIN\" & P=\$!
  sleep 14                                        # the demo opens and its capture runs
  xdotool mousemove 1137 177 click 1; sleep 2     # Next review
  xdotool mousemove 1273 196 click 1; sleep 2     # Accept all recommended…
  import -window root $SHOT
  kill \$P"
convert "$SHOT" -crop 1500x1000+0+0 +repage docs/gui-review.png
rm -f "$SHOT"
echo "wrote docs/gui-review.png"
