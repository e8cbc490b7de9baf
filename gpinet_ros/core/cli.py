"""`gpinet-register SRC TGT`: register two point-cloud files without ROS."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .cli_common import add_set_option, parse_sets, run_command
from .config import METHODS
from .profiles import AUTO, PIPELINE_DEFAULT, PROFILES

PROG = 'gpinet-register'


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description='Register SRC onto TGT (.ply .pcd .bin .npy). Prints the 4x4 transform '
                    'that maps SRC points into TGT\'s frame.')
    p.add_argument('src')
    p.add_argument('tgt')
    p.add_argument('--profile', default=PIPELINE_DEFAULT,
                   help=f'{AUTO} (scales measured on the pair, the rest from the nearest '
                   f'preset) | {" | ".join(PROFILES)} | a YAML/params file (default: '
                   f'{PIPELINE_DEFAULT}); fields given by a file or --set win over auto\'s')
    p.add_argument('--method', choices=METHODS,
                   help='estimator.method, the inlier scorer (default: from the profile)')
    p.add_argument('--weights', help='GPI-Net weights file (.pt) for --method gpinet')
    add_set_option(p, 'nsm.inlier_threshold=0.2')
    p.add_argument('--gt', help='4x4 reference transform (text file) to report errors against')
    p.add_argument('--top-k', type=int, default=None, metavar='K',
                   help='also return the K best distinct verified hypotheses '
                        '(effort.top_k; JSON "alternatives")')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--plot', metavar='PNG',
                   help='write a figure: top and side view before and after, correspondences, '
                        'confidence or the reason of a refusal (needs matplotlib)')
    p.add_argument('--save-aligned', metavar='PATH',
                   help='write SRC moved by the estimate (.ply .pcd .bin .npy), also when '
                        'the registration was refused')
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(PROG, lambda: _register(args))


def _register(args: argparse.Namespace) -> int:
    from .auto import resolve_auto
    from .config import config_from_flat, requested_flat
    from .io import read_points
    from .pipeline import Registrator

    overrides = parse_sets(args.set)
    if args.method:
        overrides['estimator.method'] = args.method
    if args.weights:
        overrides['estimator.weights'] = args.weights
    if args.top_k is not None:
        overrides['effort.top_k'] = args.top_k
    flat = requested_flat(args.profile, overrides)
    config = config_from_flat(flat)
    _check_outputs(args)
    src, tgt = read_points(args.src), read_points(args.tgt)
    T_gt = _read_matrix(args.gt) if args.gt else None
    config, scale = resolve_auto(config, src, tgt, explicit=set(flat) - {'profile'})
    result = Registrator(config).register(src, tgt)
    report = {
        'profile': config.profile,
        'scale': scale.summary() if scale is not None else None,
        'transform': result.transform.tolist(),
        'success': result.success,
        'message': result.message,
        'method': result.method,
        'num_correspondences': result.num_correspondences,
        'num_inliers': result.num_inliers,
        'inlier_ratio': result.inlier_ratio,
        'agreement': result.agreement,
        'confidence': result.confidence_score,
        'verification': _verification(result.verification),
        'score_gap': result.score_gap,
        'confidence_gap': result.confidence_gap,
        'attempts': list(result.attempts),
        'timings_ms': {k: round(v, 2) for k, v in result.timings_ms.items()},
    }
    if config.effort.top_k > 1:
        report['alternatives'] = [
            {'transform': h.transform.tolist(), 'num_inliers': h.num_inliers,
             'confidence': h.verification.confidence,
             'verification': _verification(h.verification)} for h in result.alternatives]
    if T_gt is not None:
        re, te = result.errors(T_gt)
        report.update(rotation_error_deg=re, translation_error_m=te)
    if args.save_aligned:
        from .geometry import transform_points
        from .io import write_points

        write_points(args.save_aligned, transform_points(result.transform, src))
    if args.plot:
        _plot(args.plot, src, tgt, result)
    if args.json:
        print(json.dumps(report))
    else:
        _print_human(report)
    if not result.success:
        print(f'{PROG}: registration rejected: {result.message}', file=sys.stderr)
        return 1
    return 0


def _verification(v) -> dict | None:
    if v is None:
        return None
    return {'confidence': v.confidence, 'accepted': v.accepted, 'reason': v.reason,
            'note': v.note, 'time_ms': round(v.time_ms, 2), **v.measurements}


def _read_matrix(path: str) -> np.ndarray:
    """A 4x4 matrix from a text file; a 3DMatch gt.log entry (header line + 4 rows) works."""
    try:
        rows = [r.split() for r in open(path).read().strip().splitlines()]
    except OSError as exc:
        raise ValueError(f'{path}: cannot read ({exc.strerror})') from None
    rows = [r for r in rows if len(r) == 4][-4:]
    try:
        T = np.array(rows, dtype=np.float64)
    except ValueError:
        raise ValueError(f'{path}: not a 4x4 matrix') from None
    if T.shape != (4, 4):
        raise ValueError(f'{path}: not a 4x4 matrix')
    return T


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse an output path that cannot be written before the registration runs."""
    from pathlib import Path

    from .io import SUFFIXES

    for option, path, suffixes in (('--plot', args.plot, ('.png',)),
                                   ('--save-aligned', args.save_aligned, SUFFIXES)):
        if not path:
            continue
        if Path(path).suffix.lower() not in suffixes:
            raise ValueError(f'{option} {path}: expected a {" / ".join(suffixes)} file')
        if not Path(path).absolute().parent.is_dir():
            raise ValueError(f'{option} {path}: folder {Path(path).parent} does not exist')


