#!/usr/bin/env bash
# Regenerate docs/skelcap-gui.png: skelcap on a take under Xvfb (wgpu on lavapipe).
# Usage: bash docs/screenshot.sh [TAKE_DIR]   (no TAKE_DIR: the bundled demo)
# Needs: xvfb xauth imagemagick xdotool mesa-vulkan-drivers libvulkan1, and a debug build.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${CARGO_TARGET_DIR:-target}/debug/skelcap
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}
export XDG_RUNTIME_DIR=$(mktemp -d); chmod 700 "$XDG_RUNTIME_DIR"
ARGS=(); [ $# -ge 1 ] && ARGS=(open "$1")
xvfb-run -a -s "-screen 0 1600x1000x24" bash -c "
  \"$BIN\" ${ARGS[*]:-} & P=\$!
  sleep 40   # load, first-frame reconstruction and the tracking run
  xdotool mousemove 570 420
  for i in 1 2 3 4 5 6 7; do xdotool click 4; sleep 0.3; done   # zoom towards the performer
  sleep 2
  import -window root docs/skelcap-gui.png
  kill \$P"
echo "wrote docs/skelcap-gui.png"
