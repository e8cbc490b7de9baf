"""Inference time of GPI-Net variants on the CPU: a table over N correspondences.

    python benchmarks/bench_model.py [--threads 2] [--sizes 250 500 1000 2500 5000] [--repeats 5]

Times one `GPINet.score` call (both passes, pass-1 NSM included) under torch.inference_mode,
median of `repeats` after one warm-up. Random weights: speed does not depend on training.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import sys
import time

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from gpinet_ros.core.model import GPINet, ModelConfig  # noqa: E402

VARIANTS = {
    'fast C64 L4 (shipped)': ModelConfig(channels=64, num_layers=4, sigma_d=0.6,
                                         inlier_threshold=0.6),
    'fast C64 L6': ModelConfig(channels=64, num_layers=6, sigma_d=0.6, inlier_threshold=0.6),
    'paper C128 L12': ModelConfig(sigma_d=0.6, inlier_threshold=0.6),
    'PG-Net C128 L12': ModelConfig(use_oi=False, use_gfa=False, use_dmg=False, sigma_d=0.6,
                                   inlier_threshold=0.6),
}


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


def time_model(model: GPINet, corr: torch.Tensor, repeats: int) -> float:
    model.score(corr)                                   # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.score(corr)
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--sizes', type=int, nargs='+', default=[250, 500, 1000, 2500, 5000])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--variants', nargs='*', default=None, help='substrings of variant names')
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    names = [n for n in VARIANTS if not args.variants or any(v in n for v in args.variants)]
    print(f'torch {torch.__version__}, {args.threads} threads, ms per score() call (median)')
    print(f'{"variant":28s} {"params":>8s} ' + ' '.join(f'{f"N={n}":>9s}' for n in args.sizes))
    for name in names:
        model = GPINet(VARIANTS[name]).eval()
        params = sum(p.numel() for p in model.parameters())
        print(f'{name:28s} {params:8d} ', end='', flush=True)
        for n in args.sizes:                       # cell by cell: slow rows show progress
            print(f'{time_model(model, synthetic_corr(n), args.repeats):9.1f} ', end='',
                  flush=True)
        print(flush=True)


if __name__ == '__main__':
    main()
