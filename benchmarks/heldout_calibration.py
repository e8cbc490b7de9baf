#!/usr/bin/env python3
"""How well a set of verification coefficients is calibrated on pairs it was not fitted on.

    python -m benchmarks.heldout_calibration [--profiles indoor,outdoor] [--splits fresh,test]
        [--coefficients results/fit_verification.txt] [--samples results/X_<profile>.json]

The poses of every held-out pair (fit_verification.collect, as for the fit: the best distinct
NSM hypotheses, the truth and the truth perturbed beyond the success thresholds, each refined
like the pipeline's) are measured once by verify(); then each model turns the measurements into a
confidence: the shipped model (weights/verification_<profile>.json) and, with --coefficients,
those of a fit_verification.py output (named after the file), e.g.
results/fit_verification_calib_extra.txt (calib + calib_extra, not shipped). Printed per
model: Brier score, log loss, expected calibration error (10 bins), AUROC, and at
acceptance.min_confidence the wrong poses
accepted and the correct ones rejected; then per family of pairs (the name's prefix: 3dmatch
and kitti / mulran are real scans, room and street synthetic) the median confidence of the
correct and of the wrong poses. The pipeline's decisions are bench_verification.py's.
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import sys
from pathlib import Path

import numpy as np

from benchmarks.fit_verification import collect
from gpinet_ros.core.config import profile_config
from gpinet_ros.core.verification import model_inputs, shipped_model
from gpinet_ros.evaluation.metrics import calibration_scores


def read_coefficients(path: str) -> dict:
    """{'indoor': (b0, ...), ...} from the lines fit_verification.py prints."""
    out = {}
    for line in Path(path).read_text().splitlines():
        m = re.match(r"\s*'(\w+)': (\(.*\)),\s*$", line)
        if m:
            out[m.group(1)] = tuple(ast.literal_eval(m.group(2)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--profiles', default='indoor,outdoor')
    ap.add_argument('--splits', default='fresh,test')
    ap.add_argument('--coefficients', default='',
                    help='fit_verification.py output whose coefficients are judged beside the '
                    'shipped ones')
    ap.add_argument('--samples', default='',
                    help='cache of the measured poses, with <profile> in the name: read when '
                    'it exists, else written')
    args = ap.parse_args(argv)
    refit = read_coefficients(args.coefficients) if args.coefficients else {}
    for profile in args.profiles.split(','):
        cache = Path(args.samples.replace('<profile>', profile)) if args.samples else None
        if cache is not None and cache.exists():
            rows = json.loads(cache.read_text())
        else:
            rows = [dict(pair=c.pair, correct=c.correct, measurements=c.measurements)
                    for split in args.splits.split(',') for c in collect(profile, split)
                    if c.measurements]
            if cache is not None:
                cache.write_text(json.dumps(rows))
        X = np.array([model_inputs(r['measurements']) for r in rows])
        y = np.array([float(r['correct']) for r in rows])
        threshold = profile_config(profile).acceptance.min_confidence
        print(f'## {profile}: {len(y)} held-out poses ({int(y.sum())} correct) from '
              f'{len({r["pair"] for r in rows})} pairs of {args.splits}')
        print('| model | Brier | log loss | ECE | AUROC | wrong >= min_confidence | '
              'correct < min_confidence |')
        print('|---|---|---|---|---|---|---|')
        shipped = shipped_model(profile)
        models, probabilities = {'shipped': (shipped.intercept, *shipped.weights)}, {}
        if profile in refit:
            models[Path(args.coefficients).stem] = refit[profile]
        for name, b in models.items():
            p = 1.0 / (1.0 + np.exp(-np.clip(b[0] + X @ np.asarray(b[1:]), -60, 60)))
            s = calibration_scores(p, y)
            s['wrong_accepted'] = int(((p >= threshold) & (y == 0)).sum())
            s['correct_rejected'] = int(((p < threshold) & (y == 1)).sum())
            print(f"| {name} | {s['brier']:.3f} | {s['log_loss']:.3f} | {s['ece']:.3f} | "
                  f"{s['auroc']:.3f} | {s['wrong_accepted']} | {s['correct_rejected']} |")
            probabilities[name] = p
        family = np.array([r['pair'].split('/')[0] for r in rows])
        print('\n| family | poses (correct) | ' + ' | '.join(
            f'{n}: median confidence correct / wrong' for n in probabilities) + ' |')
        print('|---|---|' + '---|' * len(probabilities))
        for f in sorted(set(family)):
            m = family == f
            cells = [' / '.join(f'{np.median(p[m & (y == c)]):.3f}' if (m & (y == c)).any()
                                else '-' for c in (1, 0)) for p in probabilities.values()]
            print(f'| {f} | {int(m.sum())} ({int(y[m].sum())}) | ' + ' | '.join(cells) + ' |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
