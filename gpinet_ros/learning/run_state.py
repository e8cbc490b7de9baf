"""The state of a training run and the metadata of its kept weights (the trainer writes them,
the model card shows them)."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import TrainConfig


@dataclass
class RunState:
    """Where a training run stands (saved in its checkpoint, shown on its model card)."""

    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    skipped_steps: int = 0
    elapsed_s: float = 0.0
    samples_seen: int = 0
    best_score: float = -math.inf
    best_epoch: int = -1
    best_metrics: dict | None = None
    history: list | None = None
    val_signature: str = ''
    best_steps: int = 0              # global_step / samples_seen / minutes when the kept
    best_samples_seen: int = 0       # weights were saved (the weights' own training amount)
    best_minutes: float = 0.0


def data_description(path: str) -> dict[str, Any]:
    """What a cache folder's meta.json says (generator, hard share, front end), if any."""
    meta = Path(path) / 'meta.json'
    try:
        return json.loads(meta.read_text())
    except (OSError, ValueError):
        return {}


def run_meta(cfg: TrainConfig, s: RunState, train_samples: int | None,
             val_samples: int | None) -> dict[str, Any]:
    """Weights metadata of the epoch whose weights are kept: epochs_done is the number of
    completed epochs behind them, steps/samples_seen/minutes likewise; front_end is what
    the training cache was built with (its meta.json), else the profile's."""
    from ..core.config import profile_config
    from ..core.model.weights import front_end_of

    kept = s.best_epoch > 0
    data = data_description(cfg.data_dir or f'cache/{cfg.profile}/train')
    recorded = data.get('front_end') or {}
    front_end = {k: recorded.get(k, v)
                 for k, v in front_end_of(profile_config(cfg.profile)).items()}
    return {'profile': cfg.profile,
            'epochs_done': s.best_epoch if kept else s.epoch,
            'steps': s.best_steps if kept else s.global_step,
            'samples_seen': s.best_samples_seen if kept else s.samples_seen,
            'minutes': s.best_minutes if kept else round(s.elapsed_s / 60, 2),
            'front_end': front_end,
            'data': {k: data.get(k) for k in ('generator', 'hard_share', 'num_pairs')},
            'init_weights': cfg.init_weights,
            'train_samples': train_samples if train_samples is not None
            else data.get('num_pairs'), 'val_samples': val_samples,
            'num_correspondences': cfg.num_correspondences,
            'val': s.best_metrics or {}, 'train_config': dataclasses.asdict(cfg)}
