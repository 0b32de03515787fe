#!/usr/bin/env python3
"""onnxruntime reference outputs for the Rust converter's accuracy checks.

Writes, into OUT_DIR, ``inputs/input_<i>.npy`` (1,3,H,W) float32 inputs drawn from the calibration
distribution of ``export.py`` (``synthetic_images``: smooth random RGB in [0,1], ImageNet-
normalised), unless ``--inputs`` names existing .npy files, and ``reference_outputs.npy``
(N, 11): columns t (3), q (4, x,y,z,w), s (4), onnxruntime CPU, 1 thread. Also
``calib.npy`` (M,3,H,W) with ``--calib-count M`` (a disjoint draw of the same distribution).

Example::

    /work/venv/bin/python host-tools/python/ort_reference.py /tmp/cn/resnet18.onnx \
        --out /tmp/cn/ref_resnet18 --count 4 --calib-count 16

The Rust side (``coordinet_convert::commands::compare_reference`` / the ``bigmodels`` example)
reads these files; no Python is needed to run the Rust tests.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import onnx
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from export import run_ort, synthetic_images  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--count", type=int, default=4, help="test inputs to generate")
    ap.add_argument("--calib-count", type=int, default=0, help="calibration inputs to generate")
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--inputs", type=Path, nargs="*", help="use these (1,3,H,W) .npy inputs instead")
    a = ap.parse_args()

    m = onnx.load(str(a.model), load_external_data=False)
    dims = [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]
    h, w = dims[2], dims[3]
    a.out.mkdir(parents=True, exist_ok=True)
    gen = torch.Generator().manual_seed(a.seed)
    if a.inputs:
        x = np.concatenate([np.load(p).astype(np.float32) for p in a.inputs], axis=0)
    else:
        x = synthetic_images(a.count, (h, w), gen).numpy().astype(np.float32)
    (a.out / "inputs").mkdir(exist_ok=True)
    for i in range(len(x)):
        np.save(a.out / "inputs" / f"input_{i}.npy", x[i : i + 1])
    t, q, s = run_ort(a.model, x)
    ref = np.concatenate([t, q, s], axis=1).astype(np.float32)
    np.save(a.out / "reference_outputs.npy", ref)
    if a.calib_count > 0:
        c = synthetic_images(a.calib_count, (h, w), gen).numpy().astype(np.float32)
        np.save(a.out / "calib.npy", c)
    print(f"{a.model}: {len(x)} inputs {h}x{w} -> {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
