"""Variants of the paper's calibration step (section 3.3) on a trained network (developer aid, README issue 9).

Loads ``RUN/best.pt`` (train.py's network before its calibration step) and the rendered sets of
scripts/make-sample-model.sh (``WORK`` below), then fine-tunes the uncertainty decoder on the
calibration split in several ways and prints the network's own 1-sigma coverage per axis on the
calibration split and the test drive (no blob factors):

* ``all_10``: the whole decoder, 10 epochs (what train.py does);
* ``head_10``: only its final 1x1 convolution; ``bias_10``: only the head's bias (a per-axis factor);
* ``*_early``: fitted on the first half of the calibration split, the epoch kept by the NLL on the
  second half.

    python host-tools/python/calibration_variants.py RUN OUT_DIR [VARIANT_TO_EXPORT]
"""
import copy, json, math, os, sys
from pathlib import Path
import numpy as np, torch
sys.path.insert(0, str(Path(__file__).resolve().parent))
import train as T
S = Path(os.environ.get('WORK', '/tmp/coordinet-sample')); run = Path(sys.argv[1]); out = Path(sys.argv[2]); out.mkdir(exist_ok=True)
torch.set_num_threads(1); torch.manual_seed(1234)
calib, test = T.Split('calib', [S / 'calib']), T.Split('test', [S / 'test'])
# The run's own normalisation and network, as train.py recorded them.
report = json.load(open(run / 'train.json')); a = report['args']
offset, scale = np.array(report['normalisation']['t_offset']), report['normalisation']['t_scale'][0]
conv = T.SConvention(a['s_convention'], scale)
model = T.build_model(a['encoder'], not a['no_coordconv'], a['pooling'], a['split_head'])
model.load_state_dict(torch.load(run / 'best.pt')); model.eval()
def targets(split, idx):
    return (torch.from_numpy(((split.t[idx] - offset) / scale).astype(np.float32)), torch.from_numpy(split.q[idx].astype(np.float32)))
P = {k: T.predict(model, sp.frames, keep_feats=True) for k, sp in (('calib', calib), ('test', test))}
def cov(k, sp, unc):
    with torch.no_grad():
        s = torch.cat([unc(f) for f in P[k][3].split(256)]).double().numpy()
    m = T.metrics(sp, P[k][0], P[k][1], s, offset, scale, conv)
    return {a: round(v, 3) for a, v in m['coverage_1sigma'].items()}
def terms(k, sp):
    t_gt, q_gt = targets(sp, np.arange(len(sp)))
    with torch.no_grad():
        return T.loss_terms(torch.from_numpy(P[k][0]).float(), torch.from_numpy(P[k][1]).float(), t_gt, q_gt)
tc = terms('calib', calib); fc = P['calib'][3]
unc0 = copy.deepcopy(model.uncertainty_decoder.state_dict())
# The calibration split in time order: the first half fits, the second half picks the epoch.
n = len(calib); fit_idx = np.arange(n // 2); val_idx = np.arange(n // 2, n)
def run_variant(name, params_of, epochs, early):
    model.uncertainty_decoder.load_state_dict(unc0); unc = model.uncertainty_decoder
    for p in model.parameters(): p.requires_grad_(False)
    ps = params_of(unc)
    for p in ps: p.requires_grad_(True)
    opt = torch.optim.Adam(ps, lr=1e-3); g = torch.Generator().manual_seed(1237)
    idx_fit = fit_idx if early else np.arange(n)
    best = (math.inf, copy.deepcopy(unc.state_dict()), 0)
    for e in range(epochs):
        perm = torch.from_numpy(idx_fit)[torch.randperm(len(idx_fit), generator=g)]
        for b in range(0, len(perm), 64):
            i = perm[b:b + 64]
            loss = T.nll(tc[i], unc(fc[i])); opt.zero_grad(); loss.backward(); opt.step()
        if early:
            with torch.no_grad(): v = float(T.nll(tc[val_idx], unc(fc[val_idx])))
            if v < best[0]: best = (v, copy.deepcopy(unc.state_dict()), e + 1)
    if early: unc.load_state_dict(best[1])
    print(f"{name:28s} epochs {best[2] if early else epochs:3d} | calib {cov('calib', calib, unc)} | test {cov('test', test, unc)}", flush=True)
    if len(sys.argv) > 3 and name == sys.argv[3]:
        T.export_and_check(model, conv, out / f'{name}.onnx', test.frames[:8])
print(f"{'before (no 3.3)':28s}            | calib {cov('calib', calib, model.uncertainty_decoder)} | test {cov('test', test, model.uncertainty_decoder)}")
allp = lambda u: list(u.parameters()); headp = lambda u: list(u.head.parameters()); biasp = lambda u: [u.head.bias]
run_variant('all_10', allp, 10, False)
run_variant('head_10', headp, 10, False)
run_variant('bias_10', biasp, 10, False)
run_variant('all_early', allp, 40, True)
run_variant('head_early', headp, 40, True)
