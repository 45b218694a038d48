"""Cut assets/clips/135_02_clip.c3d from CMU trial 135_02 (see ACKNOWLEDGEMENT.md).

Usage: python3 make_clip.py SOURCE.c3d OUT.c3d [FRAMES]   (needs `pip install c3d`, 0.6)
Keeps the first FRAMES (default 600) frames of every point, labels unchanged (with their subject
prefix), 120 Hz, millimetres, float storage; no analog channels (the source has none).
"""
import sys
import warnings

import c3d
import numpy as np

warnings.simplefilter("ignore")
source, out = sys.argv[1], sys.argv[2]
count = int(sys.argv[3]) if len(sys.argv) > 3 else 600

with open(source, "rb") as handle:
    reader = c3d.Reader(handle)
    labels = [label.strip() for label in reader.point_labels]
    rate = reader.point_rate
    units = reader.get("POINT:UNITS").string_value.strip()
    frames = []
    for index, points, _analog in reader.read_frames(copy=True):
        frames.append(points)
        if len(frames) == count:
            break

writer = c3d.Writer(point_rate=rate, point_scale=-1.0, point_units=units.ljust(4))
writer.set_point_labels(labels)
writer.add_frames([(points.astype(np.float32), np.zeros((0, 0), dtype=np.float32)) for points in frames])
with open(out, "wb") as handle:
    writer.write(handle)
