"""Weights files: bit-identical round trip and one-line refusals of bad files."""

import dataclasses
import pickle

import pytest
import torch

from gpinet_ros.core.model import GPINet, ModelConfig, load_model_into, load_weights, save_weights
from gpinet_ros.core.model.weights import FORMAT, VERSION

TINY = ModelConfig(channels=16, num_layers=2, max_seeds=8, k1=10, k2=6)


class Payload:
    """A custom class: its pickle must be refused by weights_only loading."""

    def __reduce__(self):
        return (print, ('this must never run',))


@pytest.fixture
def trained(tmp_path):
    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = GPINet(TINY)
    model.train()
    model(torch.randn(2, 64, 6))          # move BN running stats off their defaults
    model.eval()
    path = save_weights(tmp_path / 'w.pt', model, {'note': 'test', 'val_rr': 0.5})
    return model, path


def _corr():
    return torch.randn(1, 64, 6, generator=torch.Generator().manual_seed(1))


def test_round_trip_is_bit_identical(trained):
    model, path = trained
    loaded = load_weights(path, 'cpu')
    assert loaded.config == TINY and not loaded.training
    assert loaded.weights_meta == {'note': 'test', 'val_rr': 0.5}
    a, b = model.score(_corr()), loaded.score(_corr())
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) and a[2] == b[2]
    other = GPINet(TINY)
    assert load_model_into(other, path)['note'] == 'test'
    assert torch.equal(other.score(_corr())[0], a[0])


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match='not found'):
        load_weights(tmp_path / 'nope.pt')


def test_truncated_file(trained, tmp_path):
    _, path = trained
    data = path.read_bytes()
    bad = tmp_path / 'trunc.pt'
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match='truncated or corrupt'):
        load_weights(bad)
    bad.write_bytes(b'not a torch file at all')
    with pytest.raises(ValueError, match='corrupt'):
        load_weights(bad)


def test_pickle_payload_refused(tmp_path, capsys):
    bad = tmp_path / 'evil.pt'
    torch.save({'format': FORMAT, 'version': VERSION, 'obj': Payload()}, bad)
    with pytest.raises(ValueError, match='refused'):
        load_weights(bad)
    assert 'must never run' not in capsys.readouterr().out
    raw = tmp_path / 'raw.pt'
    raw.write_bytes(pickle.dumps(Payload()))
    with pytest.raises(ValueError):
        load_weights(raw)


def test_wrong_format_or_version(trained, tmp_path):
    model, path = trained
    payload = torch.load(path, weights_only=True)
    for key, value, msg in (('format', 'something.else', 'not a gpinet_ros weights'),
                            ('version', 99, 'version 99')):
        bad = tmp_path / f'{key}.pt'
        torch.save({**payload, key: value}, bad)
        with pytest.raises(ValueError, match=msg):
            load_weights(bad)


def test_state_dict_not_matching_config(trained, tmp_path):
    _, path = trained
    payload = torch.load(path, weights_only=True)
    bad = tmp_path / 'mismatch.pt'
    torch.save({**payload, 'model_config': {**payload['model_config'], 'num_layers': 3}}, bad)
    with pytest.raises(ValueError, match='does not match'):
        load_weights(bad)
    torch.save({**payload, 'model_config': {**payload['model_config'], 'bogus': 1}}, bad)
    with pytest.raises(ValueError, match='unknown model config'):
        load_weights(bad)
    state = dict(payload['state_dict'])
    state['head.mlp.0.weight'] = torch.full_like(state['head.mlp.0.weight'], float('nan'))
    torch.save({**payload, 'state_dict': state}, bad)
    with pytest.raises(ValueError, match='non-finite'):
        load_weights(bad)


def test_load_into_refuses_other_config(trained):
    _, path = trained
    other = GPINet(ModelConfig(channels=16, num_layers=2, max_seeds=8, k1=10, k2=6,
                               use_oi=False))
    with pytest.raises(ValueError, match='use_oi'):
        load_model_into(other, path)


