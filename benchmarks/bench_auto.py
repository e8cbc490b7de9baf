"""Profile auto against the right preset on the bundled pairs: scale, decision, error, time.

    python -m benchmarks.bench_auto [--out results/bench_auto.md] [--classes spin16,solid_state]

Pairs: data/pairs.json (3DMatch, KITTI), MulRan keyframes 8 -> 4 and 16 -> 12 (SLAM reference,
data/README.md) and the Livox pair (no truth). Each pair runs under `auto` (the default: scale
measured, nearest preset) and under the preset its data belongs to, alternately in the same
process; ms is wall time of resolve_auto + Registrator.register (features included), one run,
on whatever load the machine has: compare within a row only. --classes adds one row per
synthetic sensor class (learning/sensor_sets.py, test split, synthetic pairs only): decisions
under auto and under the class's preset (no observability ruling: bench_sensors has it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

import numpy as np

from gpinet_ros.core.auto import resolve_auto
from gpinet_ros.core.config import load_config
from gpinet_ros.core.io import read_points
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.profiles import success_thresholds

DATA = Path(__file__).resolve().parents[1] / 'data'


def _pairs():
    for p in json.loads((DATA / 'pairs.json').read_text()):
        yield p['name'], DATA / p['src'], DATA / p['tgt'], np.array(p['T_src_to_tgt']), \
            p['profile']
    poses = np.loadtxt(DATA / 'mulran_kaist03' / 'slam_poses.txt').reshape(-1, 3, 4)
    H = np.tile(np.eye(4), (len(poses), 1, 1))
    H[:, :3] = poses
    scans = DATA / 'mulran_kaist03' / 'scans'
    for j, i in ((8, 4), (16, 12)):
        yield (f'mulran_kaist03/{j}_to_{i}', scans / f'{j:06d}.pcd', scans / f'{i:06d}.pcd',
               np.linalg.inv(H[i]) @ H[j], 'outdoor')
    livox = DATA / 'livox_g3reg'
    yield 'livox_g3reg (no truth)', livox / 'source.pcd', livox / 'target.pcd', None, 'outdoor'


def _run(profile: str, src: np.ndarray, tgt: np.ndarray, T):
    t0 = time.perf_counter()
    config, report = resolve_auto(load_config(profile), src, tgt)
    result = Registrator(config).register(src, tgt)
    ms = 1e3 * (time.perf_counter() - t0)
    if T is None:
        verdict = 'accepted' if result.success else 'refused'
    else:
        re, te = result.errors(T)
        max_re, max_te = success_thresholds(config.profile)
        right = re < max_re and te < max_te
        verdict = (f'{"accepted" if result.success else "refused"} '
                   f'{"correct" if right else "wrong"} ({re:.2f} deg, {100 * te:.1f} cm)')
    scale = (f'{report.scale:.3f} -> {report.preset}' if report is not None
             else f'{config.preprocess.voxel_size:g} (preset)')
    return scale, verdict, ms


def _class_counts(name: str, profile: str) -> str:
    """'acc-ok a, acc-wrong w, refused r of n (median ms)' of one class under `profile`."""
    from gpinet_ros.learning.sensor_sets import synthetic_pairs

    counts, ms = {'acc-ok': 0, 'acc-wrong': 0, 'refused': 0, 'input refused': 0}, []
    for pair in synthetic_pairs(name, 'test'):
        t0 = time.perf_counter()
        try:
            config, _ = resolve_auto(load_config(profile), pair.src, pair.tgt)
            result = Registrator(config).register(pair.src, pair.tgt)
        except ValueError:
            counts['input refused'] += 1
            continue
        finally:
            ms.append(1e3 * (time.perf_counter() - t0))
        if not result.success:
            counts['refused'] += 1
            continue
        right = pair.T_target_source is not None and all(
            e < m for e, m in zip(result.errors(pair.T_target_source),
                                  success_thresholds(config.profile)))
        counts['acc-ok' if right else 'acc-wrong'] += 1
    return f'{", ".join(f"{k} {v}" for k, v in counts.items())} ({np.median(ms):.0f} ms)'


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='bench_auto', description=__doc__.splitlines()[0])
    p.add_argument('--out', default='', help='also write the table to this file')
    p.add_argument('--classes', default='', help='sensor classes to add (comma-separated)')
    p.add_argument('--no-pairs', action='store_true', help='skip the bundled pairs')
    args = p.parse_args(argv)
    lines = [] if args.no_pairs else [
        '| pair | auto: scale (m) -> preset | auto: decision | auto ms | preset | '
        'preset: decision | preset ms |', '|---|---|---|---|---|---|---|']
    for name, src_path, tgt_path, T, preset in () if args.no_pairs else _pairs():
        src, tgt = read_points(src_path), read_points(tgt_path)
        a_scale, a_verdict, a_ms = _run('auto', src, tgt, T)
        _, p_verdict, p_ms = _run(preset, src, tgt, T)
        lines.append(f'| {name} | {a_scale} | {a_verdict} | {a_ms:.0f} | {preset} | '
                     f'{p_verdict} | {p_ms:.0f} |')
        print(lines[-1], flush=True)
    if args.classes:
        from gpinet_ros.learning.sensor_sets import CLASSES

        lines += ['', '| class (test split, synthetic) | pairs (positives) | auto | preset | '
                  'preset: decisions |', '|---|---|---|---|---|']
    for name in filter(None, args.classes.split(',')):
        cls = CLASSES[name]
        positives = sum(c for _, _, c in cls.plan)
        auto = _class_counts(name, 'auto')
        preset = _class_counts(name, cls.profile)
        lines.append(f'| {name} | {positives + cls.no_overlap} ({positives}) | {auto} | '
                     f'{cls.profile} | {preset} |')
        print(lines[-1], flush=True)
    text = '\n'.join(lines) + '\n'
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
