"""Weights files: {'format', 'version', 'model_config', 'state_dict', 'meta'} via torch.save.

Loading uses torch.load(weights_only=True), so a file carrying pickled code is refused, and
the architecture is rebuilt from the stored ModelConfig (the weights fix the shape). Every
failure is one ValueError line naming the file.

meta['front_end'] records the front end the training correspondences came from (voxel, FPFH
neighbourhoods, keypoint budget: FRONT_END_FIELDS). The network learns the statistics of those
correspondences, so loading weights for a profile whose front end differs warns.
"""

from __future__ import annotations

import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from .config import ModelConfig
from .gpinet import GPINet

FORMAT = 'gpinet_ros.weights'
VERSION = 1
FRONT_END_FIELDS = ('preprocess.voxel_size', 'features.normal_neighbors', 'features.fpfh_radius',
                    'features.fpfh_max_nn', 'features.num_keypoints')


# Metric fields (m) match within this relative tolerance: profile auto sets them from the
# measured scale, which lands a few percent off a preset's round numbers on the same sensor, and
# a neighbourhood a quarter wider or narrower holds about the same structure; beyond that the
# descriptors' statistics drift from what the network learned.
METRIC_FIELDS = ('preprocess.voxel_size', 'features.fpfh_radius')
METRIC_TOLERANCE = 0.25


def _same(name: str, recorded: Any, current: Any) -> bool:
    if name in METRIC_FIELDS and isinstance(recorded, (int, float)) and recorded > 0:
        return abs(current / recorded - 1.0) <= METRIC_TOLERANCE
    return recorded == current


class FrontEndMismatchWarning(UserWarning):
    """Weights trained on another front end than the one they are loaded for."""


def front_end_of(config) -> dict[str, Any]:
    """The front-end fields of a GPINetConfig that shape the correspondences, dotted names."""
    from ..config import get_field

    return {name: get_field(config, name) for name in FRONT_END_FIELDS}


def front_end_mismatch(meta: Mapping[str, Any], config) -> str:
    """'' when the weights' recorded front end matches config's, else one line saying how
    it differs (or that the weights record none)."""
    recorded = meta.get('front_end')
    if not isinstance(recorded, Mapping) or not recorded:
        return 'the weights record no front end (trained before front ends were recorded)'
    current = front_end_of(config)
    diffs = [f'{k} {recorded[k]!r} (weights) vs {v!r} (profile)' for k, v in current.items()
             if k in recorded and not _same(k, recorded[k], v)]
    missing = [k for k in current if k not in recorded]
    if missing:
        diffs.append('not recorded: ' + ', '.join(missing))
    return '; '.join(diffs)


def save_weights(path: str | Path, model: GPINet, meta: Mapping[str, Any] | None = None) -> Path:
    """Write model config + state dict (CPU tensors) + meta (plain types only). Atomic."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {'format': FORMAT, 'version': VERSION, 'model_config': model.config.to_dict(),
               'state_dict': {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
               'meta': dict(meta or {})}
    tmp = path.with_name(path.name + '.tmp')
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def read_weights(path: str | Path) -> dict[str, Any]:
    """Validated payload of a weights file (state dict on CPU); ValueError when unusable."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f'{path}: weights file not found')
    try:
        with warnings.catch_warnings():     # torch warns about foreign pickle protocols
            warnings.simplefilter('ignore')
            payload = torch.load(path, map_location='cpu', weights_only=True)
    except pickle.UnpicklingError as exc:
        # weights_only names a disallowed class or function 'Unsupported global'; any other
        # unpickling failure means bytes that are not a torch weights file at all.
        if 'unsupported global' in str(exc).lower():
            raise ValueError(f'{path}: refused, the file holds pickled objects other than '
                             'tensors and plain containers') from None
        raise ValueError(f'{path}: truncated or corrupt weights file (not a torch zip '
                         'archive of tensors)') from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError, KeyError,
            IndexError, TypeError, AttributeError) as exc:
        raise ValueError(f'{path}: truncated or corrupt weights file '
                         f'({_first_line(exc)})') from None
    if not isinstance(payload, dict) or payload.get('format') != FORMAT:
        raise ValueError(f'{path}: not a gpinet_ros weights file (format != {FORMAT!r})')
    if payload.get('version') != VERSION:
        raise ValueError(f'{path}: weights format version {payload.get("version")!r} is not '
                         f'supported (expected {VERSION})')
    for key, kind in (('model_config', dict), ('state_dict', dict), ('meta', dict)):
        if not isinstance(payload.get(key), kind):
            raise ValueError(f'{path}: weights file lacks a valid {key!r} entry')
    try:
        payload['model_config'] = ModelConfig.from_dict(payload['model_config'])
    except ValueError as exc:
        raise ValueError(f'{path}: stored model config is invalid: {exc}') from None
    for name, value in payload['state_dict'].items():
        if not isinstance(value, torch.Tensor):
            raise ValueError(f'{path}: state dict entry {name!r} is not a tensor')
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise ValueError(f'{path}: state dict entry {name!r} holds non-finite values')
    return payload


