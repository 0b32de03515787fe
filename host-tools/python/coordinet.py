"""Reference CoordiNet in PyTorch (Moreau et al., "CoordiNet: uncertainty-aware pose
regressor for reliable vehicle localization", section 3).

Architecture (``CoordiNet``)::

    image (N,3,H,W) -> encoder -> latent (N,C,h,w)
        pose decoder:        CoordConv3x3-BN-ReLU -> CoordConv3x3-BN-ReLU -> CoordConv1x1 (8 ch)
                             channels 0..2 = per-location translation, 3..6 = per-location
                             quaternion (x,y,z,w), 7 = confidence logit
                             CWAP: w = softmax over the h*w positions of channel 7,
                             pose = sum_{positions} w * channels 0..6
        uncertainty decoder: Conv3x3-BN-ReLU -> Conv1x1 (4 ch) -> global average pooling
                             -> s = log sigma^2 for (Tx, Ty, Tz, R)
    outputs: t = pose[0:3]; q = pose[3:7] / ||pose[3:7]|| (scalar LAST x,y,z,w); s.

CoordConv: the input is concatenated with two coordinate channels (channel C = x, the column
coordinate ``linspace(-1, 1, W)``; channel C+1 = y, the row coordinate ``linspace(-1, 1, H)``),
built from the runtime shape with ``torch.linspace`` / ``expand`` / ``cat`` -- the ordinary way,
so the exported ONNX contains the shape arithmetic (Shape/Gather/Range/Expand/Concat...) that a
converter has to constant-fold.

Encoders: torchvision ``resnet18``, ``resnet34``, ``mobilenet_v2``, ``mobilenet_v3_small``,
``efficientnet_b0``, ``efficientnet_b3`` (random init, ``weights=None``: no download), ``tiny``: a
small custom encoder of conv/BN/ReLU, depthwise-separable, residual and squeeze-excitation blocks
for MCUs, and ``micro_hs_<form>``: a very small MobileNetV3-style encoder (hard-swish activations,
squeeze-excitation with a hard-sigmoid gate) whose hard-swish / hard-sigmoid are written in one of
the forms of ``HARDSWISH_FORMS`` (converter test fixtures).

Loss (``heteroscedastic_loss``): L = sum_i L_i exp(-s_i) + s_i over i in (Tx, Ty, Tz, R), with
L_Tx, L_Ty, L_Tz the per-axis L1 errors and L_R the geodesic angle
acos((tr(M_pred M_gt^T) - 1) / 2), averaged over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "ENCODERS",
    "HARDSWISH_FORMS",
    "CoordConv2d",
    "MicroHardSwishEncoder",
    "CoordiNet",
    "TinyEncoder",
    "build_coordinet",
    "count_parameters",
    "cwap",
    "geodesic_loss",
    "heteroscedastic_loss",
    "quat_to_matrix",
]


class CoordConv2d(nn.Module):
    """Conv2d over ``cat([x, xx, yy], dim=1)``: two extra coordinate channels in [-1, 1]."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, bias: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(
            in_channels + 2, out_channels, kernel_size, padding=kernel_size // 2, bias=bias
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, _, h, w = x.shape
        # The explicit .to(x.dtype) matters: without it the TorchScript ONNX exporter (torch 2.15)
        # folds linspace into a float64 constant and casts the features to double before the
        # Concat, which onnxruntime then rejects (no double Conv).
        xs = torch.linspace(-1.0, 1.0, w, device=x.device).to(x.dtype)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device).to(x.dtype)
        xx = xs.view(1, 1, 1, w).expand(n, 1, h, w)
        yy = ys.view(1, 1, h, 1).expand(n, 1, h, w)
        return self.conv(torch.cat([x, xx, yy], dim=1))


def cwap(values: torch.Tensor, confidence_logits: torch.Tensor) -> torch.Tensor:
    """Confidence-weighted average pooling.

    ``values`` (N,K,h,w), ``confidence_logits`` (N,1,h,w) -> (N,K): softmax of the logits over
    the flattened h*w positions, multiply, sum over positions.
    """
    n, k, h, w = values.shape
    weights = torch.softmax(confidence_logits.reshape(n, 1, h * w), dim=2)
    return (values.reshape(n, k, h * w) * weights).sum(dim=2)


