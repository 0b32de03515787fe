#!/usr/bin/env python3
"""Build a CoordiNet (random init + a short Adam training on a synthetic task so BatchNorm statistics are not trivial),
export it to ONNX (opset 17) with the TorchScript exporter and/or the dynamo exporter, check
the ONNX model with onnxruntime against PyTorch, and optionally write test fixtures.

Examples (from the repository root)::

    # tiny MCU model + committed fixtures (host-tools/tests/fixtures)
    /work/venv/bin/python host-tools/python/export.py --encoder tiny \
        --out host-tools/tests/fixtures/tiny_coordinet.onnx \
        --dynamo-out host-tools/tests/fixtures/tiny_coordinet_dynamo.onnx \
        --fixtures host-tools/tests/fixtures --num-inputs 4

    # larger models, generated on demand (NOT committed)
    /work/venv/bin/python host-tools/python/export.py --encoder resnet18 --out /tmp/resnet18.onnx
    /work/venv/bin/python host-tools/python/export.py --encoder mobilenet_v2 --out /tmp/mnv2.onnx \
        --dynamo-out /tmp/mnv2_dynamo.onnx --calib-out /tmp/mnv2_calib.npy --calib-count 32

The model input is ``image`` float32 (1,3,H,W), already normalised; outputs are ``t`` (1,3),
``q`` (1,4, unit, scalar-last x,y,z,w) and ``s`` (1,4, log sigma^2 for Tx,Ty,Tz,R).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from coordinet import ENCODERS, build_coordinet, count_parameters, heteroscedastic_loss  # noqa: E402

# ImageNet statistics; synthetic images are made in [0,1] RGB then normalised with these.
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
OUTPUT_NAMES = ["t", "q", "s"]


def synthetic_batch(n: int, hw: tuple[int, int], gen: torch.Generator):
    """Smooth random RGB images in [0,1] (low-res noise upsampled + per-channel gradients),
    normalised with ImageNet mean/std, and a learnable synthetic pose target.

    The targets are functions of the vertical / horizontal gradient strengths ``a``, ``b``
    (3 each, uniform in [-0.5, 0.5]): t = 20 a (metres), q = exp(2 b) as a unit quaternion
    (scalar last, w >= 0). Telling gradients apart needs spatial information, which is what
    CoordConv + CWAP provide, so a short training makes the outputs depend on the input.
    Returns (images (n,3,H,W), t (n,3), q (n,4)).
    """
    h, w = hw
    low = torch.rand(n, 3, max(2, h // 8), max(2, w // 8), generator=gen)
    img = torch.nn.functional.interpolate(low, size=(h, w), mode="bilinear", align_corners=False)
    gy = torch.linspace(-0.5, 0.5, h).view(1, 1, h, 1)
    gx = torch.linspace(-0.5, 0.5, w).view(1, 1, 1, w)
    a = torch.rand(n, 3, generator=gen) - 0.5
    b = torch.rand(n, 3, generator=gen) - 0.5
    img = 0.5 * img + 0.25 + a.view(n, 3, 1, 1) * gy + b.view(n, 3, 1, 1) * gx
    img = img + 0.03 * torch.randn(n, 3, h, w, generator=gen)
    img = img.clamp(0.0, 1.0)
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    images = ((img - mean) / std).contiguous()
    rotvec = 2.0 * b
    angle = rotvec.norm(dim=1, keepdim=True)
    axis = rotvec / angle.clamp_min(1e-12)
    q = torch.cat([axis * torch.sin(angle / 2), torch.cos(angle / 2)], dim=1)
    return images, 20.0 * a, q


def synthetic_images(n: int, hw: tuple[int, int], gen: torch.Generator) -> torch.Tensor:
    """Only the images of ``synthetic_batch``."""
    return synthetic_batch(n, hw, gen)[0]


def prepare_model(encoder: str, hw: tuple[int, int], seed: int, steps: int, batch: int, lr: float):
    """Random init, non-trivial BN affine params, ``steps`` Adam steps in train mode on
    ``synthetic_batch`` (so BN running statistics and the outputs are not trivial), then eval()."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed + 1)
    model = build_coordinet(encoder)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5, generator=gen)
                m.bias.normal_(0.0, 0.1, generator=gen)
                # torchvision's MobileNetV3 uses BN momentum 0.01: after 20 steps the running
                # statistics are still near their init and the eval-mode encoder output is a
                # constant (std across inputs 5e-9). A cumulative average fixes that.
                if encoder == "mobilenet_v3_small":
                    m.momentum = None
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    losses = []
    for _ in range(steps):
        x, t_gt, q_gt = synthetic_batch(batch, hw, gen)
        t, q, s = model(x)
        loss = heteroscedastic_loss(t, q, s, t_gt, q_gt)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    model.eval()
    return model, losses


