"""Training data: a sharded cache of FPFH correspondences on synthetic pairs, and its Dataset.

The cache runs the pipeline's real front end (compute_features -> match_features ->
correspondence_xyz) on ray-cast scan pairs (learning.synthetic), so the outliers have the structure
FPFH gives on real scans. One shard (.npz) holds up to `shard_size` pairs, ragged:

    corr (sum K, 6) float32   raw [src xyz | tgt xyz], each in its own sensor frame
    labels (sum K,) uint8     |T p_src - p_tgt| < inlier_threshold
    offsets (P + 1,) int64    pair p owns rows offsets[p]:offsets[p + 1]
    T (P, 4, 4) float32       T_target_source (maps corr[:, :3] into the frame of corr[:, 3:])
    overlap, inlier_ratio (P,) float32;  index (P,) int64
    difficulty, sensor, scene (P,) str; rotated (P,) bool   the pair's recipe (curriculum)
    inlier_threshold, profile, split, seed, hard_share (scalars)

Build:  gpinet-make-data --profile outdoor --out cache/outdoor/train --num-pairs 1500
        gpinet-make-data --profile outdoor --out cache/outdoor/val --num-pairs 128 --split val
        gpinet-make-data --profile outdoor --out cache/outdoor/hard --num-pairs 128 --split hard
The train and val splits mix easy and hard pairs (--hard-share, default 0.6); the hard split
is hard pairs only (a fixed validation set reported per difficulty bin, see HARD_BINS).
(or `python -m gpinet_ros.learning.data ...`). Reruns skip shards that exist.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from ..core.cli_common import run_command
from ..core.geometry import inlier_labels, rotation_about_random_axis, uniform_rotation
from ..core.profiles import PROFILES

SPLITS = {'train': 0, 'val': 1, 'hard': 2}   # separate seed streams: never a shared scene
SHARD_SIZE = 64
GENERATOR = 'gpinet_ros.learning.synthetic v2 (curriculum)'
HARD_SHARE = 0.6                    # share of hard pairs in train / val
# Difficulty bins of the hard split (by FPFH inlier ratio, then by overlap): (name, key, lo, hi)
HARD_BINS = (('inliers <1%', 'inlier_ratio', 0.0, 0.01),
             ('inliers 1-2%', 'inlier_ratio', 0.01, 0.02),
             ('inliers 2-5%', 'inlier_ratio', 0.02, 0.05),
             ('inliers >=5%', 'inlier_ratio', 0.05, 1.01),
             ('overlap <25%', 'overlap', 0.0, 0.25),
             ('overlap 25-40%', 'overlap', 0.25, 0.40),
             ('overlap >=40%', 'overlap', 0.40, 1.01))


def split_hard_share(split: str, hard_share: float | None) -> float:
    """The hard split is all hard; the others default to HARD_SHARE."""
    if split == 'hard':
        return 1.0
    return HARD_SHARE if hard_share is None else float(hard_share)


def pair_seed(seed: int, split: str, index: int) -> np.random.SeedSequence:
    if split not in SPLITS:
        raise ValueError(f'unknown split {split!r}: choose one of {tuple(SPLITS)}')
    return np.random.SeedSequence([int(seed), SPLITS[split], int(index)])


def make_record(profile: str, config, rng_seed, hard_share: float = 0.0) -> dict:
    """One synthetic pair through the front end: corr, labels, T, overlap, inlier_ratio and
    its recipe (difficulty, sensor, scene, rotated). hard_share 0 gives the plain easy pair of
    generate_pair(profile, rng) (same seed, same pair)."""
    from ..core.correspondences import correspondence_xyz, match_features
    from ..core.features import compute_features
    from .synthetic import generate_pair
    from .synthetic.curriculum import draw_recipe, recipe_pair

    rng = np.random.default_rng(rng_seed)
    if hard_share > 0:
        recipe = draw_recipe(profile, rng, hard_share)
        pair = recipe_pair(profile, recipe, rng)
        kind = (recipe.difficulty, recipe.sensor, recipe.scene, recipe.rotate)
    else:
        pair = generate_pair(profile, rng)
        kind = ('easy', 'default', 'default', False)
    src_f = compute_features(pair.src, config)
    tgt_f = compute_features(pair.tgt, config)
    pairs = match_features(src_f, tgt_f, mutual=config.correspondences.mutual)
    corr = correspondence_xyz(src_f, tgt_f, pairs)
    labels = inlier_labels(corr, pair.T_target_source, config.nsm.inlier_threshold)
    return {'corr': corr, 'labels': labels.astype(np.uint8), 'T': pair.T_target_source,
            'overlap': pair.overlap, 'inlier_ratio': float(labels.mean()) if len(labels) else 0.,
            'difficulty': kind[0], 'sensor': kind[1], 'scene': kind[2], 'rotated': kind[3]}


def shard_path(out_dir: Path, shard: int) -> Path:
    return Path(out_dir) / f'shard_{shard:05d}.npz'


def _build_shard(args) -> tuple[int, dict]:
    profile, out_dir, shard, lo, hi, seed, split, threads, hard_share = args
    from ..core.config import profile_config, with_overrides

    cfg = profile_config(profile)
    if threads:                 # --threads bounds small_gicp's threads too (normals, KD-trees)
        torch.set_num_threads(threads)
        cfg = with_overrides(cfg, {'refine.num_threads': threads})
    t0 = time.perf_counter()
    recs, failed = [], 0
    for i in range(lo, hi):
        try:
            recs.append((i, make_record(profile, cfg, pair_seed(seed, split, i), hard_share)))
        except ValueError:          # no valid pair for this seed (rare): leave a hole
            failed += 1
    if not recs:
        raise ValueError(f'shard {shard}: no pair could be generated')
    counts = [len(r['corr']) for _, r in recs]
    data = {
        'corr': np.concatenate([r['corr'] for _, r in recs]).astype(np.float32),
        'labels': np.concatenate([r['labels'] for _, r in recs]).astype(np.uint8),
        'offsets': np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        'T': np.stack([r['T'] for _, r in recs]).astype(np.float32),
        'overlap': np.array([r['overlap'] for _, r in recs], np.float32),
        'inlier_ratio': np.array([r['inlier_ratio'] for _, r in recs], np.float32),
        'index': np.array([i for i, _ in recs], np.int64),
        'difficulty': np.array([r['difficulty'] for _, r in recs], np.str_),
        'sensor': np.array([r['sensor'] for _, r in recs], np.str_),
        'scene': np.array([r['scene'] for _, r in recs], np.str_),
        'rotated': np.array([r['rotated'] for _, r in recs], bool),
        'inlier_threshold': np.float64(cfg.nsm.inlier_threshold),
        'profile': np.str_(profile), 'split': np.str_(split), 'seed': np.int64(seed),
        'hard_share': np.float64(hard_share),
    }
    path = shard_path(out_dir, shard)
    tmp = path.with_suffix('.tmp.npz')
    np.savez_compressed(tmp, **data)
    os.replace(tmp, path)           # atomic: a killed run never leaves a half shard
    dt = time.perf_counter() - t0
    return shard, {'pairs': len(recs), 'failed': failed, 'seconds': dt,
                   'inlier_ratio': data['inlier_ratio'], 'overlap': data['overlap'],
                   'num_corr': np.array(counts)}


def _summary(ratios: np.ndarray, overlaps: np.ndarray) -> str:
    if len(ratios) == 0:
        return 'no pairs'
    q = np.percentile(ratios, [10, 50, 90])
    return (f'inlier ratio mean {ratios.mean():.3f} p10/p50/p90 {q[0]:.3f}/{q[1]:.3f}/'
            f'{q[2]:.3f}, <5%: {np.mean(ratios < 0.05):.0%}; overlap mean {overlaps.mean():.2f}')


def build_cache(profile: str, out_dir, num_pairs: int, seed: int = 0, num_workers: int = 1, *,
                split: str = 'train', start: int = 0, shard_size: int = SHARD_SIZE,
                threads: int = 1, hard_share: float | None = None, log=print) -> list[Path]:
    """Write shards for pairs [0, num_pairs) (skipping existing shards); return all shard paths.

    Pair i is generated from SeedSequence([seed, split id, i]), so a cache is reproducible,
    resumable and extendable (raise num_pairs and rerun). start: first pair to build (rounded
    down to its shard), to split one cache across several processes. hard_share: share of
    hard pairs (curriculum recipes); None = HARD_SHARE, and always 1 for the hard split.
    """
    from ..core.config import profile_config

    profile_config(profile)         # validates the name
    if num_pairs < 1 or shard_size < 1:
        raise ValueError('num_pairs and shard_size must be >= 1')
    pair_seed(seed, split, 0)       # validates the split
    hard_share = split_hard_share(split, hard_share)
    if not 0 <= hard_share <= 1:
        raise ValueError(f'hard_share = {hard_share} must be in [0, 1]')
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from ..core.config import flatten

    cfg = flatten(profile_config(profile))
    meta = {'profile': profile, 'split': split, 'seed': seed, 'num_pairs': num_pairs,
            'shard_size': shard_size, 'generator': GENERATOR, 'hard_share': hard_share,
            'front_end': {k: v for k, v in cfg.items()
                          if k.split('.')[0] in ('preprocess', 'features', 'correspondences')
                          or k == 'nsm.inlier_threshold'}}
    meta_path = out_dir / 'meta.json'
    if meta_path.exists() and any(out_dir.glob('shard_*.npz')):
        old = json.loads(meta_path.read_text())
        for key in ('profile', 'split', 'seed', 'shard_size', 'generator', 'front_end',
                    'hard_share'):
            if old.get(key) != meta[key]:
                raise ValueError(f'{out_dir}: existing shards were built with another {key} '
                                 f'({old.get(key)!r}); use a new folder')
    meta_path.write_text(json.dumps(meta, indent=1))
    n_shards = -(-num_pairs // shard_size)
    jobs = [(profile, str(out_dir), s, s * shard_size, min((s + 1) * shard_size, num_pairs),
             seed, split, threads, hard_share)
            for s in range(start // shard_size, n_shards) if not shard_path(out_dir, s).exists()]
    log(f'{profile}/{split}: {n_shards} shards of {shard_size} pairs in {out_dir}, '
        f'{len(jobs)} to build')
    ratios, overlaps, t_start, done = [], [], time.perf_counter(), 0
    if num_workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        pool = mp.get_context('spawn').Pool(num_workers)
        results = pool.imap_unordered(_build_shard, jobs)
    else:
        pool, results = None, map(_build_shard, jobs)
    try:
        for shard, st in results:
            done += st['pairs']
            ratios.append(st['inlier_ratio'])
            overlaps.append(st['overlap'])
            log(f'shard {shard}: {st["pairs"]} pairs ({st["failed"]} failed) in '
                f'{st["seconds"]:.0f} s = {st["seconds"] / max(st["pairs"], 1):.2f} s/pair, '
                f'K mean {st["num_corr"].mean():.0f}; '
                f'{_summary(st["inlier_ratio"], st["overlap"])}', flush=True)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    if done:
        wall = time.perf_counter() - t_start
        log(f'built {done} pairs in {wall:.0f} s ({wall / done:.2f} s/pair wall); '
            f'{_summary(np.concatenate(ratios), np.concatenate(overlaps))}', flush=True)
    return sorted(out_dir.glob('shard_*.npz'))


def load_shards(cache_dir) -> dict:
    """All shards of a cache concatenated: corr, labels, offsets, T, overlap, inlier_ratio,
    index, inlier_threshold."""
    paths = sorted(Path(cache_dir).glob('shard_*.npz'))
    if not paths:
        raise ValueError(f'{cache_dir}: no shard_*.npz files (point at a split folder)')
    parts = [dict(np.load(p)) for p in paths]
    thr = {float(p['inlier_threshold']) for p in parts}
    if len(thr) != 1:
        raise ValueError(f'{cache_dir}: shards disagree on the inlier threshold {sorted(thr)}')
    base, offsets = 0, [np.zeros(1, np.int64)]
    for p in parts:
        offsets.append(p['offsets'][1:] + base)
        base += int(p['offsets'][-1])

    def column(key, fill):
        # Shards written before the curriculum (generator v1) hold easy pairs only.
        return np.concatenate([p[key] if key in p else np.full(len(p['T']), fill)
                               for p in parts])

    return {'corr': np.concatenate([p['corr'] for p in parts]),
            'labels': np.concatenate([p['labels'] for p in parts]),
            'offsets': np.concatenate(offsets),
            'T': np.concatenate([p['T'] for p in parts]),
            'overlap': np.concatenate([p['overlap'] for p in parts]),
            'inlier_ratio': np.concatenate([p['inlier_ratio'] for p in parts]),
            'index': np.concatenate([p['index'] for p in parts]),
            'difficulty': column('difficulty', 'easy'), 'sensor': column('sensor', 'default'),
            'scene': column('scene', 'default'), 'rotated': column('rotated', False),
            'inlier_threshold': thr.pop(), 'profile': str(parts[0]['profile'])}


def describe_cache(cache_dir) -> str:
    """One line about a cache split: pairs, correspondences, inlier ratio and overlap."""
    d = load_shards(cache_dir)
    k = np.diff(d['offsets'])
    hard = d['difficulty'] == 'hard'
    return (f'{cache_dir}: {d["profile"]}, {len(k)} pairs ({hard.sum()} hard), K mean '
            f'{k.mean():.0f} (min {k.min()}), threshold {d["inlier_threshold"]} m; '
            f'{_summary(d["inlier_ratio"], d["overlap"])}')


class CorrespondenceDataset(Dataset):
    """Fixed-size correspondence sets from a cache split, with on-the-fly augmentation.

    Yields {'corr': (N, 6) float32, 'labels': (N,) float32, 'T': (4, 4) float32} where T maps
    corr[:, :3] onto corr[:, 3:] for the inliers; labels are recomputed from the final corr and T
    (so they always agree with them, jitter included).
    Augmentation: source half rotated (uniform on SO(3) at max_angle_deg 180, the default; else
    up to max_angle_deg about a random axis) and shifted up to
    max_translation per axis, T updated; Gaussian jitter on both halves; swap with swap_prob.
    Randomness comes from (seed, epoch, index, draws of index since set_epoch): with
    set_epoch every (epoch, index) is reproducible (bit-for-bit resume); without it repeated
    draws still differ. Without augmentation the subset per index is fixed.
    """

    def __init__(self, cache_dir, num_correspondences: int, augment: bool = True, seed: int = 0,
                 *, max_angle_deg: float = 180.0, max_translation: float = 0.5,
                 jitter: float = 0.005, swap_prob: float = 0.5) -> None:
        if num_correspondences < 1:
            raise ValueError('num_correspondences must be >= 1')
        self.data = load_shards(cache_dir)
        self.num_correspondences = int(num_correspondences)
        self.augment, self.seed, self.epoch = augment, int(seed), 0
        self.max_angle_deg, self.max_translation = max_angle_deg, max_translation
        self.jitter, self.swap_prob = jitter, swap_prob
        self.inlier_threshold = self.data['inlier_threshold']
        self._draws: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self.data['T'])

    @property
    def difficulty(self) -> np.ndarray:
        """(len,) str: 'easy' or 'hard' per pair (the curriculum reads it)."""
        return self.data['difficulty']

    def info(self, index: int) -> dict:
        """What is known about one pair: inlier_ratio, overlap, difficulty, sensor, scene."""
        d = self.data
        return {'inlier_ratio': float(d['inlier_ratio'][index]),
                'overlap': float(d['overlap'][index]), 'difficulty': str(d['difficulty'][index]),
                'sensor': str(d['sensor'][index]), 'scene': str(d['scene'][index]),
                'rotated': bool(d['rotated'][index])}

    def set_epoch(self, epoch: int) -> None:
        """Augmentation of (epoch, index) is then fixed, so a resumed run repeats it exactly."""
        self.epoch = int(epoch)
        self._draws.clear()

    def state_dict(self) -> dict:
        """What a resumed run needs to draw the same augmentations mid-epoch."""
        return {'epoch': self.epoch, 'draws': dict(self._draws)}

    def load_state_dict(self, state: dict) -> None:
        # '_draws' is how checkpoints written before state_dict() existed stored it.
        self.epoch = int(state.get('epoch', self.epoch))
        draws = state.get('draws', state.get('_draws', {}))
        self._draws = {int(k): int(v) for k, v in draws.items()}

    def pair(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw (corr (K, 6), labels (K,), T (4, 4)) of one cached pair."""
        lo, hi = self.data['offsets'][index], self.data['offsets'][index + 1]
        return self.data['corr'][lo:hi], self.data['labels'][lo:hi], self.data['T'][index]

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < len(self):
            raise IndexError(index)
        corr, _, T = self.pair(index)
        if self.augment:
            n = self._draws.get(index, 0)
            self._draws[index] = n + 1
            rng = np.random.default_rng([self.seed, self.epoch, index, n])
        else:
            rng = np.random.default_rng([self.seed, index])
        k, n_out = len(corr), self.num_correspondences
        rows = rng.choice(k, n_out, replace=k < n_out)
        c = corr[rows].astype(np.float64)
        src, tgt, T = c[:, :3], c[:, 3:], T.astype(np.float64)
        if self.augment:
            A = np.eye(4)
            A[:3, :3] = (uniform_rotation(rng) if self.max_angle_deg >= 180.0
                         else rotation_about_random_axis(rng, self.max_angle_deg))
            A[:3, 3] = rng.uniform(-self.max_translation, self.max_translation, 3)
            src = src @ A[:3, :3].T + A[:3, 3]
            T = T @ np.linalg.inv(A)            # maps the moved source onto the target
            if self.jitter > 0:
                j = np.clip(rng.normal(0, self.jitter, (2, n_out, 3)), -3 * self.jitter,
                            3 * self.jitter)
                src, tgt = src + j[0], tgt + j[1]
            if rng.random() < self.swap_prob:
                src, tgt, T = tgt, src, np.linalg.inv(T)
        corr32 = np.concatenate([src, tgt], 1).astype(np.float32)
        T32 = T.astype(np.float32)
        labels = inlier_labels(corr32, T32, self.inlier_threshold)
        return {'corr': torch.from_numpy(corr32), 'labels': torch.from_numpy(labels.astype(
            np.float32)), 'T': torch.from_numpy(T32)}