class PoseDecoderLayers(nn.Module):
    """The two 3x3 CoordConv + BatchNorm + ReLU layers the pose decoders start with (attributes
    conv1, bn1, conv2, bn2); a subclass adds the head."""

    def __init__(self, in_channels: int, hidden: int):
        super().__init__()
        self.conv1 = CoordConv2d(in_channels, hidden, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(hidden)
        self.conv2 = CoordConv2d(hidden, hidden, 3, bias=False)
        self.bn2 = nn.BatchNorm2d(hidden)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(x)))


class PoseDecoder(PoseDecoderLayers):
    """CoordConv layers ending in 7 per-location estimates + 1 confidence channel, then CWAP."""

    def __init__(self, in_channels: int, hidden: int):
        super().__init__(in_channels, hidden)
        self.head = CoordConv2d(hidden, 8, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.head(self.features(x))
        return cwap(x[:, 0:7], x[:, 7:8])  # (N, 7): t(3), q_raw(4)


class UncertaintyDecoder(nn.Module):
    """Conv layers + global average pooling -> s = log sigma^2 for Tx, Ty, Tz, R."""

    def __init__(self, in_channels: int, hidden: int):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, hidden, 3, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(hidden)
        self.head = nn.Conv2d(hidden, 4, 1, bias=True)
        # (lo, hi) bounds of the per-position s before pooling, set for export only (train.py):
        # a linear head extrapolates to absurd variances on frames unlike its training data.
        self.s_clip = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.head(F.relu(self.bn1(self.conv1(x))))
        if self.s_clip is not None:
            x = x.clamp(*self.s_clip)
        return x.mean(dim=(2, 3))  # (N, 4)


# ---------------------------------------------------------------- tiny MCU encoder


class SqueezeExcitation(nn.Module):
    """GAP -> 1x1 conv -> ReLU -> 1x1 conv -> sigmoid -> channel-wise multiply."""

    def __init__(self, channels: int, squeeze: int):
        super().__init__()
        self.fc1 = nn.Conv2d(channels, squeeze, 1)
        self.fc2 = nn.Conv2d(squeeze, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = F.adaptive_avg_pool2d(x, 1)
        s = torch.sigmoid(self.fc2(F.relu(self.fc1(s))))
        return x * s


class DepthwiseSeparable(nn.Module):
    """dw3x3-BN-ReLU -> [SE] -> pw1x1-BN, + identity if shapes match, then ReLU."""

    def __init__(self, cin: int, cout: int, stride: int, se: bool):
        super().__init__()
        self.dw = nn.Conv2d(cin, cin, 3, stride=stride, padding=1, groups=cin, bias=False)
        self.bn_dw = nn.BatchNorm2d(cin)
        self.se = SqueezeExcitation(cin, max(4, cin // 4)) if se else nn.Identity()
        self.pw = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn_pw = nn.BatchNorm2d(cout)
        self.residual = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn_dw(self.dw(x)))
        y = self.se(y)
        y = self.bn_pw(self.pw(y))
        if self.residual:
            y = y + x
        return F.relu(y)


class TinyEncoder(nn.Module):
    """Small MCU encoder, output stride 8: stem conv3x3/2 then depthwise-separable blocks."""

    out_channels = 128

    def __init__(self):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, 16, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(16), nn.ReLU()
        )
        self.blocks = nn.Sequential(
            DepthwiseSeparable(16, 16, 1, se=False),
            DepthwiseSeparable(16, 32, 2, se=False),
            DepthwiseSeparable(32, 32, 1, se=True),
            DepthwiseSeparable(32, 64, 2, se=False),
            DepthwiseSeparable(64, 64, 1, se=True),
            DepthwiseSeparable(64, 128, 1, se=False),
            DepthwiseSeparable(128, 128, 1, se=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(self.stem(x))


# ---------------------------------------------------------------- micro hard-swish encoder

# How the micro encoder writes hard-swish (x * relu6(x + 3) / 6) and the SE's hard-sigmoid gate
# (relu6(x + 3) / 6): each form exports to a different ONNX pattern the converter must recognise.
HARDSWISH_FORMS = {
    # nn.Hardswish / nn.Hardsigmoid modules: ONNX HardSwish / HardSigmoid(alpha 1/6, beta 0.5).
    "module": (nn.functional.hardswish, nn.functional.hardsigmoid),
    # x * F.hardsigmoid(x): Mul(x, HardSigmoid(x)).
    "hardsigmoid": (lambda x: x * F.hardsigmoid(x), F.hardsigmoid),
    # x * F.relu6(x + 3) / 6: Div(Mul(x, Clip(Add(x, 3), 0, 6)), 6).
    "relu6_div": (lambda x: x * F.relu6(x + 3.0) / 6.0, lambda x: F.relu6(x + 3.0) / 6.0),
    # x * (F.relu6(x + 3) * (1/6)): Mul(x, Mul(Clip(Add(x, 3), 0, 6), 1/6)).
    "relu6_mul": (lambda x: x * (F.relu6(x + 3.0) * (1.0 / 6.0)), lambda x: F.relu6(x + 3.0) * (1.0 / 6.0)),
}


class _Act(nn.Module):
    def __init__(self, fn):
        super().__init__()
        self.fn = fn

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fn(x)


class HardSqueezeExcitation(nn.Module):
    """MobileNetV3 SE: GAP -> 1x1 conv -> ReLU -> 1x1 conv -> hard-sigmoid -> channel multiply."""

    def __init__(self, channels: int, squeeze: int, gate):
        super().__init__()
        self.fc1 = nn.Conv2d(channels, squeeze, 1)
        self.fc2 = nn.Conv2d(squeeze, channels, 1)
        self.gate = _Act(gate)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = F.adaptive_avg_pool2d(x, 1)
        return x * self.gate(self.fc2(F.relu(self.fc1(s))))


class _InvertedResidual(nn.Module):
    """[pw expand-BN-hswish] -> dw3x3-BN-hswish -> SE -> pw-BN, + identity when shapes match."""

    def __init__(self, cin: int, hidden: int, cout: int, stride: int, act, gate):
        super().__init__()
        layers: list[nn.Module] = []
        if hidden != cin:
            layers += [nn.Conv2d(cin, hidden, 1, bias=False), nn.BatchNorm2d(hidden), _Act(act)]
        layers += [
            nn.Conv2d(hidden, hidden, 3, stride=stride, padding=1, groups=hidden, bias=False),
            nn.BatchNorm2d(hidden),
            _Act(act),
            HardSqueezeExcitation(hidden, max(4, hidden // 4), gate),
            nn.Conv2d(hidden, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        ]
        self.body = nn.Sequential(*layers)
        self.residual = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.body(x)
        return y + x if self.residual else y


class MicroHardSwishEncoder(nn.Module):
    """MobileNetV3-style encoder, output stride 8, 32 channels; hard-swish written as ``form``."""

    out_channels = 32

    def __init__(self, form: str = "module"):
        super().__init__()
        act, gate = HARDSWISH_FORMS[form]
        self.stem = nn.Sequential(
            nn.Conv2d(3, 16, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(16), _Act(act)
        )
        self.blocks = nn.Sequential(
            _InvertedResidual(16, 16, 24, 2, act, gate),
            _InvertedResidual(24, 48, 32, 2, act, gate),
            _InvertedResidual(32, 64, 32, 1, act, gate),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(self.stem(x))


# ---------------------------------------------------------------- torchvision encoders


def _torchvision_encoder(name: str) -> tuple[nn.Module, int]:
    import torchvision.models as tvm

    if name in ("resnet18", "resnet34"):
        net = getattr(tvm, name)(weights=None)
        body = nn.Sequential(
            net.conv1, net.bn1, net.relu, net.maxpool, net.layer1, net.layer2, net.layer3, net.layer4
        )
        return body, 512
    if name == "mobilenet_v2":
        return tvm.mobilenet_v2(weights=None).features, 1280
    if name == "mobilenet_v3_small":
        return tvm.mobilenet_v3_small(weights=None).features, 576
    if name == "efficientnet_b0":
        return tvm.efficientnet_b0(weights=None).features, 1280
    if name == "efficientnet_b3":
        return tvm.efficientnet_b3(weights=None).features, 1536
    raise ValueError(f"unknown encoder {name!r}")


@dataclass(frozen=True)
class EncoderConfig:
    """Default input size (H, W) and decoder widths for one encoder."""

    input_hw: tuple[int, int]
    pose_hidden: int
    unc_hidden: int


ENCODERS: dict[str, EncoderConfig] = {
    "tiny": EncoderConfig((64, 112), 80, 32),
    "resnet18": EncoderConfig((128, 224), 128, 64),
    "resnet34": EncoderConfig((256, 455), 128, 64),
    "mobilenet_v2": EncoderConfig((96, 160), 128, 64),
    "mobilenet_v3_small": EncoderConfig((128, 224), 128, 64),
    "efficientnet_b0": EncoderConfig((128, 224), 128, 64),
    "efficientnet_b3": EncoderConfig((128, 224), 128, 64),
    **{f"micro_hs_{form}": EncoderConfig((32, 64), 24, 16) for form in HARDSWISH_FORMS},
}


class CoordiNet(nn.Module):
    """Encoder + CoordConv/CWAP pose decoder + GAP uncertainty decoder.

    ``forward(image) -> (t, q, s)``: t (N,3), q (N,4) unit scalar-last, s (N,4) log-variances.
    """

    def __init__(self, encoder: nn.Module, enc_channels: int, pose_hidden: int, unc_hidden: int):
        super().__init__()
        self.encoder = encoder
        self.pose_decoder = PoseDecoder(enc_channels, pose_hidden)
        self.uncertainty_decoder = UncertaintyDecoder(enc_channels, unc_hidden)

    def forward_raw(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(pose before quaternion normalisation (N,7), s (N,4))."""
        z = self.encoder(image)
        return self.pose_decoder(z), self.uncertainty_decoder(z)

    def forward(self, image: torch.Tensor):
        pose, s = self.forward_raw(image)
        t = pose[:, 0:3]
        q_raw = pose[:, 3:7]
        q = q_raw / q_raw.norm(dim=1, keepdim=True).clamp_min(1e-12)
        return t, q, s


def build_coordinet(encoder: str = "tiny") -> CoordiNet:
    """A randomly initialised CoordiNet with the named encoder (see ``ENCODERS``)."""
    cfg = ENCODERS[encoder]
    if encoder == "tiny":
        enc, ch = TinyEncoder(), TinyEncoder.out_channels
    elif encoder.startswith("micro_hs_"):
        enc = MicroHardSwishEncoder(encoder.removeprefix("micro_hs_"))
        ch = MicroHardSwishEncoder.out_channels
    else:
        enc, ch = _torchvision_encoder(encoder)
    return CoordiNet(enc, ch, cfg.pose_hidden, cfg.unc_hidden)


# ---------------------------------------------------------------- loss


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(N,4) unit quaternions (x,y,z,w) -> (N,3,3) rotation matrices."""
    x, y, z, w = q.unbind(dim=1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=1,
    )  # fmt: skip
    return m.reshape(-1, 3, 3)


def geodesic_loss(q_pred: torch.Tensor, q_gt: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Per-sample geodesic angle acos((tr(M_pred M_gt^T) - 1) / 2) in radians, (N,).

    The cosine is clamped to [-1 + eps, 1 - eps] so the gradient of acos stays finite.
    """
    m = quat_to_matrix(q_pred) @ quat_to_matrix(q_gt).transpose(1, 2)
    cos = (m.diagonal(dim1=1, dim2=2).sum(dim=1) - 1.0) / 2.0
    return torch.acos(cos.clamp(-1.0 + eps, 1.0 - eps))


def heteroscedastic_loss(
    t: torch.Tensor, q: torch.Tensor, s: torch.Tensor, t_gt: torch.Tensor, q_gt: torch.Tensor
) -> torch.Tensor:
    """sum_i L_i exp(-s_i) + s_i, i in (Tx, Ty, Tz, R), averaged over the batch."""
    losses = torch.cat([(t - t_gt).abs(), geodesic_loss(q, q_gt).unsqueeze(1)], dim=1)  # (N,4)
    return (losses * torch.exp(-s) + s).sum(dim=1).mean()


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