def load_weights(path: str | Path, device: str | torch.device = 'cpu', config=None) -> GPINet:
    """Build a GPINet from the stored config, load the weights, eval mode, on `device`.

    The stored meta is available as `model.weights_meta`. With a GPINetConfig, a front end
    other than the recorded one gives a FrontEndMismatchWarning.
    """
    payload = read_weights(path)
    model = GPINet(payload['model_config'])
    _load_state(model, payload['state_dict'], path)
    model.weights_meta = payload['meta']
    if config is not None:
        why = front_end_mismatch(payload['meta'], config)
        if why:
            text = (f'{path}: front end of the GPI-Net weights differs from the '
                    f"{config.profile} profile's: {why}; retrain (gpinet-train) for best results")
            warnings.warn(text, FrontEndMismatchWarning, stacklevel=2)
    return model.to(device).eval()


def load_model_into(model: GPINet, path: str | Path) -> dict[str, Any]:
    """Load a weights file into an existing model; refuse when the stored config differs,
    except for a model with spectral_input loading weights without it (widen_inputs).

    Returns the stored meta.
    """
    payload = read_weights(path)
    differs = model.config.diff(payload['model_config'])
    if differs == ['spectral_input'] and model.config.spectral_input:
        payload['state_dict'] = widen_inputs(payload['state_dict'])
    elif differs:
        detail = ', '.join(f'{k}: model {getattr(model.config, k)!r} vs file '
                           f'{getattr(payload["model_config"], k)!r}' for k in differs)
        raise ValueError(f'{path}: stored model config differs ({detail})')
    _load_state(model, payload['state_dict'], path)
    return payload['meta']


def widen_inputs(state: dict) -> dict:
    """The state dict of a network without spectral_input, for the same network with it: the
    stem's new input column starts at zero and the guide passes the score through, so the
    widened network computes exactly what the original did (fine-tuning starts from there)."""
    out = dict(state)
    stem = state['embedding.stem.weight']                       # (C, 6, 1)
    out['embedding.stem.weight'] = torch.cat([stem, torch.zeros_like(stem[:, :1])], dim=1)
    guide, bias = state['guide.weight'], state['guide.bias']    # (6, 7, 1): cat(x, r) -> x
    w = torch.zeros(7, 8, 1, dtype=guide.dtype)
    w[:6, :6], w[:6, 7], w[6, 6] = guide[:, :6], guide[:, 6], 1.0
    out['guide.weight'], out['guide.bias'] = w, torch.cat([bias, bias.new_zeros(1)])
    return out


def _load_state(model: nn.Module, state: dict, path: str | Path) -> None:
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    extra = sorted(set(state) - set(own))
    shapes = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or extra or shapes:
        parts = [f'{len(v)} {what} (e.g. {v[0]})' for what, v in
                 (('missing', missing), ('unexpected', extra), ('mis-shaped', shapes)) if v]
        raise ValueError(f'{path}: state dict does not match the model config: '
                         + '; '.join(parts))
    model.load_state_dict(state, strict=True)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:160] if text else type(exc).__name__
