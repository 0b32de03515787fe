#!/usr/bin/env python3
"""Write a small FAKE rendered set in the docs/synth.md format (frames.npy, frames/ PNGs are
skipped, poses.tum, dataset.txt, frames.csv, render.json), for smoke-testing train.py before
real `coordinet synth render` output exists.

The frames are noise plus a weak pose-dependent pattern (a vertical bar whose column follows
the x position, a colour tint that follows y), so a short training can lower the loss. The
camera moves on a circle of radius ``--radius`` m in the NED ground plane at z = -1.4 m, looking
along the direction of motion (optical frame: x right, y down, z forward).

    /work/venv/bin/python host-tools/python/make_fake_synth.py /tmp/fake/train --n 64 --seed 1
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np


def cam_quaternion(yaw: float) -> np.ndarray:
    """q (x,y,z,w) of R_world_cam for a level vehicle with heading ``yaw`` (NED, about +z)."""
    c, s = math.cos(yaw), math.sin(yaw)
    r_world_body = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)
    # columns x_cam = body y, y_cam = body z, z_cam = body x
    r_body_cam = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=np.float64)
    m = r_world_body @ r_body_cam
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    if w > 1e-6:
        q = np.array([(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w), w])
    else:  # not reached for these poses; keep it simple
        q = np.array([1.0, 0.0, 0.0, 0.0])
    return q / np.linalg.norm(q)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--hw", type=int, nargs=2, default=(64, 112), metavar=("H", "W"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--radius", type=float, default=40.0)
    ap.add_argument("--phase", type=float, default=0.0, help="start angle on the circle (rad)")
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    h, w = args.hw
    n = args.n
    args.out.mkdir(parents=True, exist_ok=True)
    frames = np.empty((n, h, w, 3), dtype=np.uint8)
    poses = []
    occl = rng.random(n) * 0.6
    for i in range(n):
        a = args.phase + 2 * math.pi * i / n + rng.normal(0, 0.01)
        x, y, z = args.radius * math.cos(a), args.radius * math.sin(a), -1.4
        yaw = a + math.pi / 2
        q = cam_quaternion(yaw)
        poses.append((0.1 * i, x, y, z, *q))
        img = rng.random((h, w, 3)) * 0.5 + 0.25
        col = int((x / args.radius * 0.45 + 0.5) * (w - 8))
        img[:, col : col + 8, :] = 1.0
        img[..., 0] += 0.2 * y / args.radius
        img[: int(h * occl[i])] *= 0.5
        frames[i] = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
    np.save(args.out / "frames.npy", frames)
    with open(args.out / "poses.tum", "w") as f:
        for p in poses:
            f.write(" ".join(f"{v:.9f}" for v in p) + "\n")
    with open(args.out / "dataset.txt", "w") as f:
        f.write("FAKE data set (make_fake_synth.py)\nImageFile, Camera Position [X Y Z W P Q R]\n\n")
        for i, p in enumerate(poses):
            f.write(f"frames/{i:06d}.png {p[1]} {p[2]} {p[3]} {p[7]} {p[4]} {p[5]} {p[6]}\n")
    with open(args.out / "frames.csv", "w") as f:
        f.write("index,t,file,occluded_fraction,occluded\n")
        for i, p in enumerate(poses):
            f.write(f"{i},{p[0]:.6f},frames/{i:06d}.png,{occl[i]:.4f},{int(occl[i] > 0.5)}\n")
    (args.out / "render.json").write_text(json.dumps({"fake": True, "seed": args.seed, "size": [h, w]}) + "\n")
    print(f"wrote {n} fake frames {h}x{w} to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
