"""ModelConfig: the architecture switches of GPI-Net (and its PG-Net baseline).

Fields are bool, int, float or str only, so the config can be stored with weights and mirrored
as ROS parameters. Two weights files are compatible exactly when their ModelConfigs are equal.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from ..config import _param, check_fields, dataclass_from_dict
from ..profiles import get_profile


@dataclass(frozen=True)
class ModelConfig:
    """Width, depth and block switches, and the settings of the pass-1 guidance hypothesis.

    The last block (seed_ratio ... power_iterations) is part of the network, not of the
    pipeline's pose estimate: progressive guidance fits one NSM hypothesis inside the forward
    pass (from the pass-1 logits) and feeds its residuals to pass 2. The weights were trained
    with these values, so they are stored with them. max_seeds is 100 here while the indoor
    profile's nsm.max_seeds is 200 on purpose: the internal hypothesis runs in every training
    step on every sample, and only has to be good enough to give informative residuals; the
    final pose (core/pipeline.py) uses the profile's NSMConfig.
    """

    channels: int = _param(128, 'C; a multiple of 8 (DMG pyramid) divisible by groups', 8, 4096)
    num_layers: int = _param(12, 'contextual-embedding layers (PG-Net: 12)', 1, 256)
    groups: int = _param(4, 'GDFA groups and channel-shuffle groups', 1, 256)
    attention_reduction: int = _param(16, 'channel attention bottleneck C -> C / r', 1, 4096)
    head_channels: int = _param(32, 'classification head width', 1, 4096)
    use_oi: bool = _param(True, 'orthogonal integration (paper 3.3)')
    use_gfa: bool = _param(True, 'Gestalt feature attention (paper 3.4)')
    use_dmg: bool = _param(True, 'dual-path multi-granularity aggregation (paper 3.5)')
    gfa_cross_attention: bool = _param(False, "the paper's cross step m1 <-> m2 (not in the "
                                              'release)')
    released_code_variant: bool = _param(False, "True = as the authors' code: OI and GFA "
                                                'cross off')
    num_passes: int = _param(2, 'progressive guidance: 1 = no residual feedback pass', 1, 2)
    spectral_input: bool = _param(False, "each correspondence's spectral score (M_sc's leading "
                                         'eigenvector, scaled to the RMS radius) as a 7th input '
                                         'channel; not in the paper')
    sigma_d: float = _param(0.10, 'metres; spatial-consistency length scale (outdoor 0.6)',
                            1e-4, 100.0)
    inlier_threshold: float = _param(0.10, 'metres; pass-1 NMS radius and NSM inlier test',
                                     1e-4, 100.0)
    seed_ratio: float = _param(0.1, 'pass-1 hypothesis: share of correspondences as seeds',
                               1e-4, 1.0)
    max_seeds: int = _param(100, 'pass-1 hypothesis: cap on seeds (training cost; see above)',
                            1, 100_000)
    k1: int = _param(30, 'pass-1 hypothesis: NSM stage-1 consensus set', 3, 10_000)
    k2: int = _param(20, 'pass-1 hypothesis: NSM stage-2 consensus set (<= k1)', 3, 10_000)
    power_iterations: int = _param(10, 'pass-1 hypothesis: power-iteration steps', 1, 1000)

    @property
    def oi_enabled(self) -> bool:
        return self.use_oi and not self.released_code_variant

    @property
    def cross_enabled(self) -> bool:
        return self.use_gfa and self.gfa_cross_attention and not self.released_code_variant

    def validate(self) -> 'ModelConfig':
        """Raise ValueError naming the first bad field; return self when valid."""
        try:
            check_fields(self)
        except ValueError as exc:
            raise ValueError(f'model.{exc}') from None
        checks = [
            (self.channels % 8 == 0, 'channels', 'a multiple of 8'),
            (self.channels % self.groups == 0, 'groups', 'divide channels'),
            (self.k2 <= self.k1, 'k2', 'in [3, k1]'),
        ]
        for ok, name, rule in checks:
            if not ok:
                raise ValueError(f'model.{name} = {getattr(self, name)!r} is invalid: '
                                 f'must be {rule}')
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'ModelConfig':
        """Strict: unknown or missing keys and wrong types raise ValueError."""
        return dataclass_from_dict(cls, data, 'model').validate()

    def diff(self, other: 'ModelConfig') -> list[str]:
        """Names of the fields in which two configs differ."""
        a, b = self.to_dict(), other.to_dict()
        return [k for k in a if a[k] != b[k]]


def model_config_for_profile(profile: str, fast: bool = True) -> ModelConfig:
    """Default architecture per profile: fast CPU variant (C 64, 4 layers) or paper size."""
    scale = get_profile(profile)
    size = dict(channels=64, num_layers=4) if fast else {}
    return ModelConfig(sigma_d=scale.sigma_d, inlier_threshold=scale.inlier_threshold, **size)
