"""Training loop smoke tests on a tiny in-test dataset: outputs written, resume bit for bit."""

import math
from pathlib import Path

import pytest
import torch
import yaml

from gpinet_ros.core.model import ModelConfig, load_weights
from gpinet_ros.learning.train import TrainConfig, Trainer, build_parser, load_train_config

ROOT = Path(__file__).resolve().parents[2]
TINY = ModelConfig(channels=16, num_layers=2, max_seeds=8, k1=10, k2=6)


class TinyDataset:
    """Rigid inliers + structured outliers; augmentation deterministic per (seed, epoch, i)."""

    def __init__(self, size: int = 8, n: int = 64, seed: int = 0, augment: bool = True):
        self.size, self.n, self.seed, self.augment, self.epoch = size, n, seed, augment, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, i: int) -> dict:
        g = torch.Generator().manual_seed(self.seed * 1000 + i)
        src = torch.rand(self.n, 3, generator=g) * 2.0
        a = float(torch.rand((), generator=g)) * math.pi
        R = torch.tensor([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                          [0.0, 0.0, 1.0]])
        t = torch.randn(3, generator=g)
        tgt = src @ R.T + t
        k = self.n // 2
        tgt[k:] = torch.rand(self.n - k, 3, generator=g) * 2.0 + t
        if self.augment:                                      # depends on the epoch too
            ga = torch.Generator().manual_seed(self.seed * 1000 + i + 7919 * (self.epoch + 1))
            tgt[:k] += 0.005 * torch.randn(k, 3, generator=ga)
        T = torch.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        labels = ((src @ R.T + t - tgt).norm(dim=1) < 0.1).float()
        return {'corr': torch.cat([src, tgt], 1), 'labels': labels, 'T': T}


def _cfg(**kw) -> TrainConfig:
    base = dict(profile='indoor', batch_size=2, epochs=2, lr=1e-3, max_val_samples=2,
                num_correspondences=64, num_threads=1, checkpoint_minutes=10.0)
    return TrainConfig(**{**base, **kw})


def _datasets():
    return TinyDataset(8), TinyDataset(2, seed=5, augment=False)


def test_two_steps_write_checkpoint_config_and_weights(tmp_path):
    result = Trainer(TINY, _cfg(max_steps=2), tmp_path, _datasets(), progress=False).run()
    assert result['steps'] == 2
    for name in ('checkpoint.pt', 'config.yaml', 'train.log', 'gpinet_indoor.pt',
                 'MODEL_CARD.md'):
        assert (tmp_path / name).is_file(), name
    saved = yaml.safe_load((tmp_path / 'config.yaml').read_text())
    assert saved['model'] == TINY.to_dict() and saved['train']['max_steps'] == 2
    ck = torch.load(tmp_path / 'checkpoint.pt', weights_only=True)
    assert ck['state']['global_step'] == 2 and ck['state']['step_in_epoch'] == 2
    assert load_weights(tmp_path / 'gpinet_indoor.pt').config == TINY
    assert 'RR' in (tmp_path / 'MODEL_CARD.md').read_text()
    # The card of a run in progress comes from its checkpoint alone.
    from gpinet_ros.learning.model_card import main as card_main
    extra = tmp_path / 'extra.md'
    extra.write_text('| set | RR |\n|---|---|\n| hard | 0.5 |\n')
    assert card_main([str(tmp_path / 'checkpoint.pt'), '--out', str(tmp_path / 'card.md'),
                      '--append', str(extra), '--note', 'in progress']) == 0
    card = (tmp_path / 'card.md').read_text()
    assert '2 steps, 4 samples' in card and '> in progress' in card and '| hard | 0.5 |' in card
    assert card.startswith('# GPI-Net model card: checkpoint.pt')
    assert card_main([str(tmp_path / 'config.yaml'), '--out', str(tmp_path / 'x.md')]) == 2


def test_resume_continues_bit_for_bit(tmp_path):
    straight, split = tmp_path / 'a', tmp_path / 'b'
    Trainer(TINY, _cfg(max_steps=6), straight, _datasets(), progress=False).run()
    Trainer(TINY, _cfg(max_steps=3), split, _datasets(), progress=False).run()
    out = Trainer(TINY, _cfg(max_steps=6), split, _datasets(), progress=False).run(resume=True)
    assert out['steps'] == 6 and out['epochs'] == 1              # crossed one epoch end
    a = torch.load(straight / 'checkpoint.pt', weights_only=True)
    b = torch.load(split / 'checkpoint.pt', weights_only=True)
    for k in a['model']:
        assert torch.equal(a['model'][k], b['model'][k]), k
    assert a['state']['history'][0]['val_loss'] == b['state']['history'][0]['val_loss']
    assert torch.equal(a['optimizer']['state'][0]['exp_avg'],
                       b['optimizer']['state'][0]['exp_avg'])
    assert 'resumed from' in (split / 'train.log').read_text()


