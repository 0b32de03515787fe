#!/usr/bin/env python3
"""Converter test fixtures for hard-swish and hard-sigmoid squeeze-excitation.

One micro CoordiNet (``micro_hs_*`` encoders of ``coordinet.py``: MobileNetV3-style inverted
residuals with hard-swish activations and squeeze-excitation gated by hard-sigmoid, 32x64 input,
~31 k parameters) is trained briefly (``export.prepare_model``), then the *same weights* are
exported once per way of writing hard-swish / hard-sigmoid (``HARDSWISH_FORMS``):

- ``micro_hs_module.onnx``        nn.Hardswish / F.hardsigmoid  -> ONNX ``HardSwish``, ``HardSigmoid``
- ``micro_hs_module_dynamo.onnx`` the same, dynamo exporter (``dynamo=True``)
- ``micro_hs_hardsigmoid.onnx``   ``x * F.hardsigmoid(x)``      -> ``Mul(x, HardSigmoid(x))``
- ``micro_hs_relu6_div.onnx``     ``x * F.relu6(x + 3) / 6``    -> ``Div(Mul(x, Clip(Add(x, 3))), 6)``
- ``micro_hs_relu6_mul.onnx``     ``x * (F.relu6(x + 3) * (1/6))``

TorchScript exporter, opset 17, ``do_constant_folding=True`` unless noted. Also writes
``input_<i>.npy`` (1,3,32,64) float32 (shared by all models), ``<model>_reference.npy`` (N, 11):
onnxruntime outputs t (3), q (4, x,y,z,w), s (4) of that model for the inputs, and
``summary.json`` (op counts, sizes, max |torch - onnxruntime|). Command (repository root)::

    /work/venv/bin/python host-tools/python/make_hardswish_fixtures.py host-tools/convert/tests/fixtures/hardswish
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from coordinet import ENCODERS, HARDSWISH_FORMS, build_coordinet  # noqa: E402
from export import (  # noqa: E402
    compare,
    export_dynamo,
    export_torchscript,
    onnx_summary,
    prepare_model,
    run_ort,
    run_torch,
    synthetic_images,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seed", type=int, default=4321)
    ap.add_argument("--train-steps", type=int, default=300)
    ap.add_argument("--num-inputs", type=int, default=4)
    a = ap.parse_args()

    torch.set_num_threads(1)
    hw = ENCODERS["micro_hs_module"].input_hw
    trained, losses = prepare_model("micro_hs_module", hw, a.seed, a.train_steps, 8, 1e-3)
    print(f"micro_hs: {a.train_steps} Adam steps, loss {losses[0]:.3f} -> {losses[-1]:.3f}")
    gen = torch.Generator().manual_seed(a.seed + 2)
    inputs = synthetic_images(a.num_inputs, hw, gen).numpy().astype(np.float32)
    a.out.mkdir(parents=True, exist_ok=True)
    for i in range(len(inputs)):
        np.save(a.out / f"input_{i}.npy", inputs[i : i + 1])
    example = torch.from_numpy(inputs[:1])

    summary = {"torch": torch.__version__, "input_hw": list(hw), "models": {}}
    jobs = [(f"micro_hs_{form}", form, export_torchscript) for form in HARDSWISH_FORMS]
    jobs.insert(1, ("micro_hs_module_dynamo", "module", export_dynamo))
    for name, form, fn in jobs:
        model = build_coordinet(f"micro_hs_{form}")
        model.load_state_dict(trained.state_dict())
        model.eval()
        path = a.out / f"{name}.onnx"
        try:
            fn(model, example, path)
        except Exception as e:  # report and go on
            print(f"  {name}: export FAILED: {type(e).__name__}: {e}")
            summary["models"][name] = {"error": f"{type(e).__name__}: {e}"}
            continue
        info = onnx_summary(path)
        torch_out, _ = run_torch(model, inputs)
        ort_out = run_ort(path, inputs)
        info["max_abs_diff_vs_torch"] = compare(f"{name} ({info['bytes']} bytes)", torch_out, ort_out)
        print(f"    opset {info['opset']}, {info['nodes']} nodes, ops {info['ops']}")
        np.save(a.out / f"{name}_reference.npy", np.concatenate(ort_out, axis=1).astype(np.float32))
        summary["models"][name] = info
    (a.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
