"""Profile `auto`: the pipeline's metric scales from the data, everything else from a preset.

`resolve_auto(config, src_points, tgt_points=None, explicit=())` turns a config of profile
`auto` into one of a real preset:

1. The scale: each cloud's `cloud_scale` (core/sensor.py: the larger of 3 x its point spacing
   and its far range / 75, as KISS-ICP derives its voxel from the range); a pair takes the
   coarser (both clouds must be downsampled alike). A `preprocess.voxel_size` the user set
   is the scale itself, and nothing is measured.
2. The preset: the one whose voxel is nearest to that scale on a log scale
   (profiles.nearest_preset; indoor below 0.158 m, outdoor above). It gives every field that
   is not a scale, and its name is the resolved profile, because the shipped GPI-Net weights,
   the verification model and the success thresholds belong to a preset.
3. The scale fields (SCALE_FIELDS) as named multiples of the scale: voxel 1 x, FPFH radius
   5 x, inlier threshold and sigma_d 1.55 x, overlap radius 2 x (core/sensor.scales_from),
   and the ICP distances and the minimum range in the preset's own multiples of its voxel
   (outdoor's 2 m cut, 4 of its voxels, is a car's body and the ring of returns off it: a
   sensor that ranges 4 x nearer is carried by something smaller, and the preset's cut would
   take the walls of a corridor from a hand-held sensor; indoor cuts nothing).
4. The fields the user set (`explicit`: YAML keys, --set, -p; and any field whose value
   differs from the unresolved `auto` config's) win over 2 and 3.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Any, Iterable

import numpy as np

from .config import flatten, get_field, GPINetConfig, profile_config, with_overrides
from .profiles import AUTO, nearest_preset
from .sensor import cloud_scale, measure_sensor, RANGE_DIVISOR, scales_from, SPACING_MULTIPLE

VOXEL = 'preprocess.voxel_size'


def _scale_fields(scale: float, preset: str) -> dict[str, float]:
    """The scale fields of `preset` at `scale` (m), to the micrometre."""
    s = scales_from(scale)
    base = profile_config(preset)
    follow = scale / base.preprocess.voxel_size     # the preset's own multiples of its voxel
    values = {
        VOXEL: s.voxel,
        'features.fpfh_radius': s.fpfh_radius,
        'nsm.inlier_threshold': s.inlier_threshold,
        'nsm.sigma_d': s.inlier_threshold,
        'acceptance.overlap_radius': s.overlap_radius,
        'preprocess.min_range': base.preprocess.min_range * follow,
        'refine.max_correspondence_distance': base.refine.max_correspondence_distance * follow,
        'refine.voxel_resolution': base.refine.voxel_resolution * follow,
    }
    return {k: round(v, 6) for k, v in values.items()}


SCALE_FIELDS = tuple(_scale_fields(1.0, 'indoor'))


@dataclass(frozen=True)
class CloudScale:
    """How one cloud's scale was measured (m)."""

    what: str                   # 'source' | 'target' | 'scan'
    points: int
    spacing: float              # median nearest-neighbour distance
    far_range: float            # 95th percentile of the range
    scale: float

    @property
    def rule(self) -> str:
        """Which term of the scale rule won."""
        return 'spacing' if SPACING_MULTIPLE * self.spacing >= self.far_range / RANGE_DIVISOR \
            else 'range'

    def text(self) -> str:
        return (f'{self.what} {self.scale:.3f} m from {self.rule} ({SPACING_MULTIPLE:g} x '
                f'spacing {self.spacing:.3f} m, far range {self.far_range:.1f} m / '
                f'{RANGE_DIVISOR:g})')


