"""The training loop: one run in an out dir, resumable bit for bit (see checkpoint.py).

The out dir receives config.yaml (model + train config used), train.log, checkpoint.pt
(written every few minutes and per epoch), best.pt (best weights so far, gpinet_ros.weights
format) and, at the end, gpinet_<profile>.pt plus MODEL_CARD.md.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from ..core.model import GPINet, ModelConfig, save_weights
from ..core.model.weights import load_model_into
from .checkpoint import read_checkpoint, save_checkpoint, seed_everything, set_rng_state
from .config import TrainConfig, dump_config, one_line
from .data import collate
from .losses import gpinet_loss
from .run_state import RunState, run_meta
from .validation import validate

log = logging.getLogger('gpinet_ros.train')


# --- data ------------------------------------------------------------------------------------

def _default_dir(cfg: TrainConfig, split: str) -> str:
    """cache/<profile>/<split> when it holds shards, else ''."""
    path = _split_path(cfg, split)
    return str(path) if any(path.glob('shard_*.npz')) else ''


def _split_path(cfg: TrainConfig, split: str) -> Path:
    return Path(f'cache/{cfg.profile}/{split}')


def build_datasets(cfg: TrainConfig) -> tuple[Any, Any]:
    """(train, val) datasets from learning.data's cached shards (val without augmentation)."""
    from torch.utils.data import Subset

    from .data import CorrespondenceDataset
    data_dir = cfg.data_dir or f'cache/{cfg.profile}/train'
    val_dir = cfg.val_data_dir or _default_dir(cfg, 'val')
    val_dir = '' if val_dir == 'none' else val_dir
    train = CorrespondenceDataset(data_dir, cfg.num_correspondences, augment=cfg.augment,
                                  seed=cfg.seed)
    if val_dir:
        val = CorrespondenceDataset(val_dir, cfg.num_correspondences, augment=False,
                                    seed=cfg.seed + 1)
        return train, val
    n_val = int(round(len(train) * cfg.val_fraction))
    if n_val == 0:
        return train, None
    val = CorrespondenceDataset(data_dir, cfg.num_correspondences, augment=False,
                                seed=cfg.seed + 1)
    n = len(train)
    return Subset(train, range(n - n_val)), Subset(val, range(n - n_val, n))


def build_hard_set(cfg: TrainConfig) -> Any:
    """The hard split checked every epoch (None when off or absent)."""
    if cfg.select_on == 'hard':                    # selecting on the judged split is tuning on it
        judged = _split_path(cfg, 'hard').resolve()
        if (not cfg.hard_data_dir or cfg.hard_data_dir == 'none'
                or Path(cfg.hard_data_dir).resolve() == judged):
            raise ValueError("train.select_on 'hard' needs train.hard_data_dir to name a tuning "
                             f'split (gpinet-make-data --split hard --seed 1), not {judged}')
        if cfg.max_hard_samples == 0:              # no hard set: every epoch would score 0
            raise ValueError("train.select_on 'hard' needs train.max_hard_samples > 0")
    if cfg.max_hard_samples == 0 or cfg.hard_data_dir == 'none':
        return None
    path = cfg.hard_data_dir or _default_dir(cfg, 'hard')
    if not path:
        return None
    from .data import judged_split
    # as learning.evaluate_hard judges a split: at the training sample size (1000) the
    # ranking of weights and NSM differs
    return judged_split(path, cfg.profile)


def _datasets_of(dataset: Any) -> list[Any]:
    return [d for d in (dataset, getattr(dataset, 'dataset', None)) if d is not None]


def _dataset_state(dataset: Any) -> dict | None:
    """A dataset's own resumable state (state_dict()), if it keeps any."""
    for ds in _datasets_of(dataset):
        if hasattr(ds, 'state_dict'):
            return ds.state_dict()
    return None


def _load_dataset_state(dataset: Any, state: dict | None) -> None:
    if state is None:
        return
    for ds in _datasets_of(dataset):
        if hasattr(ds, 'load_state_dict'):
            ds.load_state_dict(state)
            return


def _set_epoch(dataset: Any, epoch: int) -> None:
    """Datasets with per-epoch augmentation expose set_epoch (also through a Subset)."""
    for ds in _datasets_of(dataset):
        if hasattr(ds, 'set_epoch'):
            ds.set_epoch(epoch)


