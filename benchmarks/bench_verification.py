#!/usr/bin/env python3
"""Verification on a held-out split: the success flag against the truth, and its cost.

    python benchmarks/bench_verification.py [--profiles indoor,outdoor]
                                            [--split test|fresh|calib|calib_extra]
                                            [--plot results/X.png | --plot '']

Pairs: gpinet_ros.learning.verification_sets, split 'test' (hard positives and no-overlap
pairs; the logistic model was fitted on the 'calib' split only) or 'fresh' (held out: seeds,
rotations, crops and MulRan pair gaps no fit or threshold saw). 'rej-ok degen' counts the
correct poses rejected by the degeneracy veto (acceptance.min_constraint); 'unobs' the
positives whose true pose the geometry does not pin down (verification_sets.observable: ICP
started 2/3 of the correspondence distance off along a cloud's weakest direction does not
come back), 'rej-ok unobs' the correct poses rejected among those (right by chance);
'doubted pairs' those whose unsure accepted pose was checked against the wider search
(effort.doubt_unsure, timing doubt_keypoints). Per
pair the full pipeline runs (Registrator.register_features: NSM, ICP, verification, adaptive
effort) and its flag is compared with the truth (success thresholds: indoor 15 deg / 0.3 m,
outdoor 5 deg / 0.6 m).
"today" is the decision before verification: the first attempt judged by the old inlier
criteria alone (min_inliers 12 / 20, min_inlier_ratio 0.02 / 0.01, min_constraint 0.05).
The plot: predicted confidence against observed correctness of every pose the verifier
judged on the split's pairs (NSM hypotheses, truth, perturbed truth, each after ICP).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from gpinet_ros.core.cli_common import add_set_option, parse_sets
from gpinet_ros.core.config import profile_config, with_overrides
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning.verification_sets import (candidates, is_correct, labelled_pairs,
                                                   observable)

TODAY = {'indoor': {'acceptance.min_inliers': 12, 'acceptance.min_inlier_ratio': 0.02,
                    'acceptance.min_constraint': 0.05, 'acceptance.max_free_space': 1.0,
                    'acceptance.max_slide': 0.0},
         'outdoor': {'acceptance.min_inliers': 20, 'acceptance.min_inlier_ratio': 0.01,
                     'acceptance.min_constraint': 0.05, 'acceptance.max_free_space': 1.0,
                     'acceptance.max_slide': 0.0}}


def today_registrator(profile: str) -> Registrator:
    """The decision as it was: inlier pre-filters + degeneracy, no confidence, no effort."""
    return Registrator(with_overrides(profile_config(profile), dict(
        TODAY[profile], **{'acceptance.min_confidence': 0.0, 'effort.max_attempts': 0,
                           'effort.sure_confidence': 0.0, 'effort.rival_gap': 0.0})))


def run_profile(profile: str, log, split: str = 'test', judge_poses: bool = True,
                max_time_ms: float | None = None,
                overrides: dict | None = None) -> tuple[dict, list]:
    cfg = with_overrides(profile_config(profile), overrides or {})
    if max_time_ms is not None:
        cfg = with_overrides(cfg, {'effort.max_time_ms': max_time_ms})
    reg, old = Registrator(cfg), today_registrator(profile)
    eff = reg.config.effort
    rng = np.random.default_rng(1)
    counts = dict.fromkeys(['pairs', 'positives', 'accepted_correct', 'accepted_wrong',
                            'rejected_correct', 'rejected_wrong', 'no_overlap',
                            'no_overlap_rejected', 'today_accepted_correct',
                            'today_accepted_wrong', 'lost_vs_today',
                            'rejected_correct_degenerate', 'unobservable',
                            'rejected_correct_unobservable'], 0)
    verify_ms, escalate_ms, first_ms, samples, verify_cost = [], [], [], [], []
    beyond_ms = []          # first-attempt pairs: the call's time past match + estimate + ICP
    slide_ms, doubt_ms = [], []
    for pair in labelled_pairs(profile, split):
        src, tgt = reg.features(pair.src), reg.features(pair.tgt)
        t0 = time.perf_counter()
        res = reg.register_features(src, tgt)
        wall = 1e3 * (time.perf_counter() - t0)
        ok = is_correct(res.transform, pair.T_target_source, eff.distinct_deg, eff.distinct_m)
        ref = old.register_features(src, tgt)
        ref_ok = is_correct(ref.transform, pair.T_target_source, eff.distinct_deg,
                            eff.distinct_m)
        counts['pairs'] += 1
        obs = ''
        if pair.T_target_source is None:
            counts['no_overlap'] += 1
            counts['no_overlap_rejected'] += not res.success
        else:
            counts['positives'] += 1
            seen, worst = observable(reg, src, tgt, pair.T_target_source)
            obs = f'obs {worst:.2f}' if seen else f'UNOBS {worst:.2f}'
            counts['unobservable'] += not seen
            counts['rejected_correct_unobservable'] += (not seen and ok and not res.success)
        key = f'{"accepted" if res.success else "rejected"}_{"correct" if ok else "wrong"}'
        counts[key] += 1
        counts['rejected_correct_degenerate'] += (key == 'rejected_correct'
                                                  and 'degenerate geometry' in res.message)
        counts['today_accepted_correct'] += ref.success and ref_ok
        counts['today_accepted_wrong'] += ref.success and not ref_ok
        counts['lost_vs_today'] += ref.success and ref_ok and not (res.success and ok)
        if res.verification is not None:
            verify_ms.append(res.timings_ms.get('verify', res.verification.time_ms))
            if 'slide_ms' in res.verification.measurements:
                slide_ms.append(res.verification.measurements['slide_ms'])
            verify_cost.append(verify_cpu(pair, reg, res.transform))
        if 'doubt_keypoints' in res.timings_ms:
            doubt_ms.append(res.timings_ms['doubt_keypoints'])
        esc = sum(v for k, v in res.timings_ms.items() if k.startswith('escalate_'))
        if len(res.attempts) > 1:
            escalate_ms.append(esc)
        else:
            first_ms.append(wall)
            beyond_ms.append(wall - sum(res.timings_ms.get(k, 0.0)
                                        for k in ('match', 'estimate', 'icp')))
        log(f'  {pair.name:34s} {"acc" if res.success else "rej"} '
            f'{"correct" if ok else "wrong  "} conf {res.confidence_score:.3f} '
            f'attempts {",".join(res.attempts):28s} today {"acc" if ref.success else "rej"} '
            f'{obs:10s} '
            f'{wall:6.0f} ms  {res.message[:90]}')
        if judge_poses:
            samples += candidates(reg, pair, rng, features=(src, tgt))
    counts['verify_ms_median'] = float(np.median(verify_ms)) if verify_ms else float('nan')
    counts['verify_ms_max'] = float(np.max(verify_ms)) if verify_ms else float('nan')
    cost = np.array(verify_cost) if verify_cost else np.full((1, 4), np.nan)
    counts['verify_cold_wall_ms'], counts['verify_cold_cpu_ms'] = np.median(cost[:, :2], 0)
    counts['verify_warm_wall_ms'], counts['verify_warm_cpu_ms'] = np.median(cost[:, 2:], 0)
    counts['slide_tested'] = len(slide_ms)
    counts['slide_ms_median'] = float(np.median(slide_ms)) if slide_ms else 0.0
    counts['doubted'] = len(doubt_ms)
    counts['doubt_ms_median'] = float(np.median(doubt_ms)) if doubt_ms else 0.0
    counts['escalated'] = len(escalate_ms)
    counts['escalate_ms_median'] = float(np.median(escalate_ms)) if escalate_ms else 0.0
    counts['first_attempt_ms_median'] = float(np.median(first_ms)) if first_ms else 0.0
    beyond = np.array(beyond_ms) if beyond_ms else np.zeros(1)
    counts['beyond_today_ms'] = tuple(np.percentile(beyond, [50, 90, 100]))
    return counts, samples


def verify_cpu(pair, reg: Registrator, T: np.ndarray, repeats: int = 5) -> list[float]:
    """Best of `repeats` (wall ms, process CPU ms) of verify() on fresh clouds (structure
    masks, range image and constraint scores computed inside, as for a new pair) and on
    clouds seen before. CPU time counts both threads; on a shared machine it says more than
    the wall time does."""
    from gpinet_ros.core.features import CloudFeatures
    from gpinet_ros.core.verification import verify

    src, tgt = reg.features(pair.src), reg.features(pair.tgt)
    cold, warm = [], []
    for _ in range(repeats):
        # nothing cached: verify() computes the structure masks, the range image and the
        # constraint scores itself, as it does for a new pair in the pipeline
        s, t = (CloudFeatures(f.points, f.normals, f.keypoints, f.fpfh, {}, f.icp)
                for f in (src, tgt))
        for out in (cold, warm):
            w0, c0 = time.perf_counter(), time.process_time()
            verify(s, t, T, reg.verify_params)
            out.append((1e3 * (time.perf_counter() - w0), 1e3 * (time.process_time() - c0)))
    return [min(w for w, _ in cold), min(c for _, c in cold),
            min(w for w, _ in warm), min(c for _, c in warm)]


def plot_calibration(samples: dict, path: str, split: str = 'test') -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4.5))
    edges = np.linspace(0, 1, 11)
    for profile, rows in samples.items():
        conf = np.array([c.confidence for c in rows])
        y = np.array([c.correct for c in rows], float)
        idx = np.clip(np.digitize(conf, edges) - 1, 0, 9)
        xs, ys, ns = [], [], []
        for b in range(10):
            m = idx == b
            if m.any():
                xs.append(conf[m].mean())
                ys.append(y[m].mean())
                ns.append(int(m.sum()))
        ax.plot(xs, ys, 'o-', label=f'{profile} ({len(rows)} poses)')
        for x, yv, n in zip(xs, ys, ns):
            ax.annotate(str(n), (x, yv), textcoords='offset points', xytext=(4, -10),
                        fontsize=7)
    ax.plot([0, 1], [0, 1], 'k:', lw=1, label='perfect calibration')
    ax.set_xlabel('predicted confidence (bin mean)')
    ax.set_ylabel('observed share of correct poses')
    ax.set_title(f'verification confidence, {split} split')
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc='upper left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    p.add_argument('--profiles', default='indoor,outdoor')
    p.add_argument('--split', default='test', choices=('test', 'fresh', 'calib', 'calib_extra'),
                   help='calib and calib_extra: the splits the model and rules were fitted on')
    p.add_argument('--max-time-ms', '--time-budget-ms', dest='max_time_ms', type=float,
                   default=None, help='override effort.max_time_ms, the wall-clock cap of the '
                   'escalation (the budget itself counts attempts, effort.max_attempts)')
    p.add_argument('--plot', default='results/verification_calibration.png',
                   help="calibration plot of all judged poses ('' = judge only the "
                   "pipeline's result per pair, no plot: faster)")
    add_set_option(p, 'acceptance.max_verify_points=3000')
    args = p.parse_args(argv)
    rows, samples = {}, {}
    for profile in args.profiles.split(','):
        print(f'{profile}:', file=sys.stderr)
        rows[profile], samples[profile] = run_profile(
            profile, lambda m: print(m, file=sys.stderr, flush=True), args.split,
            bool(args.plot), args.max_time_ms, parse_sets(args.set))
    cols = [('pairs', 'pairs'), ('positives', 'pos'), ('accepted_correct', 'acc-ok'),
            ('accepted_wrong', 'acc-bad'), ('rejected_correct', 'rej-ok'),
            ('rejected_correct_degenerate', 'rej-ok degen'), ('unobservable', 'unobs'),
            ('rejected_correct_unobservable', 'rej-ok unobs'), ('rejected_wrong', 'rej-bad'),
            ('no_overlap_rejected', 'no-ov rej'),
            ('no_overlap', 'no-ov'), ('today_accepted_correct', 'today acc-ok'),
            ('today_accepted_wrong', 'today acc-bad'), ('lost_vs_today', 'lost')]
    print('| profile | ' + ' | '.join(c[1] for c in cols)
          + ' | verify ms in the run, median / max | verify best-of-5 new pair wall / CPU ms'
          ' | seen clouds wall / CPU ms | escalated pairs | escalation ms median |'
          ' first-attempt pair ms median | of it beyond today (match, estimate, ICP),'
          ' median / p90 / max ms | slide-tested pairs, median ms |'
          ' doubted pairs, median ms |')
    print('|' + '---|' * (len(cols) + 10))
    for profile, r in rows.items():
        print(f'| {profile} | ' + ' | '.join(str(r[c[0]]) for c in cols)
              + f' | {r["verify_ms_median"]:.1f} / {r["verify_ms_max"]:.1f} | '
              f'{r["verify_cold_wall_ms"]:.1f} / {r["verify_cold_cpu_ms"]:.1f} | '
              f'{r["verify_warm_wall_ms"]:.1f} / {r["verify_warm_cpu_ms"]:.1f} | '
              f'{r["escalated"]} | {r["escalate_ms_median"]:.0f} | '
              f'{r["first_attempt_ms_median"]:.0f} | '
              + ' / '.join(f'{v:.0f}' for v in r['beyond_today_ms']) + ' | '
              f'{r["slide_tested"]}, {r["slide_ms_median"]:.0f} | '
              f'{r["doubted"]}, {r["doubt_ms_median"]:.0f} |')
    for profile, rows_ in samples.items():
        if not rows_:
            continue
        wrong = [c.confidence for c in rows_ if not c.correct]
        right = [c.confidence for c in rows_ if c.correct]
        thr = profile_config(profile).acceptance.min_confidence
        print(f'{profile} poses judged: {len(rows_)}; wrong poses above min_confidence {thr}: '
              f'{sum(c >= thr for c in wrong)} of {len(wrong)}; correct below: '
              f'{sum(c < thr for c in right)} of {len(right)}')
    if args.plot:
        plot_calibration(samples, args.plot, args.split)
        print(f'wrote {args.plot}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
