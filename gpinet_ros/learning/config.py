"""TrainConfig (the `train:` section of config/train_<profile>.yaml) and its YAML loading.

Fields are declared with core.config's `_param` (description, range or choices), like the
pipeline's typed configs; `validate()` checks them with core.config.check_fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..core.config import _param, check_fields, dataclass_from_dict
from ..core.model import ModelConfig, model_config_for_profile
from ..core.profiles import DEFAULT_PROFILE, PROFILES


@dataclass(frozen=True)
class TrainConfig:
    """Training hyperparameters (the `train:` section of config/train_<profile>.yaml)."""

    profile: str = _param(DEFAULT_PROFILE, 'profile whose front end and metric scales are trained',
                          choices=PROFILES)
    data_dir: str = _param('', "cached training shards; '' = cache/<profile>/train")
    val_data_dir: str = _param('', "'' = cache/<profile>/val when it holds shards, else (or "
                                   "'none') the last val_fraction of data_dir")
    hard_data_dir: str = _param('', "hard split checked every epoch at the profile's keypoint "
                                    "budget; '' = cache/<profile>/hard when it holds shards, "
                                    "'none' = off")
    val_fraction: float = _param(0.1, 'held-out share of data_dir when there is no val split',
                                 0.0, 0.99)
    max_val_samples: int = _param(64, 'validation pairs per epoch (CPU budget)', 1, 100_000)
    max_hard_samples: int = _param(32, 'hard-split pairs per epoch; 0 = off', 0, 100_000)
    select_on: str = _param('val', "which split picks best.pt: 'val', or 'hard' (hard_data_dir "
                                   'must then name a tuning split, not the one judged on)',
                            choices=('val', 'hard'))
    num_correspondences: int = _param(1000, 'correspondences per sample', 16, 100_000)
    batch_size: int = _param(16, 'samples per step (>= 2: BatchNorm needs two)', 2, 4096)
    epochs: int = _param(50, 'epochs in all (resumed runs included)', 1, 100_000)
    max_steps_per_epoch: int = _param(0, '0 = a full pass over the training set', 0, 10**9)
    max_steps: int = _param(0, 'stop after this many optimizer steps in all; 0 = off', 0, 10**9)
    max_minutes: float = _param(0.0, 'wall-clock budget of one invocation; 0 = off', 0.0, 1e7)
    lr: float = _param(1e-4, 'Adam learning rate', 1e-9, 1.0)
    weight_decay: float = _param(1e-6, 'Adam weight decay', 0.0, 1.0)
    lr_decay: float = _param(0.99, 'lr = lr * lr_decay ** epoch', 1e-6, 1.0)
    spectral_weight: float = _param(1.0, 'weight of the spectral-matching loss', 0.0, 1e3)
    pass1_weight: float = _param(0.0, 'extra BCE on pass-1 logits (the release uses 0)',
                                 0.0, 1e3)
    grad_clip: float = _param(0.0, 'max grad norm; 0 = off', 0.0, 1e6)
    hard_warmup_epochs: int = _param(0, 'curriculum: epoch e < W keeps a share (e+1)/(W+1) of '
                                        'the hard pairs; 0 = all pairs from the start',
                                     0, 10_000)
    init_weights: str = _param('', 'weights file a fresh run starts from (fine-tuning); '
                                   "'' = random init")
    checkpoint_minutes: float = _param(5.0, 'minutes between checkpoints', 1e-3, 1e6)
    seed: int = _param(0, 'seed of init, batch order and augmentation', 0, 2**31 - 1)
    num_threads: int = _param(0, "torch intra-op threads; 0 = torch's default", 0, 256)
    augment: bool = _param(True, 'random rotation, shift, jitter and swap of each sample')
    device: str = _param('auto', "'auto' = CUDA when available (paper-size runs), else CPU")

    def validate(self) -> 'TrainConfig':
        """Raise ValueError naming the first bad field; return self when valid."""
        try:
            check_fields(self)
        except ValueError as exc:
            raise ValueError(f'train.{exc}') from None
        return self


def load_train_config(profile: str, path: str | Path | None = None,
                      overrides: Mapping[str, Any] | None = None
                      ) -> tuple[ModelConfig, TrainConfig]:
    """Profile defaults, then the YAML's `model:` / `train:` sections, then dotted overrides."""
    data: dict[str, Any] = {}
    if path:
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f'{path}: cannot read train config ({one_line(exc)})') from None
        unknown = sorted(set(data) - {'model', 'train'})
        if unknown:
            raise ValueError(f'{path}: unknown section(s) {", ".join(unknown)}')
    sections = {'model': dict(data.get('model') or {}), 'train': dict(data.get('train') or {})}
    for name, value in (overrides or {}).items():
        section, _, field = name.partition('.')
        if section not in sections or not field:
            raise ValueError(f'override {name!r} must be model.FIELD or train.FIELD')
        sections[section][field] = value
    profile = sections['train'].get('profile', profile)
    model_cfg = ModelConfig.from_dict({**model_config_for_profile(profile).to_dict(),
                                       **sections['model']})
    train_cfg = dataclass_from_dict(TrainConfig, {'profile': profile, **sections['train']},
                                    'train')
    return model_cfg, train_cfg.validate()


def dump_config(path: Path, model_cfg: ModelConfig, train_cfg: TrainConfig) -> None:
    text = yaml.safe_dump({'model': model_cfg.to_dict(), 'train': dataclasses.asdict(train_cfg)},
                          sort_keys=False)
    path.write_text(text)


def one_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0][:160] if lines else type(exc).__name__