def test_resume_refuses_other_model(tmp_path):
    Trainer(TINY, _cfg(max_steps=1), tmp_path, _datasets(), progress=False).run()
    other = ModelConfig(channels=16, num_layers=3, max_seeds=8, k1=10, k2=6)
    with pytest.raises(ValueError, match='num_layers'):
        Trainer(other, _cfg(max_steps=2), tmp_path, _datasets(), progress=False).run(resume=True)


def test_non_finite_steps_are_skipped(tmp_path, monkeypatch):
    class Poisoned(TinyDataset):
        def __getitem__(self, i):
            item = super().__getitem__(i)
            item['corr'][0, 0] = float('nan')
            return item
    Trainer(TINY, _cfg(max_steps=2), tmp_path / 'a', (Poisoned(8), None), progress=False).run()
    ck = torch.load(tmp_path / 'a' / 'checkpoint.pt', weights_only=True)
    assert ck['state']['skipped_steps'] == 2

    import gpinet_ros.learning.trainer as train_mod
    real = train_mod.gpinet_loss

    def nan_loss(*args, **kwargs):                  # finite input, non-finite gradients
        terms = real(*args, **kwargs)
        terms.total = terms.total * float('nan')
        return terms
    monkeypatch.setattr(train_mod, 'gpinet_loss', nan_loss)
    Trainer(TINY, _cfg(max_steps=2), tmp_path / 'b', (TinyDataset(8), None),
            progress=False).run()
    ck = torch.load(tmp_path / 'b' / 'checkpoint.pt', weights_only=True)
    assert ck['state']['skipped_steps'] == 2
    assert all(torch.isfinite(v).all() for v in ck['model'].values() if v.is_floating_point())


@pytest.mark.parametrize('profile', ['indoor', 'outdoor'])
def test_shipped_train_yaml_loads(profile):
    model_cfg, train_cfg = load_train_config(profile, ROOT / 'config' / f'train_{profile}.yaml')
    assert train_cfg.profile == profile
    assert model_cfg.inlier_threshold == (0.1 if profile == 'indoor' else 0.6)
    with pytest.raises(ValueError, match='unknown'):
        load_train_config(profile, None, {'train.bogus': 1})
    args = build_parser().parse_args(['--profile', profile, '--epochs', '3', '--resume'])
    assert args.epochs == 3 and args.resume


def _fake_cache(folder: Path, pairs: int = 8, k: int = 80) -> Path:
    """A cache split in learning.data's shard format, built from TinyDataset pairs."""
    import numpy as np
    folder.mkdir(parents=True)
    items = [TinyDataset(pairs, n=k)[i] for i in range(pairs)]
    np.savez(folder / 'shard_00000.npz',
             corr=np.concatenate([it['corr'].numpy() for it in items]),
             labels=np.concatenate([it['labels'].numpy() for it in items]).astype(np.uint8),
             offsets=np.arange(pairs + 1, dtype=np.int64) * k,
             T=np.stack([it['T'].numpy() for it in items]),
             overlap=np.ones(pairs, np.float32), inlier_ratio=np.full(pairs, 0.5, np.float32),
             index=np.arange(pairs), inlier_threshold=np.float64(0.1),
             profile=np.str_('indoor'), split=np.str_('train'), seed=np.int64(0))
    return folder


def test_resume_bit_for_bit_with_core_data(tmp_path):
    pytest.importorskip('gpinet_ros.learning.data')
    cache = _fake_cache(tmp_path / 'cache')
    cfg = dict(data_dir=str(cache), val_fraction=0.25, val_data_dir='none', hard_data_dir='none')
    straight, split = tmp_path / 'a', tmp_path / 'b'
    Trainer(TINY, _cfg(max_steps=5, **cfg), straight, progress=False).run()
    Trainer(TINY, _cfg(max_steps=2, **cfg), split, progress=False).run()
    Trainer(TINY, _cfg(max_steps=4, **cfg), split, progress=False).run(resume=True)
    Trainer(TINY, _cfg(max_steps=5, **cfg), split, progress=False).run(resume=True)
    a = torch.load(straight / 'checkpoint.pt', weights_only=True)
    b = torch.load(split / 'checkpoint.pt', weights_only=True)
    assert a['state']['global_step'] == b['state']['global_step'] == 5
    for k in a['model']:
        assert torch.equal(a['model'][k], b['model'][k]), k


