"""Validation as the pipeline runs: RR and inlier IP/IR/F1 per pair, overall and per bin.

Scores/features from the scorer (GPI-Net) or spectral scores (scorer None = network-free
NSM), then seeds (NMS) + two-stage NSM + refinement with the profile's NSM settings; success
per the paper (indoor 15 deg / 0.3 m, outdoor 5 deg / 0.6 m).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Sequence

import numpy as np
import torch


def nsm_config(profile: str, model_cfg=None):
    """The profile's NSM settings, at the metric scales of the model when one is given."""
    from ..core.config import profile_config

    nsm = profile_config(profile).nsm
    if model_cfg is None:
        return nsm
    return dataclasses.replace(nsm, inlier_threshold=model_cfg.inlier_threshold,
                               sigma_d=model_cfg.sigma_d)


def pair_rows(scorer, dataset: Any, profile: str, max_samples: int, nsm=None,
              device: str = 'cpu') -> list[dict[str, Any]]:
    """One dict per sample: PairMetrics fields, time_s, and the pair's inlier_ratio/overlap
    when the dataset knows them (CorrespondenceDataset.info)."""
    from ..core.pipeline import estimate_pose
    from ..core.profiles import success_thresholds
    from ..evaluation.metrics import pair_metrics
    from .data import collate

    nsm = nsm or nsm_config(profile, getattr(scorer, 'config', None))
    re_max, te_max = success_thresholds(profile)
    rows = []
    for i in range(min(len(dataset), max_samples)):
        item = collate([dataset[i]])
        corr, labels, T_gt = item['corr'][0].numpy(), item['labels'][0].numpy(), item['T'][0]
        t0 = time.perf_counter()
        est = estimate_pose(corr, nsm, scorer=scorer, device=device)
        dt = time.perf_counter() - t0
        m = pair_metrics(est.transform, T_gt.double().numpy(), est.inlier_mask, labels > 0.5,
                         re_max, te_max)
        info = dataset.info(i) if hasattr(dataset, 'info') else {}
        rows.append({'metrics': m, 'time_s': dt, **info})
    return rows


def summarize_pairs(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    from ..evaluation.metrics import summarize

    if not rows:
        return {'pairs': 0}
    out = summarize([r['metrics'] for r in rows], [r['time_s'] for r in rows])
    return {'pairs': len(rows), **{k: round(v, 4) for k, v in out.items()}}


def bin_rows(rows: Sequence[dict[str, Any]], bins: Sequence[tuple]
             ) -> list[tuple[str, list[dict[str, Any]]]]:
    """(bin name, its rows) for each (name, key, lo, hi) bin: lo <= row[key] < hi."""
    return [(name, [r for r in rows if key in r and lo <= r[key] < hi])
            for name, key, lo, hi in bins]


def binned(rows: Sequence[dict[str, Any]], bins: Sequence[tuple]) -> list[tuple[str, dict]]:
    """(bin name, summary) for each bin of `bin_rows`."""
    return [(name, summarize_pairs(sel)) for name, sel in bin_rows(rows, bins)]


def validate(model, dataset: Any, cfg) -> dict[str, float]:
    """Registration recall and inlier IP/IR/F1 on held-out samples, plus the mean loss."""
    from .losses import gpinet_loss
    from .data import collate

    device = next(model.parameters()).device
    model.eval()
    losses = []
    n = min(len(dataset), cfg.max_val_samples)
    for i in range(n):
        item = collate([dataset[i]])
        with torch.inference_mode():
            out = model(item['corr'].to(device))
            losses.append(gpinet_loss(out, item['labels'].to(device), model.nsm_sigma,
                                      cfg.spectral_weight).total.item())
    summary = summarize_pairs(pair_rows(model, dataset, cfg.profile, n, device=str(device)))
    summary.pop('pairs', None)
    summary['val_loss'] = round(float(np.mean(losses)), 4) if losses else float('nan')
    return summary


def compare_table(results: Sequence[tuple[str, str, dict]]) -> list[str]:
    """Markdown rows | set | method | pairs | RR | F1 | IP | IR | RE | TE | for
    (set, method, summary) triples."""
    lines = ['| set | method | pairs | RR | F1 | IP | IR | RE deg | TE m |',
             '|---|---|---|---|---|---|---|---|---|']
    for name, method, s in results:
        if not s.get('pairs'):
            lines.append(f'| {name} | {method} | 0 | | | | | | |')
            continue
        lines.append(f'| {name} | {method} | {s["pairs"]} | {s["RR"]:.3f} | {s["F1"]:.3f} | '
                     f'{s["IP"]:.3f} | {s["IR"]:.3f} | {s["RE"]:.2f} | {s["TE"]:.3f} |')
    return lines