def export_torchscript(model, example: torch.Tensor, path: Path, constant_folding: bool = True) -> None:
    """TorchScript exporter (opset 17). With constant_folding=False it keeps BatchNormalization
    nodes and the Shape/Gather/Unsqueeze/Concat arithmetic that builds the CoordConv channels."""
    torch.onnx.export(
        model,
        (example,),
        str(path),
        opset_version=17,
        input_names=["image"],
        output_names=OUTPUT_NAMES,
        do_constant_folding=constant_folding,
        dynamo=False,
    )


def export_torchscript_unfolded(model, example: torch.Tensor, path: Path) -> None:
    """export_torchscript without constant folding."""
    export_torchscript(model, example, path, constant_folding=False)


def export_dynamo(model, example: torch.Tensor, path: Path) -> None:
    program = torch.onnx.export(
        model,
        (example,),
        input_names=["image"],
        output_names=OUTPUT_NAMES,
        opset_version=17,
        dynamo=True,
    )
    program.save(str(path), external_data=False)


def onnx_summary(path: Path) -> dict:
    import onnx

    m = onnx.load(str(path))
    ops = Counter(n.op_type for n in m.graph.node)
    return {
        "opset": [(o.domain or "ai.onnx", o.version) for o in m.opset_import],
        "nodes": len(m.graph.node),
        "ops": dict(sorted(ops.items())),
        "initializers": len(m.graph.initializer),
        "bytes": os.path.getsize(path),
        "inputs": [(i.name, [d.dim_value for d in i.type.tensor_type.shape.dim]) for i in m.graph.input],
        "outputs": [o.name for o in m.graph.output],
    }


def run_ort(path: Path, inputs: np.ndarray) -> list[np.ndarray]:
    """Run every (1,3,H,W) slice of ``inputs`` through onnxruntime (CPU, 1 thread).

    Returns [t (N,3), q (N,4), s (N,4)].
    """
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    outs = [sess.run(OUTPUT_NAMES, {name: inputs[i : i + 1]}) for i in range(len(inputs))]
    return [np.concatenate([o[k] for o in outs], axis=0) for k in range(3)]


def run_torch(model, inputs: np.ndarray):
    with torch.no_grad():
        x = torch.from_numpy(inputs)
        t, q, s = model(x)
        pose_raw, _ = model.forward_raw(x)
    return [t.numpy(), q.numpy(), s.numpy()], pose_raw.numpy()


def compare(name: str, ref: list[np.ndarray], got: list[np.ndarray]) -> float:
    worst = 0.0
    parts = []
    for label, a, b in zip(OUTPUT_NAMES, ref, got):
        d = float(np.abs(a - b).max())
        worst = max(worst, d)
        parts.append(f"{label} {d:.3e}")
    print(f"  {name}: max |torch - onnxruntime|: " + ", ".join(parts))
    return worst


