#!/usr/bin/env python3
"""Training throughput (images/s, Adam step on the heteroscedastic loss, random data) and conv
MACs per frame of a CoordiNet encoder at several input sizes.

    /work/venv/bin/python host-tools/python/bench_train.py --hw 64 112 --hw 80 144 --threads 2

Reports wall-clock images/s and, because the machine may be shared, also images per second of
this process's CPU time divided by the thread count (what an idle machine would give if the
threads were never descheduled).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from coordinet import ENCODERS, count_parameters  # noqa: E402
from train import build_model, count_macs, loss_terms, nll  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--encoder", default="tiny", choices=sorted(ENCODERS))
    ap.add_argument("--hw", type=int, nargs=2, action="append", metavar=("H", "W"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--no-channels-last", dest="channels_last", action="store_false")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = []
    for h, w in args.hw or [(64, 112)]:
        model = build_model(args.encoder, True, "cwap")
        macs = count_macs(model, (h, w))
        if args.channels_last:  # as train.py trains
            model = model.to(memory_format=torch.channels_last)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        model.train()
        x = torch.randn(args.batch, 3, h, w)
        if args.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        t_gt = torch.rand(args.batch, 3) * 2 - 1
        q_gt = torch.nn.functional.normalize(torch.randn(args.batch, 4), dim=1)

        def step():
            t, q, s = model(x)
            loss = nll(loss_terms(t, q, t_gt, q_gt), s)
            opt.zero_grad()
            loss.backward()
            opt.step()

        for _ in range(args.warmup):
            step()
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(args.steps):
            step()
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        model.eval()
        with torch.no_grad():
            model(x)
            e0 = time.perf_counter()
            for _ in range(args.steps):
                model(x)
            ewall = time.perf_counter() - e0
        n = args.steps * args.batch
        row = {
            "hw": [h, w], "macs_per_frame": macs["macs"], "parameters": count_parameters(model),
            "train_images_per_s_wall": n / wall, "train_images_per_cpu_s_per_thread": n / (cpu / args.threads),
            "eval_images_per_s_wall": n / ewall, "channels_last": args.channels_last, "load_avg_1min": os.getloadavg()[0],
        }
        rows.append(row)
        print(f"{args.encoder} {h}x{w}: {macs['macs'] / 1e6:.2f} M MACs/frame, {row['parameters']} params | train "
              f"{row['train_images_per_s_wall']:.1f} img/s wall ({row['train_images_per_cpu_s_per_thread']:.1f} per "
              f"CPU-s/thread), eval {row['eval_images_per_s_wall']:.1f} img/s | load {row['load_avg_1min']:.2f}", flush=True)
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
