"""GPI-Net weights against the network-free NSM on hard pairs: the synthetic hard split (per
difficulty bin) and the bundled real pairs made hard, at the profile's correspondence budget.

    python -m gpinet_ros.learning.evaluate_hard --profile outdoor \
        --weights runs/train_outdoor/best.pt [--weights weights/gpinet_outdoor.pt ...] \
        [--cache cache/outdoor/hard] [--max-samples 192] [--markdown OUT.md] [--json OUT.json]

Real sets (data/, never trained on; nothing here is tuned on them):
  outdoor: KITTI clip pairs with the source turned by a uniform random rotation; the same pairs
           cropped to 150-degree azimuth sectors 100 degrees apart (about a third overlap);
           MulRan KAIST03 keyframe pairs 8-24 m apart (SLAM reference poses).
  indoor:  the 3DMatch pair under 8 random rotations and 8 half-space crops.
Both methods see the same correspondences (one front end per pair) and the same pipeline
(NMS seeds, two-stage NSM, IRLS refinement; no ICP), success per the paper's thresholds.
Pair by pair, it counts the pairs one method registers and the other does not, with the exact
sign test's p, and on the real sets the failures the front end makes unreachable by counting.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def _rotation(rng: np.random.Generator) -> np.ndarray:
    from ..core.geometry import uniform_rotation
    return uniform_rotation(rng)


def _apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def _sector(pts: np.ndarray, start_deg: float, width_deg: float) -> np.ndarray:
    az = (np.degrees(np.arctan2(pts[:, 1], pts[:, 0])) - start_deg) % 360.0
    return pts[az < width_deg]


def real_pairs(profile: str, data_dir: Path, seed: int = 0
               ) -> Iterator[tuple[str, str, np.ndarray, np.ndarray, np.ndarray]]:
    """(set, name, src, tgt, T_target_source) of the bundled pairs made hard; seeded."""
    from ..core.io import read_points

    rng = np.random.default_rng(seed)
    pairs = [p for p in json.loads((data_dir / 'pairs.json').read_text())
             if p['profile'] == profile]
    clouds: dict[str, np.ndarray] = {}

    def cloud(rel: str) -> np.ndarray:
        if rel not in clouds:
            clouds[rel] = read_points(data_dir / rel)[:, :3].astype(np.float64)
        return clouds[rel]

    if profile == 'outdoor':
        for p in pairs:
            src, tgt, T = cloud(p['src']), cloud(p['tgt']), np.asarray(p['T_src_to_tgt'])
            A = np.eye(4)
            A[:3, :3] = _rotation(rng)
            yield 'kitti rotated', p['name'], _apply(A, src), tgt, T @ np.linalg.inv(A)
        for p in pairs:
            src, tgt, T = cloud(p['src']), cloud(p['tgt']), np.asarray(p['T_src_to_tgt'])
            a = rng.uniform(0, 360)
            yield ('kitti crops ~1/3 overlap', p['name'], _sector(src, a, 150.0),
                   _sector(tgt, a + 100.0, 150.0), T)
        mulran = data_dir / 'mulran_kaist03'
        poses = np.loadtxt(mulran / 'slam_poses.txt').reshape(-1, 3, 4)
        P = np.tile(np.eye(4), (len(poses), 1, 1))
        P[:, :3] = poses
        scans = sorted((mulran / 'scans').glob('*.pcd'))
        for i in range(len(P)):
            for j in range(i + 1, len(P)):
                d = np.linalg.norm(P[i, :3, 3] - P[j, :3, 3])
                if 8.0 <= d <= 24.0:
                    T = np.linalg.inv(P[i]) @ P[j]            # keyframe j into keyframe i
                    yield ('mulran 8-24 m', f'{j}_to_{i}',
                           cloud(str(scans[j].relative_to(data_dir))),
                           cloud(str(scans[i].relative_to(data_dir))), T)
    else:
        for p in pairs:
            src, tgt, T = cloud(p['src']), cloud(p['tgt']), np.asarray(p['T_src_to_tgt'])
            for k in range(8):
                A = np.eye(4)
                A[:3, :3] = _rotation(rng)
                yield ('3dmatch rotated', f'{p["name"]}#{k}', _apply(A, src), tgt,
                       T @ np.linalg.inv(A))
            for k in range(8):                 # keep the far side of a plane in each cloud
                n = rng.normal(size=3)
                n /= np.linalg.norm(n)
                s_in_t = _apply(T, src)
                c = np.median(np.concatenate([s_in_t, tgt]) @ n)
                keep_s = s_in_t @ n > c - 0.3
                keep_t = tgt @ n < c + 0.3
                yield '3dmatch half-space crops', f'{p["name"]}#{k}', src[keep_s], tgt[keep_t], T


def _correspondences(src, tgt, T, config) -> tuple[np.ndarray, np.ndarray] | None:
    from ..core.correspondences import correspondence_xyz, match_features
    from ..core.features import compute_features
    from .data import inlier_labels

    try:
        fs, ft = compute_features(src, config), compute_features(tgt, config)
    except ValueError:
        return None                             # too few points left after a crop
    corr = correspondence_xyz(fs, ft, match_features(fs, ft, config.correspondences.mutual))
    return corr, inlier_labels(corr, T, config.nsm.inlier_threshold)


def sign_test(won: int, lost: int) -> float:
    """Two-sided exact sign test on the discordant pairs (McNemar's exact test): how likely a
    split at least this lopsided is when neither method is better."""
    n = won + lost
    tail = sum(math.comb(n, i) for i in range(min(won, lost) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def paired(successes: dict[str, dict[str, list[bool]]], against: dict[str, str]
           ) -> dict[str, dict[str, dict[str, Any]]]:
    """{set: {method: {'vs', 'won', 'lost', 'p'}}}: the pairs `method` registers and
    `against[method]` does not (won), the reverse (lost), and the sign test's p. Small sets
    differ by a pair or two; this says whether such a difference means anything."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for set_name, by_method in successes.items():
        for name, ref in against.items():
            if not by_method.get(name) or not by_method.get(ref):
                continue                        # absent, or an empty bin
            a, b = by_method[name], by_method[ref]
            won = sum(x and not y for x, y in zip(a, b))
            lost = sum(y and not x for x, y in zip(a, b))
            out.setdefault(set_name, {})[name] = {'vs': ref, 'won': won, 'lost': lost,
                                                  'p': round(sign_test(won, lost), 4)}
    return out


def _agreement(corr, T, config) -> int:
    """How many correspondences agree with pose T. A failure whose wrong pose gets at least the
    true pose's agreement is "outvoted": counting agreement cannot recover it."""
    from .data import inlier_labels

    return int(inlier_labels(corr, T, config.nsm.inlier_threshold).sum())


def evaluate(profile: str, scorers: dict[str, Any], cache: str | None, max_samples: int,
             real: bool = True, data_dir: Path = ROOT / 'data', log=print) -> dict[str, Any]:
    """{'sets': {set: {method: summary}}, 'bins': {bin: {method: summary}}, 'paired': see
    `paired`: every weights file against NSM, and later ones against the first too}."""
    from ..core.config import profile_config
    from ..core.pipeline import estimate_pose
    from ..core.profiles import success_thresholds
    from ..evaluation.metrics import pair_metrics
    from .data import HARD_BINS, judged_split
    from .validation import bin_rows, nsm_config, pair_rows, summarize_pairs

    config = profile_config(profile)
    sets: dict[str, dict] = {}
    bins: dict[str, dict] = {}
    successes: dict[str, dict[str, list[bool]]] = {}
    if cache and max_samples > 0:
        data = judged_split(cache, profile)
        for name, scorer in scorers.items():
            t0 = time.perf_counter()
            rows = pair_rows(scorer, data, profile, max_samples, nsm=config.nsm)
            set_name = f'synthetic hard ({Path(cache).name})'
            sets.setdefault(set_name, {})[name] = summarize_pairs(rows)
            successes.setdefault(set_name, {})[name] = [r['metrics'].success for r in rows]
            for bin_name, sel in bin_rows(rows, HARD_BINS):
                bins.setdefault(bin_name, {})[name] = summarize_pairs(sel)
                successes.setdefault(bin_name, {})[name] = [r['metrics'].success for r in sel]
            log(f'{cache}: {name} {sets[set_name][name]} ({time.perf_counter() - t0:.0f} s)')
    if real:
        re_max, te_max = success_thresholds(profile)
        per_set: dict[str, dict[str, list]] = {}
        for set_name, pair, src, tgt, T in real_pairs(profile, data_dir):
            fe = _correspondences(src, tgt, T, config)
            if fe is None:
                log(f'{set_name} {pair}: skipped (too few points)')
                continue
            corr, labels = fe
            for name, scorer in scorers.items():
                nsm = nsm_config(profile, getattr(scorer, 'config', None)) if scorer \
                    else config.nsm
                t0 = time.perf_counter()
                est = estimate_pose(corr, nsm, scorer=scorer)
                dt = time.perf_counter() - t0
                m = pair_metrics(est.transform, T, est.inlier_mask, labels, re_max, te_max)
                outvoted = False
                if not m.success:
                    wrong = _agreement(corr, est.transform, config)
                    outvoted = wrong >= int(labels.sum())
                    log(f'{set_name} {pair}: {name} failed; {wrong} correspondences agree '
                        f'with its pose, {int(labels.sum())} with the true one')
                per_set.setdefault(set_name, {}).setdefault(name, []).append(
                    {'metrics': m, 'time_s': dt, 'inlier_ratio': float(labels.mean()),
                     'outvoted': outvoted})
        for set_name, by_method in per_set.items():
            for name, rows in by_method.items():
                sets.setdefault(set_name, {})[name] = {
                    **summarize_pairs(rows), 'outvoted': sum(r['outvoted'] for r in rows)}
                successes.setdefault(set_name, {})[name] = [r['metrics'].success for r in rows]
            log(f'{set_name}: ' + '; '.join(
                f'{n} RR {s["RR"]:.3f} F1 {s["F1"]:.3f} ({s["outvoted"]} failures outvoted)'
                for n, s in sets[set_name].items()))
    weights = [n for n in scorers if n != 'nsm']
    against = {n: 'nsm' for n in weights}
    pairs = paired(successes, against)
    for name in weights[1:]:                   # later weights against the first given
        for set_name, by_method in paired(successes, {name: weights[0]}).items():
            pairs.setdefault(set_name, {})[f'{name} vs first'] = by_method[name]
    return {'profile': profile, 'sets': sets, 'bins': bins, 'paired': pairs}


def markdown(report: dict[str, Any]) -> list[str]:
    from .validation import compare_table

    lines = [f'### {report["profile"]}: sets (RR / F1 at the profile budget)', '']
    lines += compare_table([(s, m, v) for s, ms in report['sets'].items() for m, v in ms.items()])
    outvoted = [f'{s} {m} {v["outvoted"]} of {round(v["pairs"] * (1 - v["RR"]))}'
                for s, ms in report['sets'].items() for m, v in ms.items()
                if 'outvoted' in v and v['RR'] < 1]
    if outvoted:
        lines += ['', 'Failures on the real sets where at least as many correspondences agree '
                  'with the wrong pose as with the true one (to get them, a scorer must rank '
                  'fewer agreeing correspondences above more): '
                  + '; '.join(outvoted) + '.']
    if report['bins']:
        lines += ['', f'### {report["profile"]}: synthetic hard split by difficulty bin', '']
        lines += compare_table([(b, m, v) for b, ms in report['bins'].items()
                                for m, v in ms.items() if v.get('pairs')])
        empty = [b for b, ms in report['bins'].items()
                 if not any(v.get('pairs') for v in ms.values())]
        if empty:
            lines += ['', 'Empty bins: ' + ', '.join(empty) + '.']
    if report.get('paired'):
        lines += ['', f'### {report["profile"]}: pair by pair (registered by one, not the other; '
                  'exact sign test)', '', '| set | method | against | won | lost | p |',
                  '|---|---|---|---|---|---|']
        for set_name, by_method in report['paired'].items():
            for name, c in by_method.items():
                lines.append(f'| {set_name} | {name.removesuffix(" vs first")} | {c["vs"]} | '
                             f'{c["won"]} | {c["lost"]} | {c["p"]:.3f} |')
    return lines


def verdict(report: dict[str, Any], method: str, low_overlap: tuple = ('crops', 'mulran',
                                                                       'overlap <25%',
                                                                       'overlap 25-40%')
            ) -> list[str]:
    """Plain statements of whether `method` meets RR >= NSM everywhere and F1 >= NSM + 2
    points on the low-overlap sets."""
    out = []
    for group in ('sets', 'bins'):
        for name, ms in report[group].items():
            if method not in ms or 'nsm' not in ms or not ms[method].get('pairs'):
                continue
            a, b = ms[method], ms['nsm']
            rr_ok = a['RR'] >= b['RR']
            low = any(k in name for k in low_overlap)
            f1_ok = (a['F1'] >= b['F1'] + 0.02) if low else True
            out.append(f'- {name}: RR {a["RR"]:.3f} vs NSM {b["RR"]:.3f} '
                       f'({"ok" if rr_ok else "BELOW"}), F1 {a["F1"]:.3f} vs {b["F1"]:.3f}'
                       + (f' ({"ok" if f1_ok else "short of +2 points"})' if low else ''))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m gpinet_ros.learning.evaluate_hard',
                                description=__doc__.split('\n')[0])
    p.add_argument('--profile', choices=('indoor', 'outdoor'), required=True)
    p.add_argument('--weights', action='append', default=[],
                   help='weights or best.pt file; repeat to compare several')
    p.add_argument('--cache', help='hard split folder (default cache/<profile>/hard if present)')
    p.add_argument('--max-samples', type=int, default=192,
                   help='hard-split pairs (0 = real sets only)')
    p.add_argument('--no-real', action='store_true', help='synthetic hard split only')
    p.add_argument('--threads', type=int, default=1)
    p.add_argument('--markdown', help='write the tables and the verdict here')
    p.add_argument('--json', help='write the full report here')
    args = p.parse_args(argv)
    import torch

    from ..core.model.weights import load_weights

    torch.set_num_threads(args.threads)
    hard = Path(f'cache/{args.profile}/hard')
    cache = args.cache or (str(hard) if any(hard.glob('shard_*.npz')) else None)
    try:
        scorers: dict[str, Any] = {'nsm': None}
        for w in args.weights:
            scorers[f'gpinet:{Path(w).parent.name}/{Path(w).name}'] = load_weights(w)
    except ValueError as exc:
        print(f'evaluate_hard: error: {exc}', file=sys.stderr)
        return 2
    report = evaluate(args.profile, scorers, cache, args.max_samples, real=not args.no_real)
    lines = markdown(report)
    for name in scorers:
        if name != 'nsm':
            lines += ['', f'Targets for {name} (RR >= NSM, F1 >= NSM + 2 points on low '
                      'overlap):'] + verdict(report, name)
    text = '\n'.join(lines)
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text + '\n')
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
