"""Pair registration per sensor class: what today's defaults accept, refuse and get wrong.

    python -m benchmarks.bench_sensors [--classes spin16,solid_state,...] [--split test]
                                       [--profile indoor|outdoor] [--set k=v ...]
                                       [--livox DIR]

Pairs: gpinet_ros.learning.sensor_sets (synthetic pairs per class at walking / driving
speeds plus the bundled real pairs of the class). Per pair the full pipeline runs
(Registrator.register) under the default profile `auto`, resolved on each pair as
gpinet-register resolves it, or under one preset for all (--profile indoor|outdoor), or under
the class's preset (--profile '': outdoor for LiDARs, indoor for cameras). A pose is correct
within the (resolved) profile's success thresholds (indoor 15 deg / 0.3 m, outdoor 5 deg /
0.6 m).

Columns: acc-ok / acc-wrong (accepted correct / wrong, no-overlap acceptances counted wrong);
rej-ok: refused positives that count as correct refusals by the ruling of issue 26: 'unobs'
(the geometry does not pin the true pose down: verification_sets.observable) and 'ambig' (a
distinct twin verifies as well; the message says 'ambiguous'); rej-lost: refused observable
positives whose returned pose was correct ('correct pose refused', by rule) or wrong ('no
correct pose found'); no-ov: no-overlap pairs refused / all; recall = acc-ok / (positives -
unobs - ambig). Per pair, stderr: the decision, the refusal reason's rule and the verification
measurements that decided (free_space_violation and its excess over the target's own
resampling, overlap, tight_share, confidence).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np

from gpinet_ros.core.auto import resolve_auto
from gpinet_ros.core.cli_common import add_set_option, parse_sets
from gpinet_ros.core.config import profile_config, with_overrides
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.profiles import success_thresholds
from gpinet_ros.learning.sensor_sets import CLASSES, SPLITS, livox_pair, sensor_pairs
from gpinet_ros.learning.verification_sets import observable

# refusal rule by the words of the pipeline's message, first match wins
# (the confidence message quotes the free-space share too: match the gates' names)
RULES = (('ambiguous', 'ambiguous'), ('not reproduced', 'not reproduced'),
         ('input refused', 'input refused'), ('acceptance.max_free_space', 'free-space veto'),
         ('acceptance.min_constraint', 'degenerate'),
         ('acceptance.min_confidence', 'low confidence'),
         ('acceptance.min_inlier', 'inlier pre-filter'))


def refusal_rule(message: str) -> str:
    low = message.lower()
    return next((rule for words, rule in RULES if words in low), 'other')


def _measures(res) -> str:
    v = res.verification
    if v is None:
        return 'no verification'
    m = v.measurements
    return (f'free_space {m.get("free_space_violation", float("nan")):.3f} excess '
            f'{m.get("free_space_excess", float("nan")):.3f} overlap '
            f'{min(m.get("overlap_src", 0.0), m.get("overlap_tgt", 0.0)):.2f} tight '
            f'{m.get("tight_share", float("nan")):.2f} confidence {v.confidence:.3f}')


class Registrators:
    """One Registrator per resolved config: a preset's once, `auto` resolved on each pair
    as gpinet-register resolves it (core.auto.resolve_auto), the overrides kept as set."""

    def __init__(self, profile: str, overrides: dict) -> None:
        self.config = with_overrides(profile_config(profile), overrides)
        self.explicit = tuple(overrides)
        self._made: dict = {}

    def for_pair(self, src: np.ndarray, tgt: np.ndarray) -> Registrator:
        config, _ = resolve_auto(self.config, src, tgt, explicit=self.explicit)
        if config not in self._made:
            self._made = {config: Registrator(config)}   # keep one: each holds its caches
        return self._made[config]


def run_class(name: str, split: str, profile: str, overrides: dict, log) -> dict:
    regs = Registrators(profile, overrides)
    row = Counter()
    lost_rules, ms = Counter(), []
    for pair in sensor_pairs(name, split):
        t0 = time.perf_counter()
        reg = None
        try:
            reg = regs.for_pair(pair.src, pair.tgt)
            src, tgt = reg.features(pair.src), reg.features(pair.tgt)
            res = reg.register_features(src, tgt)
        except ValueError as exc:               # unusable input: a refusal with its reason
            res, src = None, None
            message = f'input refused: {exc}'
        ms.append(1e3 * (time.perf_counter() - t0))
        row['pairs'] += 1
        message = res.message if res is not None else message
        success = bool(res is not None and res.success)
        if pair.T_target_source is None:
            row['no_overlap'] += 1
            row['acc_wrong' if success else 'no_overlap_refused'] += 1
            verdict = 'ACCEPTED-WRONG' if success else 'refused'
            errs = ''
        else:
            row['positives'] += 1
            d_rot, d_trans = res.errors(pair.T_target_source) if res is not None else (
                float('inf'), float('inf'))
            max_deg, max_m = success_thresholds(
                reg.config.profile if reg is not None else CLASSES[name].profile)
            correct = d_rot < max_deg and d_trans < max_m
            errs = f' RE {d_rot:.2f} deg TE {d_trans:.3f} m'
            if success:
                verdict = 'accepted-correct' if correct else 'ACCEPTED-WRONG'
                row['acc_ok' if correct else 'acc_wrong'] += 1
            else:
                obs = (observable(reg, src, tgt, pair.T_target_source)[0]
                       if src is not None else True)
                rule = refusal_rule(message)
                if not obs:
                    verdict = 'refused-unobservable'
                    row['rej_unobs'] += 1
                elif rule == 'ambiguous':
                    verdict = 'refused-ambiguous'
                    row['rej_ambig'] += 1
                elif correct:
                    verdict = f'CORRECT-REFUSED ({rule})'
                    row['rej_correct_lost'] += 1
                    lost_rules[rule] += 1
                else:
                    verdict = f'not found ({rule})'
                    row['rej_not_found'] += 1
                    lost_rules[f'{rule}, pose wrong'] += 1
        measures = _measures(res) if res is not None else 'no result'
        print(f'{split} {pair.name} [{pair.category}] {verdict}{errs} | {measures} | '
              f'{message} | {ms[-1]:.0f} ms', file=log, flush=True)
    judged = row['positives'] - row['rej_unobs'] - row['rej_ambig']
    row['recall'] = row['acc_ok'] / judged if judged else float('nan')
    row['median_ms'] = float(np.median(ms)) if ms else float('nan')
    row['lost_rules'] = ', '.join(f'{k} {v}' for k, v in lost_rules.most_common()) or '-'
    return row


HEADER = ('| class | profile | pairs | pos | acc-ok | acc-wrong | rej-ok unobs | rej-ok ambig '
          '| rej-lost correct | rej-lost not found | no-ov refused | recall | median ms '
          '| rules that refused |')


def table_line(name: str, profile: str, r: dict) -> str:
    return (f'| {name} | {profile} | {r["pairs"]} | {r["positives"]} | {r["acc_ok"]} '
            f'| {r["acc_wrong"]} | {r["rej_unobs"]} | {r["rej_ambig"]} '
            f'| {r["rej_correct_lost"]} | {r["rej_not_found"]} '
            f'| {r["no_overlap_refused"]}/{r["no_overlap"]} | {r["recall"]:.2f} '
            f'| {r["median_ms"]:.0f} | {r["lost_rules"]} |')


def livox_line(directory: str, overrides: dict, log) -> str:
    """The Livox pair has no truth: its decision and pose, to be judged apart."""
    pair = livox_pair(directory)
    if pair is None:
        return f'Livox pair: none under {directory}'
    lines = []
    for profile in ('auto', 'outdoor', 'indoor'):
        t0 = time.perf_counter()
        try:
            res = Registrators(profile, overrides).for_pair(*pair).register(*pair)
            text = (f'{"accepted" if res.success else "refused"}, t = '
                    f'{np.round(res.transform[:3, 3], 2).tolist()} | {_measures(res)} | '
                    f'{res.message}')
        except ValueError as exc:
            text = f'input refused: {exc}'
        lines.append(f'Livox pair (no truth), {profile}: {text} '
                     f'({1e3 * (time.perf_counter() - t0):.0f} ms)')
        print(lines[-1], file=log, flush=True)
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--classes', default=','.join(CLASSES),
                    help=f'comma-separated, of {",".join(CLASSES)}')
    ap.add_argument('--split', default='test', choices=SPLITS)
    ap.add_argument('--profile', default='auto',
                    help="auto (the default: scales measured per pair) or one preset for all "
                         "classes; '' = the class's preset (outdoor LiDAR, indoor cameras)")
    ap.add_argument('--livox', default='data/livox_g3reg',
                    help="folder with the Livox source.pcd / target.pcd; '' = skip")
    add_set_option(ap, 'acceptance.max_free_space=0.1')
    args = ap.parse_args(argv)
    overrides = parse_sets(args.set)
    names = [n for n in args.classes.split(',') if n]
    unknown = [n for n in names if n not in CLASSES]
    if unknown:
        ap.error(f'unknown class(es) {unknown}: choose of {tuple(CLASSES)}')
    print(HEADER)
    print('|' + '---|' * HEADER.count(' | ') + '---|')
    for name in names:
        profile = args.profile or CLASSES[name].profile
        row = run_class(name, args.split, profile, overrides, sys.stderr)
        print(table_line(name, profile, row), flush=True)
    if args.livox:
        print()
        print(livox_line(args.livox, overrides, sys.stderr))
    return 0


if __name__ == '__main__':
    sys.exit(main())
