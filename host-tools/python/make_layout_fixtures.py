#!/usr/bin/env python3
"""Converter test fixture for ONNX *as it is shipped* (issue 13): the same micro CoordiNet as
``make_hardswish_fixtures.py``'s ``micro_hs_module_dynamo.onnx`` (dynamo exporter, opset 18),
re-saved in the layout the dynamo exporter uses for large models:

- ``external/micro_hs_dynamo_external.onnx`` + ``micro_hs_dynamo_external.onnx.data``: every
  initializer above 1 KiB (onnx's default threshold; small shape tensors stay inline, as the
  exporters leave them) in one external-data file next to the model (the dynamo exporter's layout for
  models above 2 GiB, and ``onnx.save(..., save_as_external_data=True)``); same weights, so the
  converter must produce the very blob of the embedded file.
- ``external/micro_hs_op13.onnx``, ``external/micro_hs_op18.onnx``: the micro CoordiNet
  (``micro_hs_module`` encoder, 40 Adam steps from seed 7) exported by the TorchScript exporter at
  opset 13 and 18, the ends of the range the converter accepts (Squeeze/Unsqueeze/ReduceMean axes
  as attributes or inputs, Softmax's opset-13 semantics). The Rust test compares the blob with
  tract on the same file, so no reference outputs are stored.
- ``external/micro_hs_fnormalize.onnx``, ``external/micro_hs_rsqrt.onnx``: the same network and
  weights as ``micro_hs_op13`` (opset 17), the quaternion normalised by ``F.normalize(q, dim=1)``
  (``Div`` by an ``Expand`` of the clamped norm) and by ``q * rsqrt(sum(q²))``.
- ``external/micro_hs_cwap_viewas.onnx``, ``external/micro_hs_cwap_bmm.onnx``: the same, CWAP written
  as ``(est * softmax(conf.flatten(2), 2).view_as(conf)).sum(dim=(2, 3))`` and as
  ``torch.bmm(est.flatten(2), softmax(conf.flatten(2), 2).transpose(1, 2))``.
- ``external/micro_hs_coords_arange_yx.onnx``: the same, the CoordConv channels built with
  ``torch.meshgrid(arange(h), arange(w))`` in the order y, x (pixel coordinates, not [-1, 1]).
- ``external/micro_hs_coords_buffer.onnx``: the same, the CoordConv channels (x, y in [-1, 1]) a
  buffer registered once per layer (``register_buffer``), so they reach the file as initializers.
- ``external/micro_hs_unc_adaptive.onnx``: the same, the uncertainty pooled by
  ``F.adaptive_avg_pool2d(x, 1).flatten(1)`` (``GlobalAveragePool`` + ``Flatten``).
- ``external/micro_hs_cwap_matmul.onnx``, ``external/micro_hs_cwap_einsum.onnx``: CWAP as
  ``torch.matmul(est.flatten(2), softmax(conf.flatten(2), 2).transpose(1, 2))`` and as
  ``torch.einsum("bkn,bn->bk", est.flatten(2), softmax(conf.flatten(2), 2).squeeze(1))``.
- ``external/micro_hs_cwap_einsum_index.onnx``: the same einsum with the softmax indexed,
  ``softmax(conf.flatten(2), 2)[:, 0]`` (``Gather``), and ``external/micro_hs_cwap_softmax_last.onnx``:
  ``(est.flatten(2) * softmax(conf.flatten(2), -1)).sum(-1)`` (negative axes).
- ``*_dynamo.onnx``: the formulations of ``DYNAMO_FORMS`` also exported by the dynamo exporter
  (``dynamo=True``, opset 18), their per-node ``metadata_props`` removed.
- ``*_reference.npy``: onnxruntime's outputs (N, 11: t, q, s) of every fixture here on the four
  inputs ``hardswish/input_{0..3}.npy``, for the corpus test (``../corpus.rs``).
- ``external/micro_hs_concat_out.onnx``: the same network with one output ``pose`` [1, 11] =
  ``cat([t, q, s], 1)`` instead of three; ``micro_hs_concat_out_reference.npy``: onnxruntime.
- ``external/micro_hs_fp16_weights.onnx``: the same network (opset 17) with every float
  initializer stored as float16 and a ``Cast(to=FLOAT)`` in front of its use (weights shipped at
  half size, computed in f32); ``micro_hs_fp16_weights_reference.npy``: onnxruntime on it.
- ``external/micro_hs_half.onnx``: ``model.half()`` exported as it stands (float16 input, weights,
  coordinate channels and outputs; opset 17); ``micro_hs_half_reference.npy``: onnxruntime on the
  file promoted to f32 here, in Python (every float16 tensor, attribute, cast and type made f32; the
  weights keep their float16 values), which is what the converter's own promotion must compute;
  ``micro_hs_half_ort_fp16.npy``: onnxruntime running the file itself in float16.

Command (repository root)::

    /work/venv/bin/python host-tools/python/make_layout_fixtures.py host-tools/convert/tests/fixtures
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import TensorProto, numpy_helper


def external(src: Path, out: Path, threshold: int = 1024) -> None:
    """The initializers above ``threshold`` bytes (onnx's default) appended to ``OUT.data``, back
    to back (``onnx.save_model(save_as_external_data=True)`` would pad each to 4 KiB)."""
    model = onnx.load(src)
    data = bytearray()
    for init in model.graph.initializer:
        raw = numpy_helper.to_array(init).tobytes()
        if len(raw) <= threshold:
            continue
        offset = len(data)
        data += raw
        init.ClearField("raw_data")
        del init.float_data[:], init.int64_data[:], init.int32_data[:]
        init.data_location = TensorProto.EXTERNAL
        del init.external_data[:]
        for key, value in (("location", out.name + ".data"), ("offset", str(offset)), ("length", str(len(raw)))):
            init.external_data.add(key=key, value=value)
    onnx.save_model(model, out)
    (out.parent / (out.name + ".data")).write_bytes(bytes(data))


def opsets(out: Path) -> None:
    import copy
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from export import OUTPUT_NAMES, prepare_model

    model, _ = prepare_model("micro_hs_module", (32, 64), 7, 40, 8, 1e-3)
    example = torch.zeros(1, 3, 32, 64)

    def save(m, name: str, opset: int = 17, outputs=OUTPUT_NAMES) -> None:
        """TorchScript export as ``name``; for the formulations in ``DYNAMO_FORMS`` also the dynamo
        export (opset 18) as ``<name>_dynamo.onnx``, without the per-node provenance annotations
        (``metadata_props``: module paths and rewrite-rule names, 40 % of the file, not read by any
        runtime)."""
        torch.onnx.export(m, (example,), str(out / name), opset_version=opset, input_names=["image"],
                          output_names=outputs, do_constant_folding=True, dynamo=False)
        if name.removeprefix("micro_hs_").removesuffix(".onnx") in DYNAMO_FORMS:
            dyn = out / name.replace(".onnx", "_dynamo.onnx")
            torch.onnx.export(m, (example,), str(dyn), opset_version=18, input_names=["image"],
                              output_names=outputs, dynamo=True, external_data=False, verbose=False)
            exported = onnx.load(dyn)
            for node in exported.graph.node:
                del node.metadata_props[:]
            onnx.save_model(exported, dyn)

    for opset in (13, 18):
        save(model, f"micro_hs_op{opset}.onnx", opset)
    for name, normalise in QUATERNION_FORMS.items():
        save(QuaternionForm(model, normalise), f"micro_hs_{name}.onnx")
    import coordinet

    original = coordinet.cwap
    for name, form in CWAP_FORMS.items():
        coordinet.cwap = form  # PoseDecoder.forward calls the module-level name
        save(model, f"micro_hs_{name}.onnx")
    coordinet.cwap = original
    save(ConcatenatedOutput(model), "micro_hs_concat_out.onnx", outputs=["pose"])
    forward = coordinet.CoordConv2d.forward
    coordinet.CoordConv2d.forward = coordconv_arange_yx
    save(model, "micro_hs_coords_arange_yx.onnx")
    coordinet.CoordConv2d.forward = coordconv_buffer
    buffered = copy.deepcopy(model)
    with torch.no_grad():
        buffered.eval()(example)  # registers each layer's grid
    save(buffered, "micro_hs_coords_buffer.onnx")
    coordinet.CoordConv2d.forward = forward
    pool = coordinet.UncertaintyDecoder.forward
    coordinet.UncertaintyDecoder.forward = uncertainty_adaptive_pool
    save(model, "micro_hs_unc_adaptive.onnx")
    coordinet.UncertaintyDecoder.forward = pool
    return model


def fp16_weights(src: Path, out: Path) -> None:
    """``src`` with its float initializers stored as float16, each behind a ``Cast(to=FLOAT)``."""
    model = onnx.load(src)
    casts = []
    for init in model.graph.initializer:
        if init.data_type != TensorProto.FLOAT:
            continue
        half = numpy_helper.from_array(numpy_helper.to_array(init).astype(np.float16), init.name + "_fp16")
        casts.append(onnx.helper.make_node("Cast", [half.name], [init.name], to=TensorProto.FLOAT,
                                           name=init.name + "_cast"))
        init.CopyFrom(half)
    nodes = casts + list(model.graph.node)
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    onnx.checker.check_model(model)
    onnx.save_model(model, out)


def promote_to_f32(model):
    """Every float16 tensor (initializers, ``Constant`` and ``ConstantOfShape`` values), ``Cast``
    target and declared type of ``model`` made float32, values unchanged."""
    def f32(t):
        return numpy_helper.from_array(numpy_helper.to_array(t).astype(np.float32), t.name)

    g = model.graph
    for i, init in enumerate(g.initializer):
        if init.data_type == TensorProto.FLOAT16:
            g.initializer[i].CopyFrom(f32(init))
    for node in g.node:
        for a in node.attribute:
            if a.type == onnx.AttributeProto.TENSOR and a.t.data_type == TensorProto.FLOAT16:
                a.t.CopyFrom(f32(a.t))
            if node.op_type == "Cast" and a.name == "to" and a.i == TensorProto.FLOAT16:
                a.i = TensorProto.FLOAT
    for v in list(g.input) + list(g.output) + list(g.value_info):
        if v.type.tensor_type.elem_type == TensorProto.FLOAT16:
            v.type.tensor_type.elem_type = TensorProto.FLOAT
    onnx.checker.check_model(model)
    return model


def half(model, out: Path, inputs: list[Path]) -> None:
    """``model.half()`` exported in float16, with its f32 reference and onnxruntime's float16 run."""
    import copy

    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from export import OUTPUT_NAMES

    h = copy.deepcopy(model).half().eval()
    torch.onnx.export(h, (torch.zeros(1, 3, 32, 64, dtype=torch.float16),), str(out / "micro_hs_half.onnx"),
                      opset_version=17, input_names=["image"], output_names=OUTPUT_NAMES,
                      do_constant_folding=True, dynamo=False)
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        promoted = Path(tmp) / "promoted.onnx"
        onnx.save_model(promote_to_f32(onnx.load(out / "micro_hs_half.onnx")), promoted)
        np.save(out / "micro_hs_half_reference.npy", reference(promoted, inputs))
    sess = ort.InferenceSession(str(out / "micro_hs_half.onnx"), providers=["CPUExecutionProvider"])
    rows = []
    for p in inputs:
        t, q, s = sess.run(["t", "q", "s"], {"image": np.load(p).astype(np.float16)})
        rows.append(np.concatenate([t[0], q[0], s[0]]).astype(np.float32))
    ort16 = np.stack(rows)
    np.save(out / "micro_hs_half_ort_fp16.npy", ort16)
    ref = np.load(out / "micro_hs_half_reference.npy")
    print("half: onnxruntime float16 vs the file promoted to f32, max |diff|:",
          float(np.abs(ort16 - ref).max()))


def uncertainty_adaptive_pool(self, x):
    """The uncertainty decoder pooled with ``AdaptiveAvgPool2d(1)`` + ``flatten``."""
    x = self.head(torch.nn.functional.relu(self.bn1(self.conv1(x))))
    return torch.nn.functional.adaptive_avg_pool2d(x, 1).flatten(1)


def coordconv_arange_yx(self, x):
    """CoordConv with pixel-coordinate channels from ``meshgrid(arange)``, y first."""
    n, _, h, w = x.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=x.dtype), torch.arange(w, dtype=x.dtype), indexing="ij")
    grid = torch.stack([ys, xs]).unsqueeze(0).expand(n, 2, h, w)
    return self.conv(torch.cat([x, grid], dim=1))


