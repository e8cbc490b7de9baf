"""MODEL_CARD.md of a training run: architecture, data, front end, amount, time, validation."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch

from ..core.model import GPINet, ModelConfig


def _md_table(rows: list[Mapping[str, Any]]) -> list[str]:
    keys = list(rows[-1])
    return (['| ' + ' | '.join(keys) + ' |', '|' + '---|' * len(keys)]
            + ['| ' + ' | '.join(str(r.get(k, '')) for k in keys) + ' |' for r in rows])


def _selection_name(cfg) -> str:
    if cfg.select_on == 'hard':
        return f'{cfg.hard_data_dir}, {cfg.max_hard_samples} pairs at most'
    return 'the validation split'


def write_model_card(path: Path, model_cfg: ModelConfig, cfg, s, weights: Path,
                     meta: Mapping[str, Any] | None = None,
                     extra: list[str] | None = None) -> None:
    """Markdown summary of a run. s: the trainer's state; meta: the weights' metadata (front
    end, data); extra: further markdown lines (e.g. the per-bin comparison against NSM)."""
    m, meta = model_cfg, dict(meta or {})
    params = sum(p.numel() for p in GPINet(model_cfg).parameters())
    fe = meta.get('front_end') or {}
    data = meta.get('data') or {}
    lines = [f'# GPI-Net model card: {weights.name}', '',
             f'- profile: {cfg.profile}; parameters: {params:,}',
             f'- architecture: C={m.channels}, {m.num_layers} embedding layers, '
             f'{m.num_passes} pass(es) (shared weights), groups {m.groups}',
             f'- switches: OI {"on" if m.oi_enabled else "off"}, GFA '
             f'{"on" if m.use_gfa else "off"} (cross-attention '
             f'{"on" if m.cross_enabled else "off"}), DMG {"on" if m.use_dmg else "off"}, '
             f'released-code variant {m.released_code_variant}, spectral input '
             f'{"on" if m.spectral_input else "off"}',
             f'- metric scales: sigma_d {m.sigma_d} m, inlier threshold {m.inlier_threshold} m',
             '- front end: ' + (', '.join(f'{k} {v}' for k, v in fe.items()) or 'not recorded'),
             f'- data: {cfg.data_dir or f"cache/{cfg.profile}/train"} '
             f'({data.get("generator") or "generator unknown"}, hard share '
             f'{data.get("hard_share")}, {meta.get("train_samples", "?")} pairs), '
             f'{cfg.num_correspondences} correspondences per sample'
             + (f', hard pairs phased in over {cfg.hard_warmup_epochs} epochs'
                if cfg.hard_warmup_epochs else ''),
             f'- started from: {cfg.init_weights or "random init"}',
             f'- kept weights: epoch {meta.get("epochs_done")} ({meta.get("steps")} steps of '
             f'batch {cfg.batch_size}, {meta.get("samples_seen")} samples seen, '
             f'{meta.get("minutes")} min); run so far: {s.epoch} epochs, {s.global_step} steps, '
             f'{s.samples_seen} samples, {s.skipped_steps} non-finite steps skipped',
             f'- optimiser: Adam lr {cfg.lr} x{cfg.lr_decay}/epoch, weight decay '
             f'{cfg.weight_decay}, spectral weight {cfg.spectral_weight}, pass-1 BCE weight '
             f'{cfg.pass1_weight}, seed {cfg.seed}',
             f'- time taken: {s.elapsed_s / 60:.1f} min ({cfg.device}, '
             f'{cfg.num_threads or torch.get_num_threads()} threads)',
             '- selected epoch: ' + (f'{s.best_epoch} (highest RR, then F1, on '
                                     f'{_selection_name(cfg)})'
                                     if s.best_epoch > 0 else 'none (stopped before an epoch '
                                     'ended: last weights)'), '',
             '## Validation (held-out samples; RE/TE over successful pairs)', '']
    if s.best_metrics:
        lines += _md_table([s.best_metrics]) + ['']
    if s.history:
        lines += ['## History', ''] + _md_table(s.history) + ['']
    lines += list(extra or [])
    path.write_text('\n'.join(lines) + '\n')


def card_from_checkpoint(checkpoint: Path, out: Path, extra: list[str] | None = None,
                         note: str = '') -> None:
    """The card of a run still in progress (or stopped), from its checkpoint.pt alone."""
    from .checkpoint import read_checkpoint
    from .config import TrainConfig
    from .run_state import run_meta, RunState
    from ..core.config import dataclass_from_dict

    ck = read_checkpoint(checkpoint)
    model_cfg = ModelConfig.from_dict(ck['model_config'])
    known = {f.name for f in TrainConfig.__dataclass_fields__.values()}
    cfg = dataclass_from_dict(TrainConfig, {k: v for k, v in ck['train_config'].items()
                                            if k in known}, 'train')
    known = set(RunState.__dataclass_fields__)
    state = RunState(**{k: v for k, v in ck['state'].items() if k in known})
    meta = run_meta(cfg, state, train_samples=None, val_samples=None)
    lines = ([f'> {note}', ''] if note else []) + list(extra or [])
    write_model_card(out, model_cfg, cfg, state, Path(checkpoint), meta, lines)


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog='python -m gpinet_ros.learning.model_card',
                                description='Model card of a run from its checkpoint.pt')
    p.add_argument('checkpoint')
    p.add_argument('--out', required=True, help='MODEL_CARD.md to write')
    p.add_argument('--append', action='append', default=[],
                   help='markdown file appended to the card (e.g. evaluate_hard output)')
    p.add_argument('--note', default='', help='one line shown at the top')
    args = p.parse_args(argv)
    extra: list[str] = []
    for path in args.append:
        extra += Path(path).read_text().splitlines() + ['']
    try:
        card_from_checkpoint(Path(args.checkpoint), Path(args.out), extra, args.note)
    except ValueError as exc:
        print(f'model_card: error: {exc}')
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
