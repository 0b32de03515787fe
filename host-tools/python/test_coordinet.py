"""Unit tests of the reference CoordiNet pieces.

Run: /work/venv/bin/python -m unittest discover -s host-tools/python -p 'test_*.py'
"""

from __future__ import annotations

import math
import sys
import unittest
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from coordinet import (  # noqa: E402
    CoordConv2d,
    build_coordinet,
    count_parameters,
    cwap,
    geodesic_loss,
    heteroscedastic_loss,
    quat_to_matrix,
)


class CoordConvTest(unittest.TestCase):
    def test_coordinate_channels(self):
        cc = CoordConv2d(1, 1, 1)
        seen = {}
        cc.conv.register_forward_hook(lambda m, inp, out: seen.setdefault("x", inp[0]))
        cc(torch.zeros(2, 1, 3, 5))
        x = seen["x"]
        self.assertEqual(tuple(x.shape), (2, 3, 3, 5))
        torch.testing.assert_close(x[1, 1, 2], torch.linspace(-1, 1, 5))  # column coordinate
        torch.testing.assert_close(x[1, 2, :, 4], torch.linspace(-1, 1, 3))  # row coordinate


class CwapTest(unittest.TestCase):
    def test_matches_explicit_weighted_mean(self):
        g = torch.Generator().manual_seed(0)
        v = torch.randn(2, 7, 3, 4, generator=g)
        c = torch.randn(2, 1, 3, 4, generator=g)
        w = torch.exp(c) / torch.exp(c).sum(dim=(2, 3), keepdim=True)
        torch.testing.assert_close(cwap(v, c), (v * w).sum(dim=(2, 3)))

    def test_constant_confidence_is_average_pooling(self):
        v = torch.randn(1, 7, 4, 6)
        torch.testing.assert_close(cwap(v, torch.zeros(1, 1, 4, 6)), v.mean(dim=(2, 3)))


class LossTest(unittest.TestCase):
    def test_quat_to_matrix_matches_scipy(self):
        from scipy.spatial.transform import Rotation

        r = Rotation.random(16, rng=np.random.default_rng(1))
        q = torch.from_numpy(r.as_quat()).to(torch.float64)
        np.testing.assert_allclose(quat_to_matrix(q).numpy(), r.as_matrix(), atol=1e-12)

    def test_geodesic_matches_scipy_magnitude(self):
        from scipy.spatial.transform import Rotation

        rng = np.random.default_rng(2)
        a, b = Rotation.random(32, rng=rng), Rotation.random(32, rng=rng)
        got = geodesic_loss(
            torch.from_numpy(a.as_quat()), torch.from_numpy(b.as_quat()), eps=0.0
        ).numpy()
        np.testing.assert_allclose(got, (a.inv() * b).magnitude(), atol=1e-6)
        # sign of the quaternion does not matter
        got_neg = geodesic_loss(
            torch.from_numpy(-a.as_quat()), torch.from_numpy(b.as_quat()), eps=0.0
        ).numpy()
        np.testing.assert_allclose(got_neg, got, atol=1e-9)

    def test_heteroscedastic_formula(self):
        t = torch.tensor([[1.0, 2.0, 3.0]])
        t_gt = torch.tensor([[0.0, 0.0, 0.0]])
        q = torch.tensor([[0.0, 0.0, math.sin(0.25), math.cos(0.25)]])  # 0.5 rad about z
        q_gt = torch.tensor([[0.0, 0.0, 0.0, 1.0]])
        s = torch.tensor([[0.0, math.log(2.0), -1.0, 0.5]])
        expected = 1.0 + (2.0 / 2.0 + math.log(2.0)) + (3.0 * math.e - 1.0) + (
            0.5 * math.exp(-0.5) + 0.5
        )
        got = heteroscedastic_loss(t, q, s, t_gt, q_gt).item()
        self.assertAlmostEqual(got, expected, places=5)


class ModelTest(unittest.TestCase):
    def test_tiny_shapes_and_unit_quaternion(self):
        torch.manual_seed(0)
        m = build_coordinet("tiny").eval()
        self.assertTrue(100_000 < count_parameters(m) < 500_000)
        with torch.no_grad():
            t, q, s = m(torch.randn(2, 3, 64, 112))
        self.assertEqual((tuple(t.shape), tuple(q.shape), tuple(s.shape)), ((2, 3), (2, 4), (2, 4)))
        torch.testing.assert_close(q.norm(dim=1), torch.ones(2))


class QatTest(unittest.TestCase):
    """qat.py: BatchNorm folding keeps the function; the simulation is int8-like and removable."""

    def model(self):
        torch.manual_seed(3)
        m = build_coordinet("tiny")
        with torch.no_grad():  # non-trivial running statistics
            m.train()
            for _ in range(3):
                m(torch.randn(4, 3, 32, 56))
        return m.eval()

    def test_folding_keeps_the_outputs(self):
        from qat import fold_batchnorm

        m, x = self.model(), torch.randn(2, 3, 32, 56)
        with torch.no_grad():
            before = m(x)
            self.assertEqual(fold_batchnorm(m), 18)
            after = m(x)
        for a, b in zip(before, after):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)

    def test_simulation_quantises_and_removes_cleanly(self):
        from qat import QuantAwareModel

        m, x = self.model(), torch.randn(2, 3, 32, 56)
        q = QuantAwareModel(m)
        with torch.no_grad():
            m.train()
            m(x)  # ranges
            m.eval()
            sim = m(x)
            q.enabled = False
            plain = m(x)
            q.remove()
            removed = m(x)
            conv = m.encoder.stem[0]
            self.assertFalse(hasattr(conv, "parametrizations"))
        for a, b in zip(plain, removed):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
        self.assertGreater(float((sim[0] - plain[0]).abs().max()), 0.0)  # int8 noise is there
        torch.testing.assert_close(sim[0], plain[0], rtol=0.2, atol=0.2)  # and small

    def test_unknown_encoder_is_refused(self):
        from qat import QuantAwareModel

        with self.assertRaisesRegex(ValueError, "no int8 simulation"):
            QuantAwareModel(build_coordinet("resnet18").eval())


if __name__ == "__main__":
    unittest.main()
