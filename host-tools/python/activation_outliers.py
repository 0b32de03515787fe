#!/usr/bin/env python3
"""Per-frame activation maxima of an exported CoordiNet (onnxruntime), to find the frames whose
activations explode: the reason a calibration draw can stretch every later int8 range (README,
issue F, "int8 median within +5 %", and `RangeMethod::FrameQuantile` in `calibrate.rs`).

For every ReLU and depthwise-conv output of the ONNX model, it prints the 50/90/99/100 %
quantiles of the per-frame maxima, where the maximum is more than 3 times the 90 % quantile.

    python activation_outliers.py models/sample/coordinet-sample.onnx \\
        --frames /tmp/coordinet-sample/train_c11 ... --count 70

Frames: directories written by `coordinet synth render` (``frames.npy``, uint8 (N,H,W,3)),
normalised as train.py does (``(x/255 - 0.5) / 0.25``); ``--count`` frames drawn per directory
with ``--seed``.
"""
import argparse
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

MEAN, STD = 0.5, 0.25


def load_frames(directory: Path, count: int, seed: int) -> np.ndarray:
    frames = np.load(directory / "frames.npy", mmap_mode="r")
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[3] != 3:
        raise SystemExit(f"{directory}/frames.npy: want uint8 (N,H,W,3), got {frames.dtype} {frames.shape}")
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(frames), size=min(count, len(frames)), replace=False))
    x = frames[idx].astype(np.float32) / 255.0
    return ((x - MEAN) / STD).transpose(0, 3, 1, 2).copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--frames", type=Path, nargs="+", required=True)
    ap.add_argument("--count", type=int, default=70, help="frames drawn per directory")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    model = onnx.load(str(args.model))
    probes = [n.output[0] for n in model.graph.node
              if n.op_type == "Relu" or (n.op_type == "Conv" and "dw" in n.name)]
    for name in probes:
        model.graph.output.append(onnx.helper.make_empty_tensor_value_info(name))
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0].name
    outputs = [o.name for o in sess.get_outputs()]

    x = np.concatenate([load_frames(d, args.count, args.seed + i) for i, d in enumerate(args.frames)])
    maxima = {o: [] for o in outputs}
    for frame in x:
        for name, value in zip(outputs, sess.run(None, {inp: frame[None]})):
            if value.ndim == 4:
                maxima[name].append(float(value.max()))
    print(f"{len(x)} frames from {len(args.frames)} directories")
    for name in outputs:
        m = np.array(maxima[name])
        if m.size == 0:
            continue
        q50, q90, q99, q100 = np.percentile(m, [50, 90, 99, 100])
        if q100 > 3 * q90:
            share = float((m > 3 * q50).mean())
            print(f"{name[:60]:60s} per-frame max p50 {q50:.2f} p90 {q90:.2f} p99 {q99:.2f} max {q100:.2f}"
                  f"  frames > 3 p50: {share:.3f}")


if __name__ == "__main__":
    main()
