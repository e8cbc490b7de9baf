#!/usr/bin/env python3
"""Fit the logistic model of core/verification.py on the calibration splits (never test or fresh).

    python -m benchmarks.fit_verification [--profiles indoor,outdoor] [--out results/]
                                          [--splits calib[,calib_extra]] [--weights weights/]
                                          [--sensor-split calib]

For every calibration pair (gpinet_ros.learning.verification_sets, split 'calib', which the
shipped coefficients come from, and optionally 'calib_extra'; never 'test' or 'fresh'), plus the
calibration split of every sensor class (gpinet_ros.learning.sensor_sets), each pair under
the config the default profile `auto` resolves for it and fitted into that profile's model
(--sensor-split '' leaves them out), the poses
the verifier must judge are generated and refined like the pipeline's (the best distinct NSM
hypotheses, the truth, the truth perturbed beyond the success thresholds), measured by
verify() and labelled correct / wrong by the success thresholds (effort.distinct_deg / _m).
An L2-regularised logistic regression (Newton steps, numpy) maps the measurements to a
probability. Writes the model to WEIGHTS/verification_<profile>.json (what the pipeline
loads: the coefficients, the feature names, the splits and poses it was fitted on, the date
and the command; --weights '' writes none), prints the coefficients, and writes the labelled
samples to OUT/verification_calib_<profile>.json. The shipped files: outdoor fitted on calib
plus the sensor classes, indoor on calib alone (results/fit_verification.txt says why).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.profiles import AUTO
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.verification import FEATURE_NAMES, model_inputs, VerificationModel
from gpinet_ros.learning.sensor_sets import CLASSES, sensor_pairs
from gpinet_ros.learning.verification_sets import candidates, labelled_pairs

from .bench_sensors import Registrators


def fit_logistic(X: np.ndarray, y: np.ndarray, l2: float = 0.05,
                 iterations: int = 50) -> np.ndarray:
    """(b0, b1..bd) maximising the class-balanced log likelihood minus l2 |b1..bd|^2."""
    A = np.c_[np.ones(len(X)), X]
    w = np.where(y > 0, 0.5 / max(1, y.sum()), 0.5 / max(1, (1 - y).sum())) * len(y)
    b = np.zeros(A.shape[1])
    reg = np.full(A.shape[1], l2)
    reg[0] = 0.0
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-np.clip(A @ b, -60, 60)))
        grad = A.T @ (w * (p - y)) + reg * b
        H = (A * (w * p * (1 - p))[:, None]).T @ A + np.diag(reg + 1e-9)
        step = np.linalg.solve(H, grad)
        b -= step
        if np.abs(step).max() < 1e-8:
            break
    return b


def _judged(reg, pairs, rng, log) -> list:
    out = []
    for pair in pairs:
        t0 = time.perf_counter()
        try:
            cs = candidates(reg, pair, rng)
        except ValueError as exc:       # too few points left under the voxels
            log(f'  {pair.name:32s} skipped: {exc}', file=sys.stderr)
            continue
        out += cs
        log(f'  {pair.name:32s} {len(cs):2d} poses, {sum(c.correct for c in cs):2d} correct '
            f'({time.perf_counter() - t0:.1f} s)', file=sys.stderr)
    return out


def collect(profile: str, split: str, log=print) -> list:
    """Judged poses of the profile's verification pairs of `split`."""
    rng = np.random.default_rng({'calib': 0, 'calib_extra': 2}.get(split, 1))
    return _judged(Registrator(profile_config(profile)), labelled_pairs(profile, split), rng,
                   log)


def collect_sensors(split: str, log=print) -> dict[str, list]:
    """Judged poses of every sensor class's pairs of `split`, each pair under the config that
    the default profile `auto` resolves for it (as gpinet-register runs it), grouped by the
    resolved profile: a profile's model judges whatever resolves to it."""
    registrators = Registrators(AUTO, {})
    by_profile: dict[str, list] = {}
    rng = np.random.default_rng(3)
    for name in CLASSES:
        for pair in sensor_pairs(name, split):
            try:
                reg = registrators.for_pair(pair.src, pair.tgt)
            except ValueError as exc:       # no measurable scale
                log(f'  {pair.name:32s} skipped: {exc}', file=sys.stderr)
                continue
            by_profile.setdefault(reg.config.profile, []).extend(_judged(reg, [pair], rng, log))
    return by_profile


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    p.add_argument('--profiles', default='indoor,outdoor')
    p.add_argument('--out', default='results')
    p.add_argument('--l2', type=float, default=0.05)
    p.add_argument('--weights', default='weights',
                   help="folder of the model files the pipeline loads ('' = write none)")
    p.add_argument('--splits', default='calib',
                   help="calibration splits, comma-separated: 'calib' (the shipped model's) "
                   "and 'calib_extra'; 'test' and 'fresh' are refused")
    p.add_argument('--sensor-split', default='calib', choices=('calib', ''),
                   help="sensor_sets split of the profile's sensor classes ('' = none)")
    args = p.parse_args(argv)
    splits = args.splits.split(',')
    if {'test', 'fresh'} & set(splits):
        p.error('the test and fresh splits judge the fit; they are not fitted on')
    Path(args.out).mkdir(parents=True, exist_ok=True)
    sensors = None
    for profile in args.profiles.split(','):
        print(f'{profile}: collecting calibration poses', file=sys.stderr)
        samples = [c for split in splits for c in collect(profile, split)]
        if args.sensor_split:
            if sensors is None:
                print(f'sensor classes ({args.sensor_split}): collecting poses under auto',
                      file=sys.stderr)
                sensors = collect_sensors(args.sensor_split)
            samples += sensors.get(profile, [])
        X = np.array([model_inputs(c.measurements) for c in samples if c.measurements])
        y = np.array([float(c.correct) for c in samples if c.measurements])
        b = fit_logistic(X, y, args.l2)
        conf = 1.0 / (1.0 + np.exp(-(b[0] + X @ b[1:])))
        print(f'# {profile}: {len(y)} poses ({int(y.sum())} correct) from {"+".join(splits)}'
              f' + sensor classes {args.sensor_split or "none"}; '
              f'features {FEATURE_NAMES}')
        print(f"    '{profile}': ({', '.join(f'{v:.3f}' for v in b)}),")
        if args.weights:
            # three decimals, as printed: the shipped models were kept at that precision
            model = VerificationModel(
                profile, round(float(b[0]), 3), tuple(round(float(v), 3) for v in b[1:]),
                {'splits': splits, 'sensor_split': args.sensor_split,
                 'sensor_classes': 'all, each pair in the profile auto resolves it to'
                 if args.sensor_split else 'none',
                 'poses': len(y), 'correct': int(y.sum()), 'l2': args.l2},
                datetime.date.today().isoformat(),
                'python -m benchmarks.fit_verification ' + ' '.join(
                    argv if argv is not None else sys.argv[1:]))
            path = Path(args.weights) / f'verification_{profile}.json'
            path.write_text(model.to_json())
            print(f'#   wrote {path}', file=sys.stderr)
        wrong, right = conf[y == 0], conf[y == 1]
        print(f'#   max confidence of a wrong pose {wrong.max() if len(wrong) else 0:.3f}, '
              f'min of a correct one {right.min() if len(right) else 0:.3f}')
        rows = [dict(pair=c.pair, category=c.category, source=c.source, correct=c.correct,
                     measurements=c.measurements) for c in samples]
        (Path(args.out) / f'verification_calib_{profile}.json').write_text(
            json.dumps(rows, indent=0))
    return 0


if __name__ == '__main__':
    sys.exit(main())