@dataclass(frozen=True)
class ScaleReport:
    """What `auto` resolved to: the scale, the preset and where each came from."""

    scale: float                # m, the voxel the pipeline runs at
    preset: str                 # the resolved profile
    clouds: tuple[CloudScale, ...] = ()     # empty when the user set the voxel
    fields: dict[str, Any] = field(default_factory=dict)   # the scale fields auto set
    kept: tuple[str, ...] = ()  # fields the user set, which won over auto's
    time_ms: float = 0.0        # measuring and resolving

    @property
    def origin(self) -> str:
        if not self.clouds:
            return f'{VOXEL} as set'
        return '; '.join(c.text() for c in self.clouds)

    def text(self) -> str:
        """'auto 0.502 m (voxel 0.502 m; source 0.502 m from range (...)), preset outdoor'."""
        kept = f'; kept as set: {", ".join(self.kept)}' if self.kept else ''
        return (f'auto {self.scale:.3f} m (voxel {self.fields.get(VOXEL, self.scale):.3f} m; '
                f'{self.origin}), preset {self.preset}{kept}')

    def summary(self) -> dict[str, Any]:
        """Flat JSON-able numbers (gpinet-register --json, /diagnostics, config.yaml)."""
        out: dict[str, Any] = {'profile': AUTO, 'scale_m': round(self.scale, 6),
                               'preset': self.preset, 'from': self.origin, 'text': self.text(),
                               'fields': dict(self.fields), 'kept': list(self.kept),
                               'time_ms': round(self.time_ms, 1)}
        for c in self.clouds:
            out[f'{c.what}_scale_m'] = round(c.scale, 6)
        return out


def measure_scale(points: np.ndarray, what: str) -> CloudScale:
    """The cloud scale of one cloud; ValueError saying why it cannot be measured."""
    hint = ("; name a preset (profile indoor / outdoor) or set preprocess.voxel_size")
    try:
        model = measure_sensor(points)
    except ValueError as exc:
        raise ValueError(f'profile auto: cannot measure the scale of the {what} cloud: '
                         f'{exc}{hint}') from None
    scale = cloud_scale(model)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f'profile auto: the {what} cloud has no measurable scale (spacing '
                         f'{model.spacing:g} m, far range {model.far_range:g} m: all points '
                         f'at one place?){hint}')
    return CloudScale(what, model.points, model.spacing, model.far_range, scale)


def kept_fields(config: GPINetConfig, explicit: Iterable[str] = ()) -> tuple[str, ...]:
    """The fields of an unresolved `auto` config that win over auto's: those named in
    `explicit` and those whose value differs from the plain `auto` config's."""
    names, base = flatten(config), flatten(profile_config(AUTO))
    # a params file's node-only keys (mode, qos.depth, ...) are no core field: ignored, as
    # config_from_flat ignores them; a misspelt name in a core section is an error
    sections = {n.split('.')[0] for n in names if '.' in n}
    explicit = {n for n in explicit if n in names or n.split('.')[0] in sections}
    unknown = sorted(explicit - set(names))
    if unknown:
        raise ValueError(f'unknown config field(s): {", ".join(unknown)}')
    wanted = set(explicit) | {n for n, v in names.items() if v != base[n]}
    return tuple(n for n in names if n in wanted and n != 'profile')


def resolve_auto(config: GPINetConfig, src_points: np.ndarray,
                 tgt_points: np.ndarray | None = None, explicit: Iterable[str] = ()
                 ) -> tuple[GPINetConfig, ScaleReport | None]:
    """A config of a real preset for these clouds, and how it was reached (module
    docstring); a config of a preset comes back as it is, with no report. ValueError when a
    cloud's scale cannot be measured or the resolved config is invalid."""
    if config.profile != AUTO:
        return config, None
    t0 = time.perf_counter()
    kept = kept_fields(config, explicit)
    clouds: tuple[CloudScale, ...] = ()
    if VOXEL in kept:
        scale = config.preprocess.voxel_size
    else:
        names = ('scan',) if tgt_points is None else ('source', 'target')
        pts = (src_points,) if tgt_points is None else (src_points, tgt_points)
        clouds = tuple(measure_scale(p, n) for p, n in zip(pts, names))
        scale = round(max(c.scale for c in clouds), 6)     # to the micrometre, as the fields
    preset = nearest_preset(scale).name
    auto_set = {k: v for k, v in _scale_fields(scale, preset).items() if k not in kept}
    values = {**auto_set, **{n: get_field(config, n) for n in kept}}
    try:
        resolved = with_overrides(profile_config(preset), values).validate()
    except ValueError as exc:
        raise ValueError(f'profile auto: scale {scale:.4g} m gives an invalid config: '
                         f'{exc}') from None
    return resolved, ScaleReport(scale, preset, clouds, auto_set, kept,
                                 1e3 * (time.perf_counter() - t0))
