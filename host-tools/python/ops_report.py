#!/usr/bin/env python3
"""Print a Markdown table of ONNX op types per model/exporter from export.py --summary-json files.

Usage: /work/venv/bin/python host-tools/python/ops_report.py SUMMARY.json [SUMMARY.json ...]
"""

import json
import sys


def main(paths: list[str]) -> int:
    rows = []
    for p in paths:
        with open(p) as f:
            s = json.load(f)
        for exporter, info in s["exports"].items():
            if "error" in info:
                rows.append((s["encoder"], s["input_hw"], s["parameters"], exporter, info["error"]))
                continue
            opset = ",".join(f"{d}:{v}" for d, v in info["opset"])
            ops = ", ".join(f"{k} {v}" for k, v in info["ops"].items())
            diff = info["max_abs_diff_vs_torch"]
            rows.append(
                (
                    s["encoder"],
                    s["input_hw"],
                    s["parameters"],
                    exporter,
                    f"{opset} | {info['nodes']} | {info['bytes']} | {diff:.2e} | {ops}",
                )
            )
    print("| encoder | input HxW | params | exporter | opset | nodes | bytes | max abs diff torch vs ORT | op types (count) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for enc, hw, n, exp, rest in rows:
        print(f"| {enc} | {hw[0]}x{hw[1]} | {n} | {exp} | {rest} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