def test_spectral_input_starts_from_weights_without_it(trained):
    """model.spectral_input loads weights trained without it (fine-tuning): the widened
    network computes exactly what the original did, and its new input column is wired in."""
    model, path = trained
    wide = GPINet(dataclasses.replace(TINY, spectral_input=True))
    load_model_into(wide, path)
    wide.eval()
    with torch.no_grad():
        torch.testing.assert_close(wide(_corr())['logits'], model(_corr())['logits'])
        wide.embedding.stem.weight[:, 6] = 1.0          # the spectral column, zero until now
        assert not torch.allclose(wide(_corr())['logits'], model(_corr())['logits'])
    with pytest.raises(ValueError, match='spectral_input'):
        load_model_into(model, save_weights(path.with_name('wide.pt'), wide))


def test_error_is_one_line(tmp_path):
    with pytest.raises(ValueError) as info:
        load_weights(tmp_path / 'nope.pt')
    assert '\n' not in str(info.value)


# --- the front end the weights were trained on ------------------------------------------------

def test_front_end_mismatch_warns_at_load(trained, tmp_path):
    from gpinet_ros.core.config import profile_config
    from gpinet_ros.core.model.weights import FrontEndMismatchWarning, front_end_of

    model, _ = trained
    outdoor = profile_config('outdoor')
    old = {**front_end_of(outdoor), 'preprocess.voxel_size': 0.3}      # the old outdoor voxel
    path = save_weights(tmp_path / 'old.pt', model, {'front_end': old})
    with pytest.warns(FrontEndMismatchWarning, match=r'voxel_size 0.3 \(weights\) vs 0.5'):
        load_weights(path, config=outdoor)
    with pytest.warns(FrontEndMismatchWarning, match='record no front end'):
        load_weights(save_weights(tmp_path / 'legacy.pt', model, {}), config=outdoor)
    same = save_weights(tmp_path / 'same.pt', model, {'front_end': front_end_of(outdoor)})
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter('error')                 # a matching front end: silent
        load_weights(same, config=outdoor)
        load_weights(path)                             # no config: nothing to compare


def test_front_end_metric_fields_match_within_tolerance():
    """auto's measured scale lands a few percent off the preset's voxel: no warning; twice
    the voxel, or another keypoint budget, still warns."""
    from gpinet_ros.core.config import profile_config, with_overrides
    from gpinet_ros.core.model.weights import front_end_mismatch, front_end_of

    outdoor = profile_config('outdoor')
    meta = {'front_end': front_end_of(outdoor)}
    near = with_overrides(outdoor, {'preprocess.voxel_size': 0.52, 'features.fpfh_radius': 2.6})
    assert front_end_mismatch(meta, near) == ''
    far = with_overrides(outdoor, {'preprocess.voxel_size': 1.05})
    assert 'voxel_size 0.5 (weights) vs 1.05' in front_end_mismatch(meta, far)
    budget = with_overrides(outdoor, {'features.num_keypoints':
                                      outdoor.features.num_keypoints + 1})
    assert 'num_keypoints' in front_end_mismatch(meta, budget)


@pytest.mark.parametrize('profile', ['indoor', 'outdoor'])
def test_shipped_weights_front_end_matches_profile(profile):
    """The shipped weights record the front end they were trained on, and it is the profile's:
    a change to the profile's voxel, FPFH or keypoint budget fails here until they are
    retrained."""
    from pathlib import Path

    from gpinet_ros.core.config import profile_config
    from gpinet_ros.core.model.weights import front_end_mismatch, read_weights

    path = Path(__file__).resolve().parents[2] / 'weights' / f'gpinet_{profile}.pt'
    meta = read_weights(path)['meta']
    assert 'front_end' in meta, f'{path.name} records no front end: retrain'
    assert front_end_mismatch(meta, profile_config(profile)) == ''
