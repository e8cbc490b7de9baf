#!/usr/bin/env python3
"""Does GPI-Net's inlier probability make a better-calibrated success confidence than
geometry alone? A short measurement for the verification work (core/verification.py).

    python -m studies.gpinet_confidence.calibration_gpinet --weights weights/gpinet_outdoor.pt \
        [--cache cache/outdoor/hard] [--max-samples 192] [--no-real]

For every pair (synthetic hard split + the bundled real pairs made hard, see
learning/evaluate_hard.py) the GPI-Net pipeline estimates a pose; then three logistic models
predict "the pose is a success" from
  geometry: log(1 + inliers under the estimate), inlier ratio, hypothesis agreement;
  learned:  mean GPI-Net probability over those inliers, log(1 + sum of all probabilities);
  both.
Scores are 5-fold cross-validated (folds by pair, seeded): Brier score, log loss, expected
calibration error (10 bins) and AUROC. Lower Brier/ECE/log loss is better calibrated.
"""

import argparse
from pathlib import Path
import sys

import numpy as np

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.model.weights import load_weights
from gpinet_ros.core.pipeline import estimate_pose
from gpinet_ros.core.profiles import success_thresholds
from gpinet_ros.evaluation.metrics import calibration_scores, pair_metrics
from gpinet_ros.learning.data import CorrespondenceDataset
from gpinet_ros.learning.evaluate_hard import _correspondences, real_pairs
from gpinet_ros.learning.validation import nsm_config


def features(model, corr, labels, T_gt, nsm, re_max, te_max):
    import torch

    est = estimate_pose(corr, nsm, scorer=model)
    c = torch.as_tensor(corr, dtype=torch.float32).unsqueeze(0)
    prob = model.score(c)[0][0].numpy().astype(np.float64)
    res = np.linalg.norm(corr[:, :3] @ est.transform[:3, :3].T + est.transform[:3, 3]
                         - corr[:, 3:], axis=1)
    inl = res < nsm.inlier_threshold
    m = pair_metrics(est.transform, T_gt, est.inlier_mask, labels, re_max, te_max)
    geo = [np.log1p(inl.sum()), inl.mean(), est.agreement]
    learned = [prob[inl].mean() if inl.any() else 0.0, np.log1p(prob.sum())]
    return geo, learned, float(m.success)


def fit_logistic(X, y, l2=1e-2, iters=50):
    X1 = np.c_[np.ones(len(X)), X]
    w = np.zeros(X1.shape[1])
    for _ in range(iters):                           # Newton steps (IRLS), ridge-regularised
        p = 1 / (1 + np.exp(-X1 @ w))
        g = X1.T @ (p - y) + l2 * np.r_[0, w[1:]]
        H = X1.T @ (X1 * (p * (1 - p))[:, None]) + l2 * np.diag(np.r_[0, np.ones(len(w) - 1)])
        w -= np.linalg.solve(H + 1e-9 * np.eye(len(w)), g)
    return w


def predict(w, X):
    return 1 / (1 + np.exp(-np.c_[np.ones(len(X)), X] @ w))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--weights', required=True)
    ap.add_argument('--cache', default=None)
    ap.add_argument('--max-samples', type=int, default=192)
    ap.add_argument('--no-real', action='store_true')
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    model = load_weights(args.weights)
    profile = model.weights_meta.get('profile', 'indoor')
    config = profile_config(profile)
    nsm = nsm_config(profile, model.config)
    re_max, te_max = success_thresholds(profile)
    G, L, Y, S = [], [], [], []
    cache = args.cache or f'cache/{profile}/hard'
    if Path(cache).is_dir():
        data = CorrespondenceDataset(cache, config.features.num_keypoints, augment=False)
        for i in range(min(len(data), args.max_samples)):
            it = {k: v.numpy() for k, v in data[i].items()}
            g, lf, y = features(model, it['corr'], it['labels'] > 0.5, it['T'].astype(float),
                                nsm, re_max, te_max)
            G.append(g), L.append(lf), Y.append(y), S.append('synthetic hard')
    if not args.no_real:
        for set_name, _, src, tgt, T in real_pairs(profile, Path('data')):
            fe = _correspondences(src, tgt, T, config)
            if fe is not None:
                g, lf, y = features(model, fe[0], fe[1], T, nsm, re_max, te_max)
                G.append(g), L.append(lf), Y.append(y), S.append(set_name)
    G, L, Y = np.array(G), np.array(L), np.array(Y)
    print(f'{profile}: {len(Y)} pairs ({", ".join(sorted(set(S)))}), success rate '
          f'{Y.mean():.3f}, weights {args.weights}')
    rng = np.random.default_rng(0)
    fold = rng.permutation(len(Y)) % 5
    print('| inputs | Brier | log loss | ECE | AUROC |\n|---|---|---|---|---|')
    for name, X in (('geometry', G), ('GPI-Net probabilities', L),
                    ('geometry + GPI-Net', np.c_[G, L])):
        mu, sd = X.mean(0), X.std(0) + 1e-9
        Xs = (X - mu) / sd
        p = np.zeros(len(Y))
        for k in range(5):
            tr = fold != k
            p[~tr] = predict(fit_logistic(Xs[tr], Y[tr]), Xs[~tr])
        s = calibration_scores(p, Y)
        print(f"| {name} | {s['brier']:.4f} | {s['log_loss']:.4f} | {s['ece']:.4f} | "
              f"{s['auroc']:.3f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
