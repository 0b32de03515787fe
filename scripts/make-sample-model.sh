#!/usr/bin/env bash
# Re-makes the committed sample CoordiNet (models/sample/) from scratch: the world around the two
# RobotCar LOOP drives, the rendered training / calibration / test sets, training in PyTorch
# (CPU), ONNX -> f32 and int8 blobs, and the blob-level variance calibration. Needs ../shared
# (the drives) and the Python venv of host-tools/python/requirements.txt; never part of the test
# command (scripts/test.sh uses the committed results).
#
#   scripts/make-sample-model.sh [WORK_DIR]      # default /tmp/coordinet-sample
#   PYTHON=/work/venv/bin/python EPOCHS=80 scripts/make-sample-model.sh
#
# Training runs a fixed number of epochs (80) with the cosine learning-rate schedule over them, as
# scripts/ablation.sh does, so that the result does not depend on what else the machine runs: the
# committed model is the `cwap` variant of the ablation (30 min on an idle 2-core machine).
#
# Splits (docs/synth.md, models/README.md): training = recording 2014-06-26-08-53-56, every camera
# frame, rendered in six sets under conditions 11 to 16 with viewpoint jitter; calibration = recording
# 2014-06-26-09-24-58, 0-70 s, every 2nd frame, conditions 21; test = the same recording, 90 s to
# the end, every frame, conditions 31. The demo drive (118-152 s of the test recording) renders
# under conditions 9001. No test or demo frame is within 20 s of a calibration frame, and no
# calibration, test or demo frame comes from the training recording.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
work=${1:-/tmp/coordinet-sample}
python=${PYTHON:-/work/venv/bin/python}
epochs=${EPOCHS:-80}
data="$root/../shared/data/robotcar-loop"
a="$data/2014-06-26-08-53-56"
b="$data/2014-06-26-09-24-58"
world="$root/data/synth/robotcar-loop.world.json"
models="$root/models/sample"
cd "$root"
cargo build --release -p host-tools
bin="${CARGO_TARGET_DIR:-$root/target}/release/coordinet"
mkdir -p "$work" "$models"

"$bin" synth world --roads "$a/ins.csv,$b/ins.csv" --seed 2014 -o "$world"
render() { "$bin" synth render --world "$world" --size 64x112 "$@"; }
# Six training sets, each under its own conditions and with its own viewpoint jitter (the vehicle
# moved up to 1.5 m sideways and turned up to 5 degrees, per frame): the odd-numbered ones take the
# odd camera frames, so together they see every frame of the drive.
for c in 11 12 13 14 15 16; do
    start=$([[ $((c % 2)) == 1 ]] && echo 0.11 || echo 0.05)
    render --traj "$a/ins.csv" --times "$a/stereo.timestamps" --conditions $c --stride 2 --window "$start,210" \
        --view-jitter 1.5,5 -o "$work/train_c$c"
done
render --traj "$b/ins.csv" --times "$b/stereo.timestamps" --conditions 21 --window 0,70 --stride 2 -o "$work/calib"
render --traj "$b/ins.csv" --times "$b/stereo.timestamps" --conditions 31 --window 90,210 -o "$work/test"

"$python" host-tools/python/train.py --train "$work"/train_c1{1,2,3,4,5,6} --calib "$work/calib" --test "$work/test" \
    --out "$work/train" --epochs "$epochs" --budget-min 600 --patience 25 --batch 64 --lr 3e-3 --seed 1234 \
    --train-eval-max 600

# ONNX -> blobs with the training normalisation; int8 calibrated on 64 training frames.
read -r offset scale < <("$python" -c "import json,sys; n=json.load(open(sys.argv[1]))['normalisation']; \
print(','.join(map(str,n['t_offset'])), ','.join(map(str,n['t_scale'])))" "$work/train/train.json")
export_blob() {
    "$bin" export "$work/train/model.onnx" -o "$work/$1.cnb" --precision "$1" --mean 0.5,0.5,0.5 --std 0.25,0.25,0.25 \
        --t-offset "$offset" --t-scale "$scale" "${@:2}"
}
export_blob f32
export_blob int8 --calib "$work/train/calib_samples.npy"
# The blob-level calibration (issue F part 3) on the calibration split, written into each blob.
for p in f32 int8; do
    "$bin" calibrate "$work/$p.cnb" --frames "$work/calib" -o "$models/coordinet-sample-$p.cnb"
done
cp "$work/train/model.onnx" "$models/coordinet-sample.onnx"
cp "$work/train/train.json" "$work/train/loss.png" "$models/"
for p in f32 int8; do
    "$bin" replay "$models/coordinet-sample-$p.cnb" --frames "$work/test" --ekf all -o "$work/replay-$p" --json > "$work/replay-$p.json"
done
echo "sample model in $models; held-out replays in $work/replay-{f32,int8}"