def judged_split(cache_dir, profile: str) -> CorrespondenceDataset:
    """A cached split as the hard sets are judged (learning.evaluate_hard, and the trainer's
    hard split): every pair at the profile's keypoint budget, no augmentation, seed 0."""
    from ..core.config import profile_config

    return CorrespondenceDataset(cache_dir, profile_config(profile).features.num_keypoints,
                                 augment=False)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='gpinet-make-data', description=__doc__.split('\n')[0])
    p.add_argument('--profile', choices=PROFILES)
    p.add_argument('--out', required=True, help='cache folder of one split (shards go here)')
    p.add_argument('--num-pairs', type=int)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--split', default='train', choices=tuple(SPLITS),
                   help='seed stream; val and hard never share a scene with train')
    p.add_argument('--hard-share', type=float, help=f'share of hard pairs (default '
                   f'{HARD_SHARE}; the hard split is all hard; 0 = the v1 easy pairs)')
    p.add_argument('--start', type=int, default=0, help='first pair index (rounded to a shard)')
    p.add_argument('--shard-size', type=int, default=SHARD_SIZE)
    p.add_argument('--workers', type=int, default=1, help='processes (one core each)')
    p.add_argument('--threads', type=int, default=1,
                   help='torch and small_gicp threads per process')
    p.add_argument('--summary', action='store_true', help='only describe the existing cache')
    args = p.parse_args(argv)
    return run_command('gpinet-make-data', lambda: _make_data(args))


def _make_data(args: argparse.Namespace) -> int:
    if args.summary:
        print(describe_cache(args.out))
        return 0
    if args.profile is None or args.num_pairs is None:
        raise ValueError('--profile and --num-pairs are required to build a cache')
    build_cache(args.profile, args.out, args.num_pairs, args.seed, args.workers,
                split=args.split, start=args.start, shard_size=args.shard_size,
                threads=args.threads, hard_share=args.hard_share)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())


def collate(items: Sequence[Mapping[str, Any]]) -> dict[str, torch.Tensor]:
    """A batch of dataset items: corr, labels and T stacked as float32 tensors."""
    return {k: torch.stack([torch.as_tensor(it[k], dtype=torch.float32) for it in items])
            for k in ('corr', 'labels', 'T')}