def test_weights_meta_describes_the_kept_epoch(tmp_path):
    """epochs_done / steps / samples_seen are those of the kept (best) weights, and new
    weights record the front end they were trained on."""
    from gpinet_ros.core.config import profile_config
    from gpinet_ros.core.model.weights import front_end_mismatch, read_weights

    cfg = _cfg(epochs=3, max_steps_per_epoch=2)
    trainer = Trainer(TINY, cfg, tmp_path, _datasets(), progress=False)
    result = trainer.run()
    meta = read_weights(tmp_path / 'gpinet_indoor.pt')['meta']
    best = result['best_epoch']
    assert 1 <= best <= 3 and meta['epochs_done'] == best
    assert meta['steps'] == 2 * best and meta['samples_seen'] == 2 * best * cfg.batch_size
    assert result['epochs'] == 3
    assert front_end_mismatch(meta, profile_config('indoor')) == ''
    card = (tmp_path / 'MODEL_CARD.md').read_text()
    assert f'kept weights: epoch {best} ({2 * best} steps' in card and 'front end:' in card


def test_curriculum_phases_hard_pairs_in(tmp_path):
    class Tagged(TinyDataset):
        difficulty = ['hard' if i % 2 else 'easy' for i in range(40)]

    cfg = _cfg(hard_warmup_epochs=3, max_val_samples=1)
    trainer = Trainer(TINY, cfg, tmp_path, (Tagged(40), None), progress=False)
    hard = [sum(i % 2 for b in trainer._epoch_batches(e) for i in b) for e in range(5)]
    easy = [sum(1 - i % 2 for b in trainer._epoch_batches(e) for i in b) for e in range(5)]
    assert hard[0] < hard[1] < hard[2] < hard[3] == hard[4] == 20   # then all of them
    assert min(easy[:3]) >= 18                                      # easy ones from the start
    assert trainer._epoch_batches(1) == trainer._epoch_batches(1)   # fixed per epoch


def test_init_weights_start_a_fresh_run(tmp_path):
    from gpinet_ros.core.model import GPINet, save_weights

    torch.manual_seed(3)
    start = save_weights(tmp_path / 'start.pt', GPINet(TINY), {})
    trainer = Trainer(TINY, _cfg(max_steps=1, init_weights=str(start)), tmp_path / 'a',
                      _datasets(), progress=False)
    trainer.run()
    first = torch.load(start, weights_only=True)['state_dict']
    ck = torch.load(tmp_path / 'a' / 'checkpoint.pt', weights_only=True)['model']
    # One small step away from the start, far from a fresh random init.
    name = next(k for k, v in first.items() if v.is_floating_point() and v.numel() > 100)
    fresh = GPINet(TINY).state_dict()[name]
    assert (ck[name] - first[name]).abs().max() < (fresh - first[name]).abs().max()


def test_select_on_hard_picks_by_the_tuning_split(tmp_path, monkeypatch):
    """best.pt follows the tuning split's RR when train.select_on is 'hard', val's otherwise;
    the split the hard sets are judged on is refused as a selector."""
    import gpinet_ros.learning.trainer as trainer_mod

    val_rr, hard_rr = iter([0.9, 0.5, 0.1] * 2), iter([0.1, 0.5, 0.9] * 2)
    hard = TinyDataset(2, seed=9, augment=False)

    def fake_validate(model, dataset, cfg):
        return {'RR': next(hard_rr if dataset is hard else val_rr), 'F1': 0.5}

    monkeypatch.setattr(trainer_mod, 'validate', fake_validate)
    best = {}
    for select_on in ('val', 'hard'):
        cfg = _cfg(epochs=3, max_steps_per_epoch=1, select_on=select_on,
                   hard_data_dir='cache/indoor/hard_tune')
        best[select_on] = Trainer(TINY, cfg, tmp_path / select_on, _datasets(), progress=False,
                                  hard_set=hard).run()['best_epoch']
    assert best == {'val': 1, 'hard': 3}
    assert 'on cache/indoor/hard_tune' in (tmp_path / 'hard' / 'MODEL_CARD.md').read_text()
    for judged in ('', 'cache/indoor/hard'):
        with pytest.raises(ValueError, match='tuning split'):
            trainer_mod.build_hard_set(_cfg(select_on='hard', hard_data_dir=judged))
    with pytest.raises(ValueError, match='max_hard_samples'):
        trainer_mod.build_hard_set(_cfg(select_on='hard', hard_data_dir='cache/indoor/hard_tune',
                                        max_hard_samples=0))