def coordconv_buffer(self, x):
    """CoordConv whose coordinate channels (x, y in [-1, 1]) are a buffer registered on the first
    call, for that input size."""
    n, _, h, w = x.shape
    if not hasattr(self, "grid"):
        xs = torch.linspace(-1.0, 1.0, w).view(1, w).expand(h, w)
        ys = torch.linspace(-1.0, 1.0, h).view(h, 1).expand(h, w)
        self.register_buffer("grid", torch.stack([xs, ys]).unsqueeze(0).contiguous())
    return self.conv(torch.cat([x, self.grid.expand(n, 2, h, w)], dim=1))


class QuaternionForm(torch.nn.Module):
    """``model`` with another spelling of the quaternion normalisation."""

    def __init__(self, model, normalise):
        super().__init__()
        self.model, self.normalise = model, normalise

    def forward(self, image):
        pose, s = self.model.forward_raw(image)
        return pose[:, 0:3], self.normalise(pose[:, 3:7]), s


CWAP_FORMS = {
    "cwap_viewas": lambda est, conf: (
        est * torch.softmax(conf.flatten(2), 2).view_as(conf)
    ).sum(dim=(2, 3)),
    "cwap_bmm": lambda est, conf: torch.bmm(
        est.flatten(2), torch.softmax(conf.flatten(2), 2).transpose(1, 2)
    ).squeeze(2),
    "cwap_matmul": lambda est, conf: torch.matmul(
        est.flatten(2), torch.softmax(conf.flatten(2), 2).transpose(1, 2)
    ).squeeze(2),
    "cwap_einsum": lambda est, conf: torch.einsum(
        "bkn,bn->bk", est.flatten(2), torch.softmax(conf.flatten(2), 2).squeeze(1)
    ),
    "cwap_einsum_index": lambda est, conf: torch.einsum(
        "bkn,bn->bk", est.flatten(2), torch.softmax(conf.flatten(2), 2)[:, 0]
    ),
    "cwap_softmax_last": lambda est, conf: (est.flatten(2) * torch.softmax(conf.flatten(2), -1)).sum(-1),
}