def _hard_mask(dataset: Any) -> np.ndarray | None:
    """(len,) bool: which samples are hard pairs (CorrespondenceDataset.difficulty)."""
    if hasattr(dataset, 'difficulty'):
        return np.asarray(dataset.difficulty) == 'hard'
    inner = getattr(dataset, 'dataset', None)
    if inner is not None and hasattr(inner, 'difficulty'):
        return np.asarray(inner.difficulty)[list(dataset.indices)] == 'hard'
    return None


def _signature(val_set: Any) -> str:
    """Size and a checksum of the first sample: tells a changed validation set apart."""
    if not val_set:
        return 'none'
    return f'{len(val_set)}:{float(torch.as_tensor(val_set[0]["corr"]).double().sum()):.6g}'


# --- the loop --------------------------------------------------------------------------------

class Trainer:
    """One training run in `out_dir`; `run()` trains (or resumes) and returns the final summary."""

    def __init__(self, model_cfg: ModelConfig, cfg: TrainConfig, out_dir: str | Path,
                 datasets: tuple[Any, Any] | None = None, progress: bool = True,
                 hard_set: Any = None) -> None:
        self.model_cfg, self.cfg, self.progress = model_cfg.validate(), cfg.validate(), progress
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        if cfg.num_threads > 0:
            torch.set_num_threads(cfg.num_threads)
        seed_everything(cfg.seed)
        self.device = torch.device(
            ('cuda' if torch.cuda.is_available() else 'cpu') if cfg.device == 'auto'
            else cfg.device)
        self.model = GPINet(model_cfg).to(self.device)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr,
                                    weight_decay=cfg.weight_decay)
        self.train_set, self.val_set = datasets if datasets is not None else build_datasets(cfg)
        self.hard_set = hard_set if datasets is not None else build_hard_set(cfg)
        if len(self.train_set) < cfg.batch_size:
            raise ValueError(f'training set has {len(self.train_set)} samples, fewer than one '
                             f'batch ({cfg.batch_size})')
        self.state = RunState(history=[], val_signature=_signature(self._selection_set()))
        self.best_state: dict | None = None
        self.stop_requested = False                  # set by request_stop (signal handlers)
        self._handler = _file_logger(self.out / 'train.log')

    # public ---------------------------------------------------------------------------------

    def run(self, resume: bool = False) -> dict[str, Any]:
        try:
            if resume:
                self.load_checkpoint(self.out / 'checkpoint.pt')
            elif self.cfg.init_weights:              # fine-tuning: a fresh run starts here
                load_model_into(self.model, self.cfg.init_weights)
                self.model.to(self.device)
                log.info('initialised from %s', self.cfg.init_weights)
            dump_config(self.out / 'config.yaml', self.model_cfg, self.cfg)  # the config used
            return self._run()
        finally:
            log.removeHandler(self._handler)
            self._handler.close()

    def _selection_set(self) -> Any:
        """The split whose RR picks best.pt (train.select_on)."""
        return self.hard_set if self.cfg.select_on == 'hard' else self.val_set

    def request_stop(self) -> None:
        """Finish cleanly after the current step: checkpoint, best weights, model card."""
        self.stop_requested = True

    def save_checkpoint(self, path: Path) -> None:
        save_checkpoint(path, {
            'model_config': self.model_cfg.to_dict(), 'train_config': dataclasses.asdict(self.cfg),
            'model': self.model.state_dict(), 'optimizer': self.opt.state_dict(),
            'state': dataclasses.asdict(self.state), 'best_state': self.best_state,
            'dataset': _dataset_state(self.train_set)})

    def load_checkpoint(self, path: Path) -> None:
        ck = read_checkpoint(path)
        stored = ModelConfig.from_dict(ck['model_config'])
        if stored != self.model_cfg:
            raise ValueError(f'{path}: checkpoint model config differs in '
                             f'{", ".join(stored.diff(self.model_cfg))}')
        self.model.load_state_dict(ck['model'])
        self.opt.load_state_dict(ck['optimizer'])
        known = {f.name for f in dataclasses.fields(RunState)}
        self.state = RunState(**{k: v for k, v in ck['state'].items() if k in known})
        self.best_state = ck['best_state']
        signature = _signature(self._selection_set())
        if self.state.val_signature != signature:   # other val data: old figures don't compare
            log.info('validation set changed (%s -> %s): best model selection restarts',
                     self.state.val_signature, signature)
            self.state.best_score, self.state.best_epoch = -math.inf, -1
            self.state.best_metrics, self.best_state = None, None
            self.state.val_signature = signature
        set_rng_state(ck['rng'])
        _load_dataset_state(self.train_set, ck.get('dataset'))
        log.info('resumed from %s at epoch %d step %d', path, self.state.epoch,
                 self.state.step_in_epoch)

    # private --------------------------------------------------------------------------------

    def _run(self) -> dict[str, Any]:
        from tqdm import tqdm
        cfg, s = self.cfg, self.state
        t_start = time.monotonic() - s.elapsed_s      # elapsed_s spans resumed sessions
        t_session = last_ck = time.monotonic()       # max_minutes is per invocation
        log.info('training %s: %d train / %d val / %d hard samples, model %s', cfg.profile,
                 len(self.train_set), len(self.val_set or []), len(self.hard_set or []),
                 self.model_cfg)
        stop = False
        while s.epoch < cfg.epochs and not stop:
            lr = cfg.lr * cfg.lr_decay ** s.epoch
            for group in self.opt.param_groups:
                group['lr'] = lr
            batches = self._epoch_batches(s.epoch)
            _set_epoch(self.train_set, s.epoch)
            bar = tqdm(total=len(batches), initial=s.step_in_epoch, disable=not self.progress,
                       desc=f'epoch {s.epoch + 1}/{cfg.epochs}', leave=False)
            while s.step_in_epoch < len(batches):
                loss = self._step(batches[s.step_in_epoch])
                s.step_in_epoch += 1
                s.global_step += 1
                s.elapsed_s = time.monotonic() - t_start
                bar.update(1)
                bar.set_postfix(loss=f'{loss:.4f}', lr=f'{lr:.1e}')
                if s.global_step % 10 == 0:
                    log.info('epoch %d step %d/%d loss %.4f', s.epoch, s.step_in_epoch,
                             len(batches), loss)
                if self.stop_requested or (cfg.max_steps and s.global_step >= cfg.max_steps) or (
                        cfg.max_minutes and time.monotonic() - t_session >= 60 * cfg.max_minutes):
                    stop = True
                    break
                if time.monotonic() - last_ck >= 60 * cfg.checkpoint_minutes:
                    self.save_checkpoint(self.out / 'checkpoint.pt')
                    last_ck = time.monotonic()
            bar.close()
            if s.step_in_epoch >= len(batches):
                self._end_epoch()
            self.save_checkpoint(self.out / 'checkpoint.pt')
            last_ck = time.monotonic()
        return self._finish(time.monotonic() - t_start)

    def _epoch_batches(self, epoch: int) -> list[list[int]]:
        """Fixed per-epoch order from (seed, epoch) alone, so a resumed epoch sees the same.

        Curriculum: during the first hard_warmup_epochs only a growing share of the hard
        pairs is used (the same subset for a given seed and epoch)."""
        g = torch.Generator().manual_seed(self.cfg.seed * 100_003 + epoch)
        order = torch.randperm(len(self.train_set), generator=g).tolist()
        hard = _hard_mask(self.train_set)
        warm = self.cfg.hard_warmup_epochs
        if warm and epoch < warm and hard is not None and hard.any():
            keep = torch.rand(len(order), generator=g).numpy() < (epoch + 1) / (warm + 1)
            order = [i for i in order if not hard[i] or keep[i]]
        bs = self.cfg.batch_size
        batches = [order[i:i + bs] for i in range(0, len(order) - bs + 1, bs)]
        return batches[:self.cfg.max_steps_per_epoch or None]

    def _step(self, indices: list[int]) -> float:
        batch = {k: v.to(self.device) for k, v in
                 collate([self.train_set[i] for i in indices]).items()}
        self.opt.zero_grad(set_to_none=True)
        if not bool(torch.isfinite(batch['corr']).all()):
            return self._skip('non-finite input')
        self.model.train()
        try:
            out = self.model(batch['corr'])
        except torch.linalg.LinAlgError as exc:     # degenerate pass-1 fit: drop the batch
            return self._skip(f'linear algebra failure ({one_line(exc)})')
        terms = gpinet_loss(out, batch['labels'], self.model.nsm_sigma,
                            self.cfg.spectral_weight, self.cfg.pass1_weight)
        terms.total.backward()
        grads = [p.grad for p in self.model.parameters() if p.grad is not None]
        finite = bool(torch.isfinite(terms.total)) and all(
            bool(torch.isfinite(g).all()) for g in grads)
        if not finite:                               # as released: skip, do not poison Adam
            return self._skip('non-finite loss or gradient')
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.opt.step()
        self.state.samples_seen += len(indices)
        return terms.total.item()

    def _skip(self, why: str) -> float:
        self.state.skipped_steps += 1
        log.warning('%s at step %d: skipped', why, self.state.global_step)
        self.opt.zero_grad(set_to_none=True)
        return float('nan')

    def _end_epoch(self) -> None:
        s = self.state
        metrics = validate(self.model, self.val_set, self.cfg) if self.val_set else {}
        metrics = {'epoch': s.epoch + 1, 'step': s.global_step,
                   'minutes': round(s.elapsed_s / 60, 2), **metrics}
        if self.hard_set:
            hard_cfg = dataclasses.replace(self.cfg, max_val_samples=self.cfg.max_hard_samples)
            hard = validate(self.model, self.hard_set, hard_cfg)
            metrics.update({'hard_RR': hard['RR'], 'hard_F1': hard['F1']})
        s.history.append(metrics)
        log.info('epoch %d validation %s', s.epoch + 1, fmt(metrics))
        prefix = 'hard_' if self.cfg.select_on == 'hard' else ''
        score = metrics.get(prefix + 'RR', 0.0) + 1e-3 * metrics.get(prefix + 'F1', 0.0)
        if not math.isfinite(score):
            score = 0.0
        if score >= s.best_score:                   # ties go to the later (longer-trained) epoch
            s.best_score, s.best_epoch, s.best_metrics = score, s.epoch + 1, metrics
            s.best_steps, s.best_samples_seen = s.global_step, s.samples_seen
            s.best_minutes = round(s.elapsed_s / 60, 2)
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            save_weights(self.out / 'best.pt', self.model, self._meta())
        s.epoch += 1
        s.step_in_epoch = 0
        from .model_card import write_model_card      # progress card, rewritten every epoch
        write_model_card(self.out / 'MODEL_CARD.md', self.model_cfg, self.cfg, s,
                         self.out / 'best.pt', self._meta())

    def _meta(self) -> dict[str, Any]:
        return run_meta(self.cfg, self.state, len(self.train_set), len(self.val_set or []))

    def _finish(self, seconds: float) -> dict[str, Any]:
        from .model_card import write_model_card
        s = self.state
        s.elapsed_s = seconds
        if self.best_state is not None:
            self.model.load_state_dict(self.best_state)
        elif self.val_set:                           # stopped before any epoch ended
            s.best_metrics = {'epoch': s.epoch, 'step': s.global_step,
                              **validate(self.model, self.val_set, self.cfg)}
        meta = self._meta()
        final = save_weights(self.out / f'gpinet_{self.cfg.profile}.pt', self.model, meta)
        write_model_card(self.out / 'MODEL_CARD.md', self.model_cfg, self.cfg, s, final, meta)
        log.info('done: %d steps in %.1f min, best epoch %d %s, weights %s', s.global_step,
                 seconds / 60, s.best_epoch, fmt(s.best_metrics or {}), final)
        return {'weights': str(final), 'steps': s.global_step, 'epochs': s.epoch,
                'best_epoch': s.best_epoch, 'best': s.best_metrics, 'history': s.history}


def _file_logger(path: Path) -> logging.Handler:
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter('%(asctime)s %(levelname)s %(message)s'))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    return handler


def fmt(metrics: Mapping[str, Any]) -> str:
    return ' '.join(f'{k}={v}' for k, v in metrics.items())
