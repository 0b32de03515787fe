#!/usr/bin/env bash
# The paper's Table 6 analogue on the sample model's split (issue F): the sample network, data and seed
# trained for the same fixed number of epochs in up to four variants -- as the sample model (CWAP,
# CoordConv, heteroscedastic loss), with global average pooling instead of CWAP, with plain
# convolutions instead of CoordConv, and with the homoscedastic loss (one learned variance per axis) --
# then the table of their errors on the calibration split and the held-out test drive.
#
#   scripts/ablation.sh [WORK_DIR] [EPOCHS] [VARIANT...]   # defaults /tmp/coordinet-sample, 80, all four
#   VARIANT: cwap | gap | plain | homoscedastic
#   SEED=7 scripts/ablation.sh /tmp/coordinet-sample 80 cwap   # another seed: WORK/ablation-cwap80-seed7
#
# Needs the rendered sets of scripts/make-sample-model.sh in WORK_DIR (train_c11..16, calib, test) and
# the Python venv (PYTHON, default /work/venv/bin/python). A fixed number of epochs with the cosine
# schedule over them (`--epochs`), not a wall-clock budget, so that every variant sees the same
# training whatever else the machine does (80 is where the first sample model's 44-minute budget
# ended; the `cwap` variant is the committed sample model, which make-sample-model.sh trains the same
# way). Each variant takes about 30 minutes on an idle 2-core machine. The pose errors are
# the network's own (the calibration step of section 3.3 changes only the uncertainty decoder).
# Never part of the test command. The results of 2026-12-18 are in models/ablation/.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-/tmp/coordinet-sample}
epochs=${2:-80}
shift $(($# < 2 ? $# : 2))
python=${PYTHON:-/work/venv/bin/python}
seed=${SEED:-1234}
suffix=$([[ $seed == 1234 ]] || echo "-seed$seed")
variants=("$@")
[[ ${#variants[@]} -gt 0 ]] || variants=(cwap gap plain homoscedastic)
for v in "${variants[@]}"; do
    case $v in
        cwap) flags=() ;;
        gap) flags=(--pooling gap) ;;
        plain) flags=(--no-coordconv) ;;
        homoscedastic) flags=(--homoscedastic) ;;
        *) echo "ablation.sh: unknown variant '$v' (cwap, gap, plain, homoscedastic)" >&2; exit 2 ;;
    esac
    "$python" host-tools/python/train.py --train "$work"/train_c1{1,2,3,4,5,6} --calib "$work/calib" \
        --test "$work/test" --out "$work/ablation-$v$epochs$suffix" --epochs "$epochs" --budget-min 600 --patience 25 \
        --batch 64 --lr 3e-3 --seed "$seed" --train-eval-max 600 "${flags[@]}" >"$work/ablation-$v$epochs$suffix.log" 2>&1
    echo "$v: $(tail -n1 "$work/ablation-$v$epochs$suffix.log")"
done
"$python" - "$work" "$epochs$suffix" "${variants[@]}" <<'PY'
import json, sys
from pathlib import Path
work, epochs, variants = Path(sys.argv[1]), sys.argv[2], sys.argv[3:]
names = {"cwap": "CWAP + CoordConv + heteroscedastic (the sample network)",
         "gap": "global average pooling instead of CWAP", "plain": "plain conv instead of CoordConv",
         "homoscedastic": "homoscedastic loss"}
print("| variant | test median t | test mean t | test median R | test mean R | calib median t | best epoch | minutes |")
print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
for v in variants:
    r = json.loads((work / f"ablation-{v}{epochs}" / "train.json").read_text())
    t, c = r["results_uncalibrated"]["test"], r["results_uncalibrated"]["calib"]
    print(f"| {names[v]} | {t['t_median_m']:.2f} m | {t['t_mean_m']:.2f} m | {t['r_median_deg']:.2f}° | "
          f"{t['r_mean_deg']:.2f}° | {c['t_median_m']:.2f} m | {r['best_epoch']} | {r['wall_time_s']['total'] / 60:.1f} |")
PY
