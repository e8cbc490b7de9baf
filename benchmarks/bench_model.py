"""Inference time of GPI-Net variants on the CPU: a table over N correspondences.

    python -m benchmarks.bench_model [--threads 2] [--sizes 250 500 1000 2500 5000] [--repeats 5]
                                     [--cpu-time] [--variants shipped]

Times one `GPINet.score` call (both passes, pass-1 NSM included) under torch.inference_mode,
after one warm-up, in five modes measured in the same run, interleaved call by call so that
load from other processes hits all of them alike:
  reference  the computation before any speed work: one-shot N x N attention, IN and BN as two
             passes, the model builds its own spatial-consistency matrix;
  blocked    dense attention in blocks of query rows (layers.ATTENTION_TILE), own matrix;
  blocked+M  blocked, with the matrix estimate_pose has already built for the NSM (its cost is
             not counted: the pipeline pays it with or without the network) -- the default
             computation before the sparse attention;
  sparse     masked attention on M_sc's nonzeros (model/sparse.py, exact) where the mask is
             sparse enough, blocked otherwise, IN and BN fused in one pass; own matrix;
  sparse+M   sparse, with the pipeline's matrix: what estimate_pose runs now.
The mask's density follows the correspondences' inlier ratio (--inlier-ratio; 30% gives
about 10% nonzeros, like indoor FPFH pairs; outdoor LiDAR pairs have about 2%).
Cells are the minimum of `repeats` calls (the least disturbed one: the machine is shared),
wall clock, or process CPU time with --cpu-time (robust to other processes taking the cores;
meaningful with --threads 1). Random weights: speed does not depend on training.
"""

from __future__ import annotations

import argparse
from contextlib import contextmanager
import sys
import time

import torch

from gpinet_ros.core.model import GPINet, ModelConfig, embedding, layers, sparse
from gpinet_ros.core.nsm import spatial_compatibility

VARIANTS = {
    'fast C64 L4 (shipped)': ModelConfig(channels=64, num_layers=4, sigma_d=0.6,
                                         inlier_threshold=0.6),
    'fast C64 L4 spectral input': ModelConfig(channels=64, num_layers=4, sigma_d=0.6,
                                              inlier_threshold=0.6, spectral_input=True),
    'fast C64 L6': ModelConfig(channels=64, num_layers=6, sigma_d=0.6, inlier_threshold=0.6),
    'paper C128 L12': ModelConfig(sigma_d=0.6, inlier_threshold=0.6),
    'PG-Net C128 L12': ModelConfig(use_oi=False, use_gfa=False, use_dmg=False, sigma_d=0.6,
                                   inlier_threshold=0.6),
}
MODES = ('reference', 'blocked', 'blocked+M', 'sparse', 'sparse+M')


def synthetic_corr(n: int, inlier_ratio: float = 0.3, seed: int = 0) -> torch.Tensor:
    """(1, N, 6) outdoor-scale pairs: a rigid motion on inliers, random targets otherwise."""
    g = torch.Generator().manual_seed(seed)
    src = torch.rand(n, 3, generator=g) * torch.tensor([60.0, 60.0, 4.0])
    angle = torch.tensor(0.3)
    R = torch.tensor([[angle.cos(), -angle.sin(), 0.0], [angle.sin(), angle.cos(), 0.0],
                      [0.0, 0.0, 1.0]])
    tgt = src @ R.T + torch.tensor([2.0, -1.0, 0.1])
    out = torch.rand(n, generator=g) > inlier_ratio
    tgt[out] = torch.rand(int(out.sum()), 3, generator=g) * torch.tensor([60.0, 60.0, 4.0])
    return torch.cat([src, tgt], dim=1).unsqueeze(0)


def unfused_norm(x, inorm, bn):
    return bn(inorm(x))


@contextmanager
def before_sparse(one_shot: bool = False):
    """The computation before the sparse attention: dense masked attention, IN and BN as two
    passes; one_shot: every attention as one N x N block (the reference computation)."""
    saved = (layers.ATTENTION_TILE, sparse.MAX_DENSITY, layers.instance_batch_norm)
    layers.ATTENTION_TILE = sys.maxsize if one_shot else saved[0]
    sparse.MAX_DENSITY = 0.0
    layers.instance_batch_norm = embedding.instance_batch_norm = unfused_norm
    try:
        yield
    finally:
        layers.ATTENTION_TILE, sparse.MAX_DENSITY, layers.instance_batch_norm = saved
        embedding.instance_batch_norm = saved[2]


def score_call(model: GPINet, corr: torch.Tensor, mode: str):
    """A zero-argument call of `model.score` in the given mode."""
    m_sc, sigma = None, model.config.sigma_d
    if mode.endswith('+M'):
        with torch.inference_mode():
            m_sc = spatial_compatibility(corr[..., :3], corr[..., 3:], sigma)
    if mode.startswith('sparse'):
        return lambda: model.score(corr, m_sc, sigma)

    def dense():
        with before_sparse(one_shot=mode == 'reference'):
            return model.score(corr, m_sc, sigma)
    return dense


def time_modes(model: GPINet, corr: torch.Tensor, repeats: int, cpu_time: bool) -> list[float]:
    """ms per call for each of MODES, the modes interleaved call by call."""
    clock = time.process_time if cpu_time else time.perf_counter
    calls = [score_call(model, corr, mode) for mode in MODES]
    times: list[list[float]] = [[] for _ in MODES]
    for call in calls:
        call()                                          # warm-up
    for _ in range(repeats):
        for call, ts in zip(calls, times):
            t0 = clock()
            call()
            ts.append(clock() - t0)
    return [1000.0 * min(ts) for ts in times]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--sizes', type=int, nargs='+', default=[250, 500, 1000, 2500, 5000])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--cpu-time', action='store_true',
                    help='process CPU time instead of wall time')
    ap.add_argument('--variants', nargs='*', default=None, help='substrings of variant names')
    ap.add_argument('--inlier-ratio', type=float, default=0.3,
                    help='share of rigid pairs in the synthetic correspondences')
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    names = [n for n in VARIANTS if not args.variants or any(v in n for v in args.variants)]
    what = 'CPU time' if args.cpu_time else 'wall time'
    print(f'torch {torch.__version__}, {args.threads} threads, ms per score() call (minimum '
          f'{what} of {args.repeats}), inlier ratio {args.inlier_ratio:g}')
    with torch.inference_mode():
        shares = []
        for n in args.sizes:
            corr = synthetic_corr(n, args.inlier_ratio)
            m_sc = spatial_compatibility(corr[..., :3], corr[..., 3:], 0.6)
            shares.append(f'N={n} {100.0 * float((m_sc > 0).float().mean()):.1f}%')
    print('M_sc nonzeros at sigma_d 0.6 m (the sparse attention pays below '
          f'{100 * sparse.MAX_DENSITY:.0f}%): ' + ', '.join(shares))
    print(f'{"variant":24s} {"mode":10s} {"params":>8s} '
          + ' '.join(f'{f"N={n}":>8s}' for n in args.sizes))
    for name in names:
        model = GPINet(VARIANTS[name]).eval()
        params = sum(p.numel() for p in model.parameters())
        rows = [[] for _ in MODES]
        for n in args.sizes:
            corr = synthetic_corr(n, args.inlier_ratio)
            for row, ms in zip(rows, time_modes(model, corr, args.repeats, args.cpu_time)):
                row.append(ms)
        for mode, row in zip(MODES, rows):
            print(f'{name:24s} {mode:10s} {params:8d} ' + ' '.join(f'{ms:8.1f}' for ms in row),
                  flush=True)


if __name__ == '__main__':
    main()
