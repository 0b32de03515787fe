"""Quantisation-aware fine-tuning (QAT) that simulates the int8 blob ``coordinet export`` makes.

Post-training int8 of the sample model cost +24 % median translation error on the held-out drive
(README, issue F): every per-tensor int8 activation adds a little noise and the pose decoder's
CoordConv features add up the most. QAT fine-tunes the trained float network with that noise in
the forward pass (straight-through gradients), so that it learns weights whose int8 rounding
costs less. The float weights are what gets exported: the converter then quantises them itself,
with its own calibrated activation ranges, exactly as for a network trained without QAT.

What is simulated, matching ``coordinet inspect`` of the converted tiny encoder:

* BatchNorm is folded into the convolution before fine-tuning (frozen statistics, as the
  converter folds it), so weights are quantised as the blob stores them: symmetric int8 per output
  channel, ``scale = max|w| / 127``. A CoordConv's two coordinate channels are not quantised (the
  converter turns them into an exact per-position int32 bias).
* Activations: per-tensor asymmetric int8 (``scale = (hi - lo) / 255`` over ``[min(lo, 0),
  max(hi, 0)]``) at every int8 tensor of the blob the model has: after each conv with its fused
  ReLU, after each residual ``Add + ReLU`` (the block output) and after each squeeze-excitation
  ``Mul``. The range of each point is an exponential moving average of the batch min/max in
  training and frozen in evaluation.
* The pose heads (the two 1x1 CoordConvs feeding CWAP) stay in float, as the converter keeps them.

Only the MCU encoders of ``coordinet.py`` (``tiny``) and the decoders of ``train.py`` are known
here: ``QuantAwareModel`` raises ``ValueError`` naming the module it cannot place.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils import parametrize

from coordinet import CoordConv2d, DepthwiseSeparable, SqueezeExcitation

__all__ = ["QuantAwareModel", "fold_batchnorm"]

# BatchNorm attribute -> the convolution attribute it follows, in the modules of coordinet.py /
# train.py (Sequential stems are handled by position).
_BN_TO_CONV = {"bn_dw": "dw", "bn_pw": "pw", "bn1": "conv1", "bn2": "conv2"}


def _plain_conv(m: nn.Module) -> nn.Conv2d:
    return m.conv if isinstance(m, CoordConv2d) else m


def _fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> None:
    with torch.no_grad():
        k = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        b = bn.bias - bn.running_mean * k
        if conv.bias is not None:
            b = b + conv.bias * k
        conv.weight.mul_(k.view(-1, 1, 1, 1))
        conv.bias = nn.Parameter(b.clone())


def fold_batchnorm(model: nn.Module) -> int:
    """Folds every BatchNorm2d into the convolution before it (running statistics) and replaces
    it by ``nn.Identity``. Returns the number folded; raises ``ValueError`` for a BatchNorm whose
    convolution it cannot find."""
    folded = 0
    for parent_name, parent in list(model.named_modules()):
        for name, child in list(parent.named_children()):
            if not isinstance(child, nn.BatchNorm2d):
                continue
            if isinstance(parent, nn.Sequential):
                conv = parent[int(name) - 1] if int(name) > 0 else None
            else:
                conv = getattr(parent, _BN_TO_CONV.get(name, ""), None)
            conv = _plain_conv(conv) if conv is not None else None
            if not isinstance(conv, nn.Conv2d) or conv.out_channels != child.num_features:
                raise ValueError(f"QAT: no convolution found before BatchNorm {parent_name}.{name}")
            _fold(conv, child)
            setattr(parent, name, nn.Identity())
            folded += 1
    return folded


class _Switch:
    """Shared on/off state of every fake-quantisation point of one model."""

    def __init__(self) -> None:
        self.enabled = True


class _WeightFakeQuant(nn.Module):
    """Parametrisation: symmetric int8 per output channel over the first ``real_in`` input
    channels; the remaining (coordinate) channels pass through."""

    def __init__(self, switch: _Switch, real_in: int):
        super().__init__()
        self.switch = switch
        self.real_in = real_in

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        if not self.switch.enabled:
            return w
        real = w[:, : self.real_in]
        scale = (real.detach().abs().amax(dim=(1, 2, 3)) / 127.0).clamp_min(1e-12).float()
        zero = torch.zeros(w.shape[0], dtype=torch.int32)
        q = torch.fake_quantize_per_channel_affine(real, scale, zero, 0, -127, 127)
        return q if self.real_in == w.shape[1] else torch.cat([q, w[:, self.real_in :]], dim=1)


class _ActFakeQuant:
    """Per-tensor asymmetric int8 on a module's output (optionally after a ReLU the forward code
    applies next: ``relu(relu(x)) == relu(x)``, so applying it here is exact)."""

    def __init__(self, switch: _Switch, relu: bool, momentum: float):
        self.switch = switch
        self.relu = relu
        self.momentum = momentum
        self.lo: float | None = None
        self.hi: float | None = None

    def __call__(self, module: nn.Module, inputs, y: torch.Tensor) -> torch.Tensor:
        if self.relu:
            y = F.relu(y)
        if not self.switch.enabled:
            return y
        if module.training or self.lo is None:
            lo, hi = float(y.detach().min()), float(y.detach().max())
            if self.lo is None:
                self.lo, self.hi = lo, hi
            else:
                self.lo += self.momentum * (lo - self.lo)
                self.hi += self.momentum * (hi - self.hi)
        lo, hi = min(self.lo, 0.0), max(self.hi, 0.0)
        scale = max(hi - lo, 1e-8) / 255.0
        zp = int(min(127, max(-128, round(-128 - lo / scale))))
        return torch.fake_quantize_per_tensor_affine(y, scale, zp, -128, 127)


class QuantAwareModel:
    """Attaches the int8 simulation to ``model`` in place (folding its BatchNorms first).

    ``enabled`` switches the simulation off and on (the float network in between); ``remove()``
    takes every hook and parametrisation away and leaves the float weights."""

    def __init__(self, model: nn.Module, momentum: float = 0.02):
        self.model = model
        self.switch = _Switch()
        self._check_encoder(model)
        self.folded = fold_batchnorm(model)
        self.handles = []
        self.parametrized: list[nn.Conv2d] = []
        self.points: dict[str, _ActFakeQuant] = {}
        float_heads = self._float_heads(model)
        coord_convs = {m.conv for m in model.modules() if isinstance(m, CoordConv2d)}
        for m in model.modules():
            if isinstance(m, nn.Conv2d) and m not in float_heads:
                # A CoordConv's last two input channels are its coordinates.
                self._weights(m, m.in_channels - 2 if m in coord_convs else m.in_channels)
        self._activations(model, float_heads, momentum)

    @staticmethod
    def _check_encoder(model: nn.Module) -> None:
        known = (type(model.encoder), nn.Sequential, DepthwiseSeparable, SqueezeExcitation, nn.Conv2d,
                 nn.BatchNorm2d, nn.Identity, nn.ReLU)
        for n, m in model.encoder.named_modules():
            if not isinstance(m, known):
                raise ValueError(f"QAT: encoder.{n} ({type(m).__name__}) has no int8 simulation here")

    @staticmethod
    def _float_heads(model: nn.Module) -> set:
        dec = model.pose_decoder
        heads = [getattr(dec, n) for n in ("head_est", "head_conf", "head") if hasattr(dec, n)]
        return {_plain_conv(h) for h in heads}

    def _weights(self, conv: nn.Conv2d, real_in: int) -> None:
        parametrize.register_parametrization(conv, "weight", _WeightFakeQuant(self.switch, real_in))
        self.parametrized.append(conv)

    def _point(self, name: str, module: nn.Module, relu: bool, momentum: float) -> None:
        fq = _ActFakeQuant(self.switch, relu, momentum)
        self.points[name] = fq
        self.handles.append(module.register_forward_hook(fq))

    def _activations(self, model: nn.Module, float_heads: set, momentum: float) -> None:
        stem = model.encoder.stem
        if not isinstance(stem, nn.Sequential) or not isinstance(stem[-1], nn.ReLU):
            raise ValueError("QAT: the encoder has no conv-BN-ReLU stem (only the tiny encoder is supported)")
        self._point("encoder.stem", stem[0], True, momentum)
        for name, m in model.named_modules():
            if isinstance(m, DepthwiseSeparable):
                self._point(f"{name}.dw", m.dw, True, momentum)
                if m.residual:  # otherwise the ReLU is fused into the pw conv: the block output
                    self._point(f"{name}.pw", m.pw, False, momentum)
                self._point(name, m, False, momentum)
            elif isinstance(m, SqueezeExcitation):
                self._point(f"{name}.fc1", m.fc1, True, momentum)
                self._point(name, m, False, momentum)
        for dec_name in ("pose_decoder", "uncertainty_decoder"):
            dec = getattr(model, dec_name)
            for conv_name in ("conv1", "conv2"):
                conv = getattr(dec, conv_name, None)
                if conv is not None and _plain_conv(conv) not in float_heads:
                    self._point(f"{dec_name}.{conv_name}", _plain_conv(conv), True, momentum)

    @property
    def enabled(self) -> bool:
        return self.switch.enabled

    @enabled.setter
    def enabled(self, on: bool) -> None:
        self.switch.enabled = on

    def ranges(self) -> dict:
        """The activation ranges learned so far, by point."""
        return {k: [p.lo, p.hi] for k, p in self.points.items()}

    def remove(self) -> None:
        for h in self.handles:
            h.remove()
        for conv in self.parametrized:
            parametrize.remove_parametrizations(conv, "weight", leave_parametrized=False)
        self.handles, self.parametrized = [], []
