#!/usr/bin/env python3
"""Train CoordiNet (paper section 3.2) on rendered sets (docs/synth.md), calibrate its
uncertainty decoder (section 3.3), export ONNX the way export.py does.

Example (from the repository root)::

    /work/venv/bin/python host-tools/python/train.py \
        --train /data/synth/train_a /data/synth/train_b --calib /data/synth/calib \
        --test /data/synth/test --out /tmp/cn_train --budget-min 35

Inputs: directories with ``frames.npy`` uint8 (N,H,W,3) RGB, ``poses.tum`` (t x y z qx qy qz qw,
T_world_cam) and ``frames.csv`` (index,t,file,occluded_fraction,occluded). Everything is held in
memory as uint8; a batch is made float as ``(x/255 - 0.5) / 0.25`` (Rust: ``coordinet export
--mean 0.5,0.5,0.5 --std 0.25,0.25,0.25``).

Translation targets are normalised, ``t_norm = (t - t_offset) / t_scale`` (offset = mean training
position, one scale for the three axes), and the exported ONNX model outputs ``t_norm``: the
Rust side puts ``normalisation.t_offset`` / ``normalisation.t_scale`` of ``train.json`` into the
blob's metadata (``t = raw * t_scale + t_offset``).

Uncertainty units. The loss (paper eq. 2) is ``L e^-s + s`` with L the L1 error: its minimiser
is ``e^s = E|err|``, i.e. e^s is the scale b of a Laplace distribution (in the units of the
error), not a variance. The trained network works in normalised units. ``--s-convention``
chooses what the exported ``s`` means, applied exactly to the last 1x1 conv of the uncertainty
decoder (the spatial mean after it is linear):

* ``variance`` (default): ``s = log(2 b^2)``, the log variance of that Laplace distribution in
  m^2 (translation) and rad^2 (rotation); ``s = 2 s_norm + ln 2 + 2 ln t_scale`` (translation),
  ``2 s_norm + ln 2`` (rotation). This is what the Rust side assumes (``sigma^2 = k e^s``).
* ``paper``: ``s = log b`` in metres / radians, what the paper's network trained in metres
  outputs (``s_norm + ln t_scale`` for translation, ``s_norm`` for rotation).

Outputs in ``--out``: model.onnx (calibrated), model_uncalibrated.onnx, train.json, loss.png,
calib_samples.npy (64 normalised training frames (64,3,H,W) float32, for int8 calibration),
best.pt / calibrated.pt (torch state dicts).
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from coordinet import (  # noqa: E402
    ENCODERS,
    CoordConv2d,
    PoseDecoderLayers,
    build_coordinet,
    count_parameters,
    cwap,
    geodesic_loss,
)
from export import OUTPUT_NAMES, export_torchscript, onnx_summary, run_ort  # noqa: E402

MEAN = 0.5
STD = 0.25
AXES = ("Tx", "Ty", "Tz", "R")
LN2 = math.log(2.0)

# ---------------------------------------------------------------- data


class SynthSet:
    """One rendered directory (docs/synth.md), frames kept as uint8 (N,H,W,3)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.frames = np.load(self.path / "frames.npy", mmap_mode=None)
        if self.frames.dtype != np.uint8 or self.frames.ndim != 4 or self.frames.shape[3] != 3:
            raise ValueError(f"{self.path}/frames.npy: want uint8 (N,H,W,3), got {self.frames.dtype} {self.frames.shape}")
        rows = []
        with open(self.path / "poses.tum") as f:
            for line in f:
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                rows.append([float(v) for v in line.split()])
        poses = np.asarray(rows, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 8:
            raise ValueError(f"{self.path}/poses.tum: want 8 columns, got {poses.shape}")
        self.times = poses[:, 0]
        self.t = poses[:, 1:4]
        q = poses[:, 4:8]
        self.q = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.occluded = np.zeros(len(poses), dtype=bool)
        self.occluded_fraction = np.zeros(len(poses))
        csv_path = self.path / "frames.csv"
        if csv_path.exists():
            with open(csv_path) as f:
                recs = list(csv.DictReader(f))
            if len(recs) != len(poses):
                raise ValueError(f"{csv_path}: {len(recs)} rows, poses.tum has {len(poses)}")
            self.occluded = np.array([int(r["occluded"]) != 0 for r in recs])
            self.occluded_fraction = np.array([float(r["occluded_fraction"]) for r in recs])
        if len(self.frames) != len(poses):
            raise ValueError(f"{self.path}: {len(self.frames)} frames but {len(poses)} poses")
        render = self.path / "render.json"
        self.render = json.loads(render.read_text()) if render.exists() else None

    def describe(self) -> dict:
        d = {
            "dir": str(self.path.resolve()),
            "frames": int(len(self.frames)),
            "frame_indices": [0, int(len(self.frames)) - 1],
            "hw": list(self.frames.shape[1:3]),
            "time_range_s": [float(self.times[0]), float(self.times[-1])],
            "occluded_frames": int(self.occluded.sum()),
        }
        if self.render is not None:
            d["render_json"] = self.render
        return d


class Split:
    """Concatenation of several SynthSets."""

    def __init__(self, name: str, dirs: list[Path]):
        self.name = name
        self.sets = [SynthSet(d) for d in dirs]
        hw = {s.frames.shape[1:3] for s in self.sets}
        if len(hw) != 1:
            raise ValueError(f"{name}: frame sizes differ: {hw}")
        self.hw = hw.pop()
        self.frames = np.concatenate([s.frames for s in self.sets]) if len(self.sets) > 1 else self.sets[0].frames
        self.t = np.concatenate([s.t for s in self.sets])
        self.q = np.concatenate([s.q for s in self.sets])
        self.occluded = np.concatenate([s.occluded for s in self.sets])

    def __len__(self) -> int:
        return len(self.frames)

    def describe(self) -> dict:
        return {"frames": len(self), "sets": [s.describe() for s in self.sets]}

    def subset(self, max_frames: int) -> "Split":
        """At most ``max_frames`` evenly spaced frames (a shallow copy; all frames if 0)."""
        if max_frames <= 0 or len(self) <= max_frames:
            return self
        idx = np.unique(np.linspace(0, len(self) - 1, max_frames).round().astype(int))
        v = copy.copy(self)
        v.frames, v.t, v.q, v.occluded = self.frames[idx], self.t[idx], self.q[idx], self.occluded[idx]
        return v


def to_input(frames_u8: np.ndarray) -> torch.Tensor:
    """uint8 (N,H,W,3) -> float (N,3,H,W) in [0,1] (not yet normalised)."""
    return torch.from_numpy(np.ascontiguousarray(frames_u8)).permute(0, 3, 1, 2).float().div_(255.0)


def normalise(x01: torch.Tensor) -> torch.Tensor:
    return (x01 - MEAN) / STD


def augment(x: torch.Tensor, gen: torch.Generator, strength: float) -> torch.Tensor:
    """Photometric only (geometry, hence the pose, unchanged): brightness, contrast, per-channel
    colour gain, gaussian noise. ``x`` (N,3,H,W) in [0,1]."""
    if strength <= 0:
        return x
    n = x.shape[0]

    def u(lo, hi, *shape):
        return lo + (hi - lo) * torch.rand(*shape, generator=gen)

    a = strength
    bright = u(1 - 0.3 * a, 1 + 0.3 * a, n, 1, 1, 1)
    contrast = u(1 - 0.3 * a, 1 + 0.3 * a, n, 1, 1, 1)
    colour = u(1 - 0.1 * a, 1 + 0.1 * a, n, 3, 1, 1)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * contrast + mean
    x = x * bright * colour
    noise_std = u(0.0, 0.03 * a, n, 1, 1, 1)
    x = x + noise_std * torch.randn(x.shape, generator=gen)
    return x.clamp_(0.0, 1.0)


# ---------------------------------------------------------------- model variants


class PlainConvDecoder(nn.Module):
    """Pose decoder of the ablations: CoordConv or plain conv, CWAP or global average pooling."""

    def __init__(self, in_channels: int, hidden: int, coordconv: bool, pooling: str):
        super().__init__()
        conv = (lambda i, o, k, bias: CoordConv2d(i, o, k, bias=bias)) if coordconv else (
            lambda i, o, k, bias: nn.Conv2d(i, o, k, padding=k // 2, bias=bias)
        )
        self.conv1 = conv(in_channels, hidden, 3, False)
        self.bn1 = nn.BatchNorm2d(hidden)
        self.conv2 = conv(hidden, hidden, 3, False)
        self.bn2 = nn.BatchNorm2d(hidden)
        self.pooling = pooling
        self.head = conv(hidden, 8 if pooling == "cwap" else 7, 1, True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = self.head(x)
        if self.pooling == "cwap":
            return cwap(x[:, 0:7], x[:, 7:8])
        return x.mean(dim=(2, 3))


class SplitHeadDecoder(PoseDecoderLayers):
    """The paper's pose decoder with the last 1x1 CoordConv split in two: 7 estimate channels and
    1 confidence channel. Mathematically the same layer; in an int8 blob the estimates and the
    confidence logits then get their own quantisation scales (one shared scale would be set by the
    logits' range, leaving ~1/100 of it for the translations)."""

    def __init__(self, in_channels: int, hidden: int):
        super().__init__(in_channels, hidden)
        self.head_est = CoordConv2d(hidden, 7, 1, bias=True)
        self.head_conf = CoordConv2d(hidden, 1, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(x)
        return cwap(self.head_est(x), self.head_conf(x))


def build_model(encoder: str, coordconv: bool, pooling: str, split_head: bool = False) -> nn.Module:
    model = build_coordinet(encoder)
    if split_head and coordconv and pooling == "cwap":
        cfg = ENCODERS[encoder]
        enc_ch = model.pose_decoder.conv1.conv.in_channels - 2
        model.pose_decoder = SplitHeadDecoder(enc_ch, cfg.pose_hidden)
    elif not coordconv or pooling != "cwap":
        cfg = ENCODERS[encoder]
        enc_ch = model.pose_decoder.conv1.conv.in_channels - 2
        model.pose_decoder = PlainConvDecoder(enc_ch, cfg.pose_hidden, coordconv, pooling)
    return model


def unc_head(model) -> nn.Conv2d:
    return model.uncertainty_decoder.head


def count_macs(model: nn.Module, hw: tuple[int, int]) -> dict:
    """Multiply-accumulates of every Conv2d / Linear for one (1,3,H,W) frame (forward hooks)."""
    total = {"conv": 0, "by_part": {}}
    hooks = []

    def hook(name):
        def f(mod, inp, out):
            if isinstance(mod, nn.Conv2d):
                k = mod.kernel_size[0] * mod.kernel_size[1] * (mod.in_channels // mod.groups)
                macs = out.numel() * k
            else:
                macs = out.numel() * mod.in_features
            total["conv"] += macs
            part = name.split(".")[0]
            total["by_part"][part] = total["by_part"].get(part, 0) + macs

        return f

    for name, m in model.named_modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            hooks.append(m.register_forward_hook(hook(name)))
    was = model.training
    model.eval()
    with torch.no_grad():
        model(torch.zeros(1, 3, *hw))
    model.train(was)
    for h in hooks:
        h.remove()
    return {"macs": total["conv"], "by_part": total["by_part"]}


# ---------------------------------------------------------------- loss / metrics


def loss_terms(t, q, t_gt, q_gt) -> torch.Tensor:
    """(N,4): per-axis L1 of normalised translation, geodesic angle (rad)."""
    return torch.cat([(t - t_gt).abs(), geodesic_loss(q, q_gt).unsqueeze(1)], dim=1)


def nll(terms: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    return (terms * torch.exp(-s) + s).sum(dim=1).mean()


def rot_err_rad(q_pred: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    d = np.abs(np.sum(q_pred.astype(np.float64) * q_gt, axis=1))
    d /= np.linalg.norm(q_pred, axis=1) * np.linalg.norm(q_gt, axis=1)
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


class SConvention:
    """Exact affine map s_norm -> exported s (see the module docstring)."""

    def __init__(self, name: str, t_scale: float):
        self.name = name
        ls = math.log(t_scale)
        if name == "variance":
            self.gain = 2.0
            self.bias = np.array([LN2 + 2 * ls] * 3 + [LN2])
        elif name == "paper":
            self.gain = 1.0
            self.bias = np.array([ls] * 3 + [0.0])
        else:
            raise ValueError(name)

    def apply(self, s_norm: np.ndarray) -> np.ndarray:
        return self.gain * s_norm + self.bias

    def sigma(self, s_export: np.ndarray) -> np.ndarray:
        """1-sigma (metres / radians) from the exported s."""
        if self.name == "variance":
            return np.sqrt(np.exp(s_export))
        return np.exp(s_export)  # b, the Laplace scale, taken as the 1-sigma

    def describe(self) -> dict:
        return {
            "name": self.name,
            "s_export": f"{self.gain} * s_norm + bias",
            "gain": self.gain,
            "bias_Tx_Ty_Tz_R": self.bias.tolist(),
            "meaning": (
                "s = ln(sigma^2), sigma^2 = 2 b^2 the variance of the fitted Laplace (m^2, rad^2)"
                if self.name == "variance"
                else "s = ln(b), b = expected |error| (m, rad), the paper's convention"
            ),
        }


@torch.no_grad()
def predict(model, frames_u8: np.ndarray, batch: int = 64, keep_feats: bool = False):
    """(t_norm (N,3), q (N,4), s_norm (N,4)) float64 numpy, eval mode, no augmentation; with
    ``keep_feats`` also the encoder output (N,C,h,w) float32 torch tensor."""
    model.eval()
    ts, qs, ss, fs = [], [], [], []
    for i in range(0, len(frames_u8), batch):
        z = model.encoder(normalise(to_input(frames_u8[i : i + batch])))
        pose = model.pose_decoder(z)
        t, q_raw = pose[:, 0:3], pose[:, 3:7]
        q = q_raw / q_raw.norm(dim=1, keepdim=True).clamp_min(1e-12)  # as CoordiNet.forward
        ts.append(t.double().numpy())
        qs.append(q.double().numpy())
        ss.append(model.uncertainty_decoder(z).double().numpy())
        if keep_feats:
            fs.append(z.contiguous())
    out = (np.concatenate(ts), np.concatenate(qs), np.concatenate(ss))
    return out + (torch.cat(fs),) if keep_feats else out


def metrics(split: Split, t_norm, q, s_norm, offset, scale, conv: SConvention) -> dict:
    t_m = t_norm * scale + offset
    axis_err = t_m - split.t
    terr = np.linalg.norm(axis_err, axis=1)
    rerr = rot_err_rad(q, split.q)
    s_exp = conv.apply(s_norm)
    sig = conv.sigma(s_exp)
    abs_err = np.concatenate([np.abs(axis_err), rerr[:, None]], axis=1)
    b = np.exp(s_norm) * np.array([scale] * 3 + [1.0])  # Laplace scale (m, rad)
    out = {
        "frames": len(split),
        "t_median_m": float(np.median(terr)),
        "t_mean_m": float(np.mean(terr)),
        "r_median_deg": float(np.degrees(np.median(rerr))),
        "r_mean_deg": float(np.degrees(np.mean(rerr))),
        "coverage_1sigma": {a: float(np.mean(abs_err[:, i] <= sig[:, i])) for i, a in enumerate(AXES)},
        "coverage_b": {a: float(np.mean(abs_err[:, i] <= b[:, i])) for i, a in enumerate(AXES)},
        "median_sigma": {a: float(np.median(sig[:, i])) for i, a in enumerate(AXES)},
        "median_abs_err": {a: float(np.median(abs_err[:, i])) for i, a in enumerate(AXES)},
    }
    if split.occluded.any() and (~split.occluded).any():
        ok = ~split.occluded
        out["not_occluded"] = {
            "frames": int(ok.sum()),
            "t_median_m": float(np.median(terr[ok])),
            "r_median_deg": float(np.degrees(np.median(rerr[ok]))),
        }
        out["occluded"] = {
            "frames": int((~ok).sum()),
            "t_median_m": float(np.median(terr[~ok])),
            "r_median_deg": float(np.degrees(np.median(rerr[~ok]))),
            "median_s_export": [float(v) for v in np.median(s_exp[~ok], axis=0)],
        }
    return out


# ---------------------------------------------------------------- export


# Bounds of the exported s = ln sigma^2 per position before pooling (sigma from 1 cm / 0.57 deg to
# 1 km / 1000 rad): the exported graph clips there (a Clip the converter fuses into the head conv),
# so that no frame unlike the training data gets a variance of e^-120 or e^+220.
S_EXPORT_CLIP = (math.log(1e-4), math.log(1e6))


def export_model(model, conv: SConvention) -> nn.Module:
    """A copy whose uncertainty head outputs the exported s (gain and bias folded in, clipped to
    S_EXPORT_CLIP)."""
    m = copy.deepcopy(model).eval().to(memory_format=torch.contiguous_format)
    head = unc_head(m)
    with torch.no_grad():
        head.weight.mul_(conv.gain)
        head.bias.mul_(conv.gain).add_(torch.tensor(conv.bias, dtype=head.bias.dtype))
    m.uncertainty_decoder.s_clip = S_EXPORT_CLIP
    return m


def export_and_check(model, conv: SConvention, path: Path, check_frames: np.ndarray) -> dict:
    """Export (TorchScript, opset 17, as export.py), compare onnxruntime with torch and check
    s_onnx == conv(s_norm)."""
    em = export_model(model, conv)
    x = normalise(to_input(check_frames)).numpy().astype(np.float32)
    export_torchscript(em, torch.from_numpy(x[:1]), path)
    with torch.no_grad():
        ref = [v.numpy() for v in em(torch.from_numpy(x))]
        # The training model with the export clip mapped back through the convention, per
        # channel, so that s_onnx == conv(s_norm) still holds exactly on frames that reach it.
        mc = copy.deepcopy(model).eval()
        lo, hi = S_EXPORT_CLIP
        bias = torch.tensor(conv.bias, dtype=torch.float32).view(1, -1, 1, 1)
        mc.uncertainty_decoder.s_clip = ((lo - bias) / conv.gain, (hi - bias) / conv.gain)
        _, _, s_norm = mc(torch.from_numpy(x))
    got = run_ort(path, x)
    diffs = {k: float(np.abs(a - b).max()) for k, a, b in zip(OUTPUT_NAMES, ref, got)}
    s_expected = conv.apply(s_norm.double().numpy())
    diffs["s_onnx_vs_convention(s_norm)"] = float(np.abs(got[2] - s_expected).max())
    info = onnx_summary(path)
    info["max_abs_diff"] = diffs
    info["check_frames"] = len(x)
    worst = max(diffs.values())
    print(f"  {path.name}: {info['bytes']} bytes, {info['nodes']} nodes; max |torch - ort| "
          + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items()))
    if worst > 1e-3:
        raise RuntimeError(f"{path}: onnxruntime disagrees with torch ({diffs})")
    return info


def plot(history: dict, path: Path) -> None:
    """Two panels: training loss; calibration-split median translation (m) and rotation (deg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ep = history["epoch"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), dpi=100, sharex=True)
    ax1.plot(ep, history["train_loss"], "C0.-", label="train loss (eq. 2, normalised t units)")
    ax1.set_ylabel("train loss")
    ax1.grid(alpha=0.3)
    ax1.set_title("CoordiNet training")
    ev = [(e, t, r) for e, t, r in zip(ep, history["calib_t_median_m"], history["calib_r_median_deg"]) if t is not None]
    ax2.plot([e for e, _, _ in ev], [t for _, t, _ in ev], "C1o-", ms=3, label="calib median t error (m)")
    ax2.set_ylabel("calib median t error (m)", color="C1")
    ax2.tick_params(axis="y", labelcolor="C1")
    ax2.grid(alpha=0.3)
    ax3 = ax2.twinx()
    ax3.plot([e for e, _, _ in ev], [r for _, _, r in ev], "C2s--", ms=3, label="calib median R error (deg)")
    ax3.set_ylabel("calib median R error (deg)", color="C2")
    ax3.tick_params(axis="y", labelcolor="C2")
    ax2.set_xlabel("epoch")
    ax2.xaxis.set_major_locator(MaxNLocator(integer=True))
    qat = history.get("qat")
    if qat and qat["epoch"]:
        last = ep[-1] if ep else 0  # no float epochs with --init-onnx
        qe = [last + e for e in qat["epoch"]]
        ax1.plot(qe, qat["train_loss"], "C3.-", label="QAT fine-tuning loss (int8 simulated)")
        ax2.plot([last] + qe, [qat["start"]["int8_sim"]["t_median_m"]] + qat["calib_t_median_m"], "C3o-", ms=3,
                 label="QAT: calib median t error, int8 simulated (m)")
    if history.get("best_epoch") is not None:
        for ax in (ax1, ax2):
            ax.axvline(history["best_epoch"], color="gray", ls=":", label="kept (best) epoch")
    ax1.legend(loc="upper right", fontsize=8)
    h2, l2 = ax2.get_legend_handles_labels()
    h3, l3 = ax3.get_legend_handles_labels()
    ax2.legend(h2 + h3, l2 + l3, loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ---------------------------------------------------------------- main


def train_epoch(model, opt, train, args, gen, targets, deadline: float, head):
    """One pass over the training split in random batches (the last partial batch dropped, for
    BatchNorm), stopping at ``deadline`` (time.time()). Returns (sum of batch losses x batch size,
    sum of the per-term losses, frames seen, whether the deadline cut it short)."""
    model.train()
    perm = torch.randperm(len(train), generator=gen).numpy()
    tot, tot_terms, seen = 0.0, np.zeros(4), 0
    for b in range(max(1, len(train) // args.batch)):
        if time.time() > deadline:
            return tot, tot_terms, seen, True
        idx = np.sort(perm[b * args.batch : (b + 1) * args.batch])
        x = normalise(augment(to_input(train.frames[idx]), gen, args.aug))
        if args.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        t_gt, q_gt = targets(train, idx)
        t, q, s = model(x)
        terms = loss_terms(t, q, t_gt, q_gt)
        loss = nll(terms, s)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if args.homoscedastic:
            head.weight.grad = None
        tot += float(loss.detach()) * len(idx)
        tot_terms += terms.detach().sum(0).numpy()
        seen += len(idx)
    return tot, tot_terms, seen, False


def load_exported_onnx(model, path: Path, conv: SConvention, hw, check_frames: np.ndarray) -> None:
    """Loads the weights of an ONNX model this script exported (TorchScript exporter, BatchNorm
    folded into the convolutions by it) into ``model``, whose BatchNorms are folded first
    (qat.fold_batchnorm). Convolutions are matched in execution order, each shape checked; the
    uncertainty head's export transform (gain and bias of ``conv``) is undone. Raises
    ``ValueError`` naming the node on a mismatch, or if the loaded model's t and q differ from
    onnxruntime's on ``check_frames`` by more than 1e-4."""
    import onnx
    from onnx import numpy_helper

    from qat import fold_batchnorm

    fold_batchnorm(model)
    graph = onnx.load(path).graph
    inits = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    nodes = [n for n in graph.node if n.op_type == "Conv"]
    order = []
    hooks = [m.register_forward_hook(lambda mod, i, o: order.append(mod)) for m in model.modules()
             if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model.eval()(torch.zeros(1, 3, *hw))
    for h in hooks:
        h.remove()
    if len(order) != len(nodes):
        raise ValueError(f"{path}: {len(nodes)} Conv nodes, the model has {len(order)} convolutions")
    head = unc_head(model)
    with torch.no_grad():
        for mod, node in zip(order, nodes):
            w = inits[node.input[1]]
            b = inits[node.input[2]] if len(node.input) > 2 else np.zeros(w.shape[0], np.float32)
            if tuple(w.shape) != tuple(mod.weight.shape):
                raise ValueError(f"{path}: node {node.name}: weight {w.shape}, the model's {tuple(mod.weight.shape)}")
            if mod is head:
                w, b = w / conv.gain, (b - conv.bias.astype(np.float32)) / conv.gain
            mod.weight.copy_(torch.from_numpy(np.array(w, np.float32)))
            mod.bias = nn.Parameter(torch.from_numpy(np.array(b, np.float32)))
        x = normalise(to_input(check_frames))
        t, q, _ = model.eval()(x)
    got = run_ort(path, x.numpy().astype(np.float32))
    diff = max(float(np.abs(t.numpy() - got[0]).max()), float(np.abs(q.numpy() - got[1]).max()))
    if diff > 1e-4:
        raise ValueError(f"{path}: the loaded model differs from onnxruntime by {diff:.2e} on t, q")
    print(f"loaded {path} ({len(nodes)} convolutions; max |torch - ort| on t, q {diff:.1e})")


def fine_tune_qat(model, args, train, gen, targets, head, deadline: float, evaluate) -> dict:
    """Quantisation-aware fine-tuning (qat.py) of the trained ``model`` in place until
    ``deadline``, keeping the epoch with the lowest int8-simulated calibration median
    (``evaluate()``); leaves the float network with BatchNorm folded (hooks removed) and returns
    what was measured."""
    from qat import QuantAwareModel

    qat = QuantAwareModel(model)
    with torch.no_grad():  # first activation ranges from one batch of training frames
        model.train()
        model(normalise(to_input(train.frames[: args.batch])))
    qat.enabled = False
    start = {"float": evaluate()}
    qat.enabled = True
    start["int8_sim"] = evaluate()
    best = {"err": start["int8_sim"]["t_median_m"], "state": copy.deepcopy(model.state_dict()), "epoch": 0}
    opt = torch.optim.Adam(model.parameters(), lr=args.qat_lr)
    hist = {"epoch": [], "lr": [], "train_loss": [], "calib_t_median_m": [], "calib_r_median_deg": [], "epoch_s": []}
    t0, epoch = time.time(), 0
    while args.qat_epochs == 0 or epoch < args.qat_epochs:
        # --qat-epochs N: the schedule runs over N epochs (deterministic); otherwise over the time left.
        if args.qat_epochs:
            f = epoch / args.qat_epochs
        else:
            f = min(1.0, (time.time() - t0) / max(1e-9, deadline - t0))
        lr = args.qat_lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * f)))
        for g in opt.param_groups:
            g["lr"] = lr
        ep_t0 = time.time()
        tot, _, seen, cut = train_epoch(model, opt, train, args, gen, targets, deadline, head)
        if seen == 0:
            break
        epoch += 1
        m = evaluate()
        if m["t_median_m"] < best["err"]:
            best = {"err": m["t_median_m"], "state": copy.deepcopy(model.state_dict()), "epoch": epoch}
        ep_s = time.time() - ep_t0
        for k, v in (("epoch", epoch), ("lr", lr), ("train_loss", tot / seen), ("calib_t_median_m", m["t_median_m"]),
                     ("calib_r_median_deg", m["r_median_deg"]), ("epoch_s", ep_s)):
            hist[k].append(v)
        print(f"qat   {epoch:4d} lr {lr:.2e} loss {tot / seen:8.4f} | epoch {ep_s:5.1f} s | calib median t (int8 "
              f"simulated) {m['t_median_m']:7.3f} m, R {m['r_median_deg']:6.2f} deg | best {best['err']:.3f} m @ "
              f"{best['epoch']}", flush=True)
        if cut or (args.qat_epochs == 0 and time.time() + ep_s > deadline):
            break
    model.load_state_dict(best["state"])
    end = {"int8_sim": evaluate()}
    qat.enabled = False
    end["float"] = evaluate()
    report = {"lr": args.qat_lr, "epochs": epoch, "best_epoch": best["epoch"], "batchnorm_folded": qat.folded,
              "wall_s": time.time() - t0, "start": start, "end": end, "activation_ranges": qat.ranges(), **hist}
    qat.remove()
    print(f"QAT: {epoch} epochs in {report['wall_s'] / 60:.1f} min, kept epoch {best['epoch']}; calib median t "
          f"float {start['float']['t_median_m']:.3f} -> {end['float']['t_median_m']:.3f} m, int8 simulated "
          f"{start['int8_sim']['t_median_m']:.3f} -> {end['int8_sim']['t_median_m']:.3f} m")
    return report


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=Path, nargs="+", required=True)
    ap.add_argument("--calib", type=Path, nargs="+", required=True)
    ap.add_argument("--test", type=Path, nargs="+", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--encoder", default="tiny", choices=sorted(ENCODERS))
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--lr-min-factor", type=float, default=0.02, help="final lr = lr * this")
    ap.add_argument("--lr-schedule", choices=("cosine", "step"), default="cosine")
    ap.add_argument("--weight-decay", type=float, default=0.0)
    ap.add_argument("--epochs", type=int, default=0,
                    help="epochs of the LR schedule (deterministic); 0: the schedule follows the wall-clock budget")
    ap.add_argument("--max-epochs", type=int, default=1000)
    ap.add_argument("--budget-min", type=float, default=35.0,
                    help="hard wall-clock budget of the training phase (calibration + export come after, ~1 min)")
    ap.add_argument("--patience", type=int, default=25, help="early stopping: evaluations without improvement")
    ap.add_argument("--eval-every", type=int, default=1)
    ap.add_argument("--aug", type=float, default=1.0, help="photometric augmentation strength (0: off)")
    ap.add_argument("--t-scale", type=float, help="override the translation scale (m)")
    ap.add_argument("--qat-min", type=float, default=0.0,
                    help="minutes of quantisation-aware fine-tuning (qat.py) at the end of --budget-min (0: off)")
    ap.add_argument("--qat-lr", type=float, default=2e-4)
    ap.add_argument("--qat-epochs", type=int, default=0,
                    help="run the QAT schedule over this many epochs (deterministic; --qat-min still caps the time; "
                         "0: over the --qat-min minutes)")
    ap.add_argument("--init-onnx", type=Path,
                    help="start from this exported model (its BatchNorm folded) instead of training: with "
                         "--qat-min = --budget-min, QAT of a trained model")
    ap.add_argument("--calib-epochs", type=int, default=10)
    ap.add_argument("--calib-lr", type=float, default=1e-3)
    ap.add_argument("--s-convention", choices=("variance", "paper"), default="variance")
    ap.add_argument("--pooling", choices=("cwap", "gap"), default="cwap", help="ablation: gap = global average pooling")
    ap.add_argument("--no-coordconv", action="store_true", help="ablation: plain conv in the pose decoder")
    ap.add_argument("--homoscedastic", action="store_true",
                    help="ablation: s is 4 learned constants (uncertainty head weight fixed at 0, bias learned)")
    ap.add_argument("--shared-head", dest="split_head", action="store_false",
                    help="one 8-channel head conv (estimates and confidence share an int8 scale)")
    ap.add_argument("--calib-samples", type=int, default=64)
    ap.add_argument("--train-eval-max", type=int, default=1000,
                    help="final train-split metrics on at most this many evenly spaced frames (0: all)")
    ap.add_argument("--no-channels-last", dest="channels_last", action="store_false",
                    help="train in NCHW memory format (default: channels_last, faster on CPU)")
    args = ap.parse_args()

    t_start = time.time()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed + 1)
    args.out.mkdir(parents=True, exist_ok=True)

    train, calib, test = Split("train", args.train), Split("calib", args.calib), Split("test", args.test)
    if not (train.hw == calib.hw == test.hw):
        raise SystemExit(f"frame sizes differ: train {train.hw}, calib {calib.hw}, test {test.hw}")
    hw = train.hw
    print(f"train {len(train)} frames, calib {len(calib)}, test {len(test)}; {hw[0]}x{hw[1]}; "
          f"loaded in {time.time() - t_start:.1f} s")

    offset = train.t.mean(axis=0)
    dev = np.abs(train.t - offset)[:, :2].max()
    scale = float(args.t_scale) if args.t_scale else float(max(1.0, math.ceil(dev)))
    print(f"t_offset {offset.round(3).tolist()} m, t_scale {scale} m (max |x,y - offset| {dev:.2f} m)")
    conv = SConvention(args.s_convention, scale)

    def targets(split: Split, idx):
        t = torch.from_numpy(((split.t[idx] - offset) / scale).astype(np.float32))
        q = torch.from_numpy(split.q[idx].astype(np.float32))
        return t, q

    model = build_model(args.encoder, not args.no_coordconv, args.pooling, args.split_head)
    n_params = count_parameters(model)
    macs = count_macs(model, hw)
    print(f"{args.encoder} (pooling {args.pooling}, coordconv {not args.no_coordconv}, "
          f"homoscedastic {args.homoscedastic}): {n_params} parameters, {macs['macs'] / 1e6:.2f} M MACs/frame")
    if args.channels_last:  # ~18 % faster CPU training; ONNX export uses a contiguous copy
        model = model.to(memory_format=torch.channels_last)
    if args.qat_epochs < 0:
        raise SystemExit(f"--qat-epochs {args.qat_epochs} must be >= 0")
    if args.init_onnx is not None:
        if not 0.0 < args.qat_min <= args.budget_min:
            raise SystemExit(f"--init-onnx: --qat-min {args.qat_min} must be in (0, --budget-min {args.budget_min}]")
        load_exported_onnx(model, args.init_onnx, conv, hw, calib.frames[:16])
        args.epochs, args.max_epochs = 0, 0  # no float training
    elif not 0.0 <= args.qat_min < args.budget_min:
        raise SystemExit(f"--qat-min {args.qat_min} must be in [0, --budget-min {args.budget_min})")
    head = unc_head(model)
    params = list(model.parameters())
    if args.homoscedastic:
        with torch.no_grad():
            head.weight.zero_()
        params = [p for p in params if p is not head.weight]
    opt = torch.optim.Adam(params, lr=args.lr, weight_decay=args.weight_decay)

    budget_s = (args.budget_min - args.qat_min) * 60.0  # the float training's share of the budget
    history = {"epoch": [], "lr": [], "train_loss": [], "train_terms": [], "images_per_s": [],
               "epoch_s": [], "calib_t_median_m": [], "calib_r_median_deg": [], "best_epoch": None}
    best = {"err": math.inf, "state": None, "epoch": None}
    planned = args.epochs if args.epochs > 0 else None
    evals_since_best = 0
    stop_reason = "max_epochs"

    def lr_at(epoch: int) -> float:
        # --epochs N: the schedule runs over N epochs (deterministic). Otherwise over the
        # wall-clock budget: progress = max(epoch / max_epochs, elapsed / budget).
        if planned is not None:
            f = min(1.0, epoch / max(1, planned))
        else:
            f = min(1.0, max(epoch / args.max_epochs, (time.time() - t_start) / budget_s))
        lo = args.lr * args.lr_min_factor
        if args.lr_schedule == "cosine":
            return lo + (args.lr - lo) * 0.5 * (1 + math.cos(math.pi * f))
        return args.lr * (1.0 if f < 0.6 else 0.1 if f < 0.85 else 0.01)

    train_t0 = time.time()
    epoch = 0
    out_of_time = False
    while epoch < (planned or args.max_epochs):
        lr = lr_at(epoch)
        for g in opt.param_groups:
            g["lr"] = lr
        ep_t0 = time.time()
        tot, tot_terms, seen, out_of_time = train_epoch(model, opt, train, args, gen, targets, t_start + budget_s, head)
        train_s = time.time() - ep_t0
        if seen == 0:
            stop_reason = "budget"
            break
        epoch += 1
        ips = seen / train_s
        cal_t = cal_r = None
        if epoch % args.eval_every == 0 or out_of_time:
            tn, qq, sn = predict(model, calib.frames)
            m = metrics(calib, tn, qq, sn, offset, scale, conv)
            cal_t, cal_r = m["t_median_m"], m["r_median_deg"]
            if cal_t < best["err"]:
                best = {"err": cal_t, "state": copy.deepcopy(model.state_dict()), "epoch": epoch}
                evals_since_best = 0
            else:
                evals_since_best += 1
        ep_s = time.time() - ep_t0
        history["epoch"].append(epoch)
        history["lr"].append(lr)
        history["train_loss"].append(tot / seen)
        history["train_terms"].append((tot_terms / seen).tolist())
        history["images_per_s"].append(ips)
        history["epoch_s"].append(ep_s)
        history["calib_t_median_m"].append(cal_t)
        history["calib_r_median_deg"].append(cal_r)
        el = time.time() - t_start
        print(f"epoch {epoch:4d} lr {lr:.2e} loss {tot / seen:8.4f} | {ips:6.1f} img/s train, "
              f"epoch {ep_s:5.1f} s | calib median t "
              + (f"{cal_t:7.3f} m, R {cal_r:6.2f} deg" if cal_t is not None else "   -   ")
              + f" | best {best['err']:.3f} m @ {best['epoch']} | {el / 60:5.1f}/{args.budget_min:g} min", flush=True)
        if out_of_time:
            stop_reason = "budget"
            break
        if evals_since_best >= args.patience:
            stop_reason = "early_stopping"
            break
        if time.time() - t_start + ep_s > budget_s:
            stop_reason = "budget (next epoch would not fit)"
            break
    train_wall = time.time() - train_t0
    if best["state"] is None:  # no complete evaluation happened
        best = {"err": math.nan, "state": copy.deepcopy(model.state_dict()), "epoch": epoch}
    print(f"training stopped ({stop_reason}) after {epoch} epochs, {train_wall / 60:.1f} min; "
          f"best calib median t error {best['err']:.3f} m at epoch {best['epoch']}")
    history["best_epoch"] = best["epoch"]
    model.load_state_dict(best["state"])
    model.eval()
    torch.save(best["state"], args.out / "best.pt")
    if args.qat_min > 0:
        def evaluate_calib() -> dict:
            return metrics(calib, *predict(model, calib.frames), offset, scale, conv)

        history["qat"] = fine_tune_qat(model, args, train, gen, targets, head,
                                       t_start + args.budget_min * 60.0, evaluate_calib)
        model.eval()
        torch.save(model.state_dict(), args.out / "qat.pt")

    # ---- results before calibration (the train split on at most --train-eval-max frames)
    splits = {"train": train.subset(args.train_eval_max), "calib": calib, "test": test}
    preds = {k: predict(model, sp.frames, keep_feats=True) for k, sp in splits.items()}
    res_before = {k: metrics(splits[k], *preds[k][:3], offset, scale, conv) for k in splits}

    rng = np.random.default_rng(args.seed + 2)
    check_idx = np.sort(rng.choice(len(test), size=min(8, len(test)), replace=False))
    exports = {"uncalibrated": export_and_check(model, conv, args.out / "model_uncalibrated.onnx", test.frames[check_idx])}

    # ---- calibration (section 3.3): only the uncertainty decoder learns, on the calibration split
    # Everything stays in eval mode (BatchNorm running statistics frozen), so the encoder
    # features and the pose losses are fixed: computed once (above).
    cal_t0 = time.time()
    t_c, q_c, _, feats = preds["calib"]
    t_gt, q_gt = targets(calib, np.arange(len(calib)))
    with torch.no_grad():
        terms_all = loss_terms(torch.from_numpy(t_c).float(), torch.from_numpy(q_c).float(), t_gt, q_gt)
    unc = model.uncertainty_decoder
    for p in model.parameters():
        p.requires_grad_(False)
    cal_params = [head.bias] if args.homoscedastic else list(unc.parameters())
    for p in cal_params:
        p.requires_grad_(True)
    copt = torch.optim.Adam(cal_params, lr=args.calib_lr)
    cgen = torch.Generator().manual_seed(args.seed + 3)
    calib_hist = []
    with torch.no_grad():
        calib_hist.append(float(nll(terms_all, unc(feats))))
    for ce in range(args.calib_epochs):
        perm = torch.randperm(len(calib), generator=cgen)
        for b in range(0, len(calib), args.batch):
            idx = perm[b : b + args.batch]
            loss = nll(terms_all[idx], unc(feats[idx]))
            copt.zero_grad(set_to_none=True)
            loss.backward()
            copt.step()
        with torch.no_grad():
            calib_hist.append(float(nll(terms_all, unc(feats))))
    for p in model.parameters():
        p.requires_grad_(True)
    print(f"calibration: {args.calib_epochs} epochs on {len(calib)} frames, calib NLL "
          f"{calib_hist[0]:.4f} -> {calib_hist[-1]:.4f} ({time.time() - cal_t0:.1f} s)")
    torch.save(model.state_dict(), args.out / "calibrated.pt")

    model.eval()
    with torch.no_grad():  # the pose is unchanged; only s is recomputed from the kept features
        s_after = {k: torch.cat([unc(f) for f in preds[k][3].split(256)]).double().numpy() for k in splits}
    res_after = {k: metrics(splits[k], preds[k][0], preds[k][1], s_after[k], offset, scale, conv) for k in splits}
    exports["calibrated"] = export_and_check(model, conv, args.out / "model.onnx", test.frames[check_idx])

    # ---- int8 calibration samples (normalised training frames, no augmentation)
    sidx = np.sort(rng.choice(len(train), size=min(args.calib_samples, len(train)), replace=False))
    samples = normalise(to_input(train.frames[sidx])).numpy().astype(np.float32)
    np.save(args.out / "calib_samples.npy", samples)

    plot(history, args.out / "loss.png")

    for k in splits:
        b, a = res_before[k], res_after[k]
        print(f"{k:5s}: t median {a['t_median_m']:.3f} m mean {a['t_mean_m']:.3f} m, R median "
              f"{a['r_median_deg']:.2f} deg mean {a['r_mean_deg']:.2f} deg | 1-sigma coverage before -> after: "
              + ", ".join(f"{ax} {b['coverage_1sigma'][ax]:.2f}->{a['coverage_1sigma'][ax]:.2f}" for ax in AXES))

    import onnx
    import onnxruntime

    report = {
        "seed": args.seed,
        "command": " ".join(shlex.quote(a) for a in [sys.executable] + sys.argv),
        "args": {k: (str(v) if isinstance(v, Path) else [str(p) for p in v] if isinstance(v, list) else v)
                 for k, v in vars(args).items()},
        "versions": {"python": platform.python_version(), "torch": torch.__version__, "onnx": onnx.__version__,
                     "onnxruntime": onnxruntime.__version__, "numpy": np.__version__},
        "wall_time_s": {"total": time.time() - t_start, "training": train_wall},
        "model": {"encoder": args.encoder, "input_hw": list(hw), "parameters": n_params,
                  "macs_per_frame": macs["macs"], "macs_by_part": macs["by_part"],
                  "pooling": args.pooling, "coordconv": not args.no_coordconv,
                  "homoscedastic": args.homoscedastic},
        "input_normalisation": {"pixel": "x / 255", "mean": [MEAN] * 3, "std": [STD] * 3, "layout": "RGB"},
        "normalisation": {"t_offset": offset.tolist(), "t_scale": [scale] * 3,
                          "t": "ONNX t output is normalised: t_metres = t * t_scale + t_offset"},
        "uncertainty": conv.describe(),
        "onnx_outputs": OUTPUT_NAMES,
        "epochs": epoch,
        "lr_schedule_over": f"{planned} epochs" if planned else "wall-clock budget",
        "stop_reason": stop_reason,
        "best_epoch": best["epoch"],
        "best_calib_t_median_m": best["err"],
        "history": history,
        "calibration": {"epochs": args.calib_epochs, "lr": args.calib_lr, "frames": len(calib),
                        "trained": "uncertainty_decoder.head.bias" if args.homoscedastic else "uncertainty_decoder",
                        "nll_per_epoch": calib_hist},
        "splits": {"train": train.describe(), "calib": calib.describe(), "test": test.describe(),
                   "train_metrics_frames": len(splits["train"])},
        "results_uncalibrated": res_before,
        "results": res_after,
        "exports": exports,
        "onnx_check_test_frames": check_idx.tolist(),
        "calib_samples": {"file": "calib_samples.npy", "train_frames": sidx.tolist(), "shape": list(samples.shape)},
    }
    (args.out / "train.json").write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out}/model.onnx, model_uncalibrated.onnx, train.json, loss.png, calib_samples.npy "
          f"({(time.time() - t_start) / 60:.1f} min total)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