# The formulations also exported by the dynamo exporter.
DYNAMO_FORMS = ("fnormalize", "rsqrt", "cwap_viewas", "cwap_bmm", "cwap_einsum", "coords_arange_yx", "coords_buffer",
                "unc_adaptive", "concat_out")


class ConcatenatedOutput(torch.nn.Module):
    """``model`` with one output ``cat([t, q, s], 1)``."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, image):
        return torch.cat(self.model(image), dim=1)

QUATERNION_FORMS = {
    "fnormalize": lambda q: torch.nn.functional.normalize(q, dim=1),
    "rsqrt": lambda q: q * torch.rsqrt((q * q).sum(dim=1, keepdim=True)),
}


def reference(model: Path, inputs: list[Path]) -> np.ndarray:
    """(N, 11) rows t, q, s: onnxruntime on ``model`` (outputs t, q, s, or one concatenated)."""
    sess = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    outputs = [o.name for o in sess.get_outputs()]
    rows = []
    for p in inputs:
        parts = sess.run(outputs, {name: np.load(p)})
        rows.append(np.concatenate([x[0] for x in parts]).astype(np.float32))
    return np.stack(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("fixtures", type=Path, help="host-tools/convert/tests/fixtures")
    args = ap.parse_args()
    src = args.fixtures / "hardswish" / "micro_hs_module_dynamo.onnx"
    out = args.fixtures / "external"
    out.mkdir(exist_ok=True)
    external(src, out / "micro_hs_dynamo_external.onnx")
    model = opsets(out)
    inputs = [args.fixtures / "hardswish" / f"input_{i}.npy" for i in range(4)]
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        plain = Path(tmp) / "plain.onnx"
        torch.onnx.export(model, (torch.zeros(1, 3, 32, 64),), str(plain), opset_version=17, input_names=["image"],
                          output_names=["t", "q", "s"], do_constant_folding=True, dynamo=False)
        fp16_weights(plain, out / "micro_hs_fp16_weights.onnx")
    np.save(out / "micro_hs_fp16_weights_reference.npy", reference(out / "micro_hs_fp16_weights.onnx", inputs))
    half(model, out, inputs)
    for model_path in sorted(out.glob("*.onnx")):
        if model_path.name in ("micro_hs_half.onnx", "micro_hs_fp16_weights.onnx"):
            continue  # references of their own above
        np.save(out / (model_path.stem + "_reference.npy"), reference(model_path, inputs))
    ext = reference(out / "micro_hs_dynamo_external.onnx", inputs)
    emb = reference(src, inputs)
    print("external vs embedded, onnxruntime, max |diff|:", float(np.abs(ext - emb).max()))


if __name__ == "__main__":
    main()