def write_fixtures(out_dir: Path, inputs: np.ndarray, ort_out: list[np.ndarray], pose_raw: np.ndarray):
    out_dir.mkdir(parents=True, exist_ok=True)
    for i in range(len(inputs)):
        np.save(out_dir / f"input_{i}.npy", inputs[i : i + 1])
    ref = np.concatenate(ort_out, axis=1).astype(np.float32)  # (N, 11): t, q, s
    np.save(out_dir / "reference_outputs.npy", ref)
    np.save(out_dir / "reference_pose_raw_torch.npy", pose_raw.astype(np.float32))
    with open(out_dir / "reference_outputs.csv", "w", newline="\n") as f:
        f.write("# onnxruntime outputs of tiny_coordinet.onnx for input_<i>.npy; floats are f32 values\n")
        f.write("# printed with repr(float(x)) (exact). q is scalar-last (x,y,z,w); s = log sigma^2.\n")
        f.write("input,tx,ty,tz,qx,qy,qz,qw,s_tx,s_ty,s_tz,s_r\n")
        for i, row in enumerate(ref):
            f.write(",".join([f"input_{i}.npy"] + [repr(float(v)) for v in row]) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--encoder", default="tiny", choices=sorted(ENCODERS))
    ap.add_argument("--input-hw", type=int, nargs=2, metavar=("H", "W"), help="override input size")
    ap.add_argument("--out", type=Path, help="TorchScript-exporter ONNX output (dynamo=False)")
    ap.add_argument(
        "--unfolded-out", type=Path, help="TorchScript exporter, do_constant_folding=False (BN kept)"
    )
    ap.add_argument("--dynamo-out", type=Path, help="dynamo-exporter ONNX output (dynamo=True)")
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument(
        "--train-steps", type=int, help="Adam steps (default: 300 for tiny, 20 for the others)"
    )
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument(
        "--threads", type=int, default=1, help="torch CPU threads (1: reproducible training)"
    )
    ap.add_argument("--train-batch", type=int, default=8)
    ap.add_argument("--num-inputs", type=int, default=4, help="test inputs for the ORT check")
    ap.add_argument("--fixtures", type=Path, help="write input_<i>.npy and reference outputs here")
    ap.add_argument("--calib-out", type=Path, help="write a calibration set (N,3,H,W) .npy here")
    ap.add_argument("--calib-count", type=int, default=16)
    ap.add_argument("--summary-json", type=Path, help="write a JSON summary (ops, diffs, versions)")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    hw = tuple(args.input_hw) if args.input_hw else ENCODERS[args.encoder].input_hw
    if args.train_steps is None:
        args.train_steps = 300 if args.encoder == "tiny" else 20
    model, losses = prepare_model(
        args.encoder, hw, args.seed, args.train_steps, args.train_batch, args.lr
    )
    print(f"{args.encoder} input {hw[0]}x{hw[1]}: {count_parameters(model)} parameters")
    print(f"  {len(losses)} Adam steps, loss {losses[0]:.3f} -> {losses[-1]:.3f}" if losses else "  no training steps")

    gen = torch.Generator().manual_seed(args.seed + 2)
    inputs = synthetic_images(args.num_inputs, hw, gen).numpy().astype(np.float32)
    torch_out, pose_raw = run_torch(model, inputs)
    example = torch.from_numpy(inputs[:1])

    summary = {
        "encoder": args.encoder,
        "input_hw": list(hw),
        "parameters": count_parameters(model),
        "torch": torch.__version__,
        "exports": {},
    }
    ort_for_fixtures = None
    for label, path, fn in (
        ("torchscript", args.out, export_torchscript),
        ("torchscript_unfolded", args.unfolded_out, export_torchscript_unfolded),
        ("dynamo", args.dynamo_out, export_dynamo),
    ):
        if path is None:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fn(model, example, path)
        except Exception as e:  # report and go on with the other exporter
            print(f"  {label} export FAILED: {type(e).__name__}: {e}")
            summary["exports"][label] = {"error": f"{type(e).__name__}: {e}"}
            continue
        info = onnx_summary(path)
        ort_out = run_ort(path, inputs)
        info["max_abs_diff_vs_torch"] = compare(f"{label} ({path.name}, {info['bytes']} bytes)", torch_out, ort_out)
        print(f"  {label} opset {info['opset']}, {info['nodes']} nodes, ops: {info['ops']}")
        summary["exports"][label] = info
        if ort_for_fixtures is None:
            ort_for_fixtures = ort_out

    if args.fixtures is not None:
        if ort_for_fixtures is None:
            print("no successful export: fixtures not written", file=sys.stderr)
            return 1
        write_fixtures(args.fixtures, inputs, ort_for_fixtures, pose_raw)
        print(f"  fixtures written to {args.fixtures}")
    if args.calib_out is not None:
        cgen = torch.Generator().manual_seed(args.seed + 3)
        np.save(args.calib_out, synthetic_images(args.calib_count, hw, cgen).numpy().astype(np.float32))
        print(f"  calibration set ({args.calib_count} images) written to {args.calib_out}")
    if args.summary_json is not None:
        import onnx
        import onnxruntime

        summary["onnx"] = onnx.__version__
        summary["onnxruntime"] = onnxruntime.__version__
        args.summary_json.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