def _plot(path: str, src: np.ndarray, tgt: np.ndarray, result) -> None:
    try:
        from gpinet_ros.offline.plots import pair_figure    # deferred: matplotlib is an extra
    except ImportError as exc:
        raise ValueError(f'--plot needs matplotlib (pip install matplotlib): {exc}') from None
    verdict = (f'accepted, confidence {result.confidence_score:.3f}' if result.success else
               f'refused (confidence {result.confidence_score:.3f}): {result.message}')
    title = (f'{PROG}: {result.num_inliers} / {result.num_correspondences} inliers, '
             f'{verdict}')
    pair_figure(path, src, tgt, result.transform, result.correspondences, result.inlier_mask,
                result.success, title)


def _print_human(report: dict) -> None:
    np.set_printoptions(precision=6, suppress=True)
    print(f'method      {report["method"]}   success {report["success"]}  ({report["message"]})')
    print(f'inliers     {report["num_inliers"]} / {report["num_correspondences"]} '
          f'(ratio {report["inlier_ratio"]:.3f}, hypothesis agreement {report["agreement"]:.2f})')
    v = report['verification']
    attempts = f'score gap {report["score_gap"]:.2f}; attempts {",".join(report["attempts"])}'
    if v and 'overlap_src' in v:
        print(f'confidence  {report["confidence"]:.3f}  (overlap {v["overlap_src"]:.2f} / '
              f'{v["overlap_tgt"]:.2f}, rmse {v["rmse"]:.3f} m, normals '
              f'{v["normal_agreement"]:.2f}, free-space excess '
              f'{v["free_space_excess"]:.3f}; {attempts})')
        if v.get('note'):
            print(f'            {v["note"]}')
    elif v:         # refused before the dense clouds were measured (pre-filter, bad pose)
        print(f'confidence  {report["confidence"]:.3f}  (not measured: {v["reason"]}; '
              f'{attempts})')
    else:
        print(f'confidence  none  (no pose was estimated; {attempts})')
    for i, alt in enumerate(report.get('alternatives', [])):
        print(f'alternative {i}: confidence {alt["confidence"]:.3f}, '
              f'{alt["num_inliers"]} inliers')
    print('transform T_target_source (maps SRC points into the frame of TGT)')
    print(np.array(report['transform']))
    if 'rotation_error_deg' in report:
        print(f'error vs reference: rotation {report["rotation_error_deg"]:.3f} deg, '
              f'translation {100 * report["translation_error_m"]:.2f} cm')
    stages = ', '.join(f'{k} {v:.0f}' for k, v in report['timings_ms'].items())
    print(f'timings ms  {stages}')
    scale = report['scale']
    print(f'scale       {scale["text"]}' if scale else f'profile     {report["profile"]}')


if __name__ == '__main__':
    sys.exit(main())
