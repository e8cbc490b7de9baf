"""Typed configuration of the registration pipeline, one frozen dataclass per section.

Each section maps 1:1 onto a block of the YAML files in ``config/`` and onto the node's
dotted ROS parameters (``features.voxel_size`` ...). Fields are only bool, int, float or str,
so every one of them can be a ROS parameter; sentinels replace None (documented per field).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

PROFILES = ('indoor', 'outdoor')
METHODS = ('gpinet', 'nsm')
ICP_METHODS = ('none', 'gicp', 'plane_icp', 'icp')


@dataclass(frozen=True)
class PreprocessConfig:
    """Cleaning and downsampling applied to every cloud."""

    voxel_size: float = 0.05        # metres; the grid every later radius is scaled to
    min_range: float = 0.0          # drop points closer than this to the sensor; 0 = keep all
    max_range: float = 0.0          # drop points farther than this; 0 = keep all
    min_points: int = 100           # fewer points after downsampling is an error
    max_points: int = 5_000_000     # larger inputs are refused before any work is done


@dataclass(frozen=True)
class FeatureConfig:
    """Normals and FPFH descriptors (Open3D), computed for the keypoints only."""

    normal_radius: float = 0.10
    normal_max_nn: int = 30
    fpfh_radius: float = 0.25
    fpfh_max_nn: int = 100
    num_keypoints: int = 2500       # keypoint budget per cloud = correspondence budget
    seed: int = 0                   # keypoint sampling is deterministic per cloud


@dataclass(frozen=True)
class CorrespondenceConfig:
    """Nearest neighbours in L2-normalised FPFH space."""

    mutual: bool = False            # one-directional works better for learned filters


@dataclass(frozen=True)
class NSMConfig:
    """Seeds, two-stage neural spatial matching and hypothesis selection."""

    inlier_threshold: float = 0.10  # metres; residual under which a correspondence is an inlier
    sigma_d: float = 0.10           # metres; length scale of the spatial compatibility
    seed_ratio: float = 0.1         # share of correspondences kept as seeds after NMS
    max_seeds: int = 200            # cap on hypotheses (CPU budget)
    k1: int = 30                    # consensus set size after stage one
    k2: int = 20                    # consensus set size after stage two
    power_iterations: int = 10
    refine_iterations: int = 20     # re-weighted least-squares rounds on the inliers


@dataclass(frozen=True)
class EstimatorConfig:
    """Which inlier scorer feeds the NSM, and where it runs."""

    method: str = 'nsm'             # 'gpinet' (learned scores + features) | 'nsm' (network-free)
    weights: str = ''               # '' = the profile's shipped weights; else a .pt file
    fallback_to_nsm: bool = False   # unusable weights: run network-free instead of failing
    device: str = 'cpu'
    num_threads: int = 0            # torch intra-op threads; 0 = torch's default


@dataclass(frozen=True)
class RefineConfig:
    """Local refinement of the global estimate on the downsampled clouds (small_gicp)."""

    icp: str = 'gicp'               # 'none' | 'gicp' | 'plane_icp' | 'icp'
    max_correspondence_distance: float = 0.15
    max_iterations: int = 30
    max_correction_deg: float = 10.0    # larger ICP corrections are rejected as divergence
    max_correction_m: float = 0.5


@dataclass(frozen=True)
class AcceptanceConfig:
    """When a result counts as a success (see RegistrationResult.confidence)."""

    min_inliers: int = 12
    min_inlier_ratio: float = 0.02
    min_agreement: float = 0.0      # share of hypotheses agreeing with the chosen one
    min_constraint: float = 0.05    # geometry must pin down all 6 DoF (core/degeneracy.py)


@dataclass(frozen=True)
class OdometryConfig:
    """Scan-to-scan odometry on top of pair registration."""

    constant_velocity: bool = True  # try the last motion as a prior before global registration
    prior_min_fitness: float = 0.6  # ICP fitness that accepts the prior without a global search


@dataclass(frozen=True)
class GPINetConfig:
    """The whole pipeline for one profile."""

    profile: str = 'indoor'
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    correspondences: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)
    nsm: NSMConfig = field(default_factory=NSMConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    acceptance: AcceptanceConfig = field(default_factory=AcceptanceConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)

    def validate(self) -> 'GPINetConfig':
        """Raise ValueError naming the first bad field; return self when all are valid."""
        checks = [
            (self.profile in PROFILES, 'profile', f'one of {PROFILES}'),
            (self.preprocess.voxel_size > 0, 'preprocess.voxel_size', '> 0'),
            (self.preprocess.min_range >= 0, 'preprocess.min_range', '>= 0'),
            (self.preprocess.max_range == 0 or self.preprocess.max_range > self.preprocess.min_range,
             'preprocess.max_range', '0 or > preprocess.min_range'),
            (self.preprocess.min_points >= 3, 'preprocess.min_points', '>= 3'),
            (self.preprocess.max_points > self.preprocess.min_points, 'preprocess.max_points',
             '> preprocess.min_points'),
            (self.features.normal_radius > 0, 'features.normal_radius', '> 0'),
            (self.features.fpfh_radius > 0, 'features.fpfh_radius', '> 0'),
            (self.features.normal_max_nn >= 3, 'features.normal_max_nn', '>= 3'),
            (self.features.fpfh_max_nn >= 3, 'features.fpfh_max_nn', '>= 3'),
            (self.features.num_keypoints >= 10, 'features.num_keypoints', '>= 10'),
            (self.nsm.inlier_threshold > 0, 'nsm.inlier_threshold', '> 0'),
            (self.nsm.sigma_d > 0, 'nsm.sigma_d', '> 0'),
            (0 < self.nsm.seed_ratio <= 1, 'nsm.seed_ratio', 'in (0, 1]'),
            (self.nsm.max_seeds >= 1, 'nsm.max_seeds', '>= 1'),
            (self.nsm.k1 >= 3, 'nsm.k1', '>= 3'),
            (3 <= self.nsm.k2 <= self.nsm.k1, 'nsm.k2', 'in [3, nsm.k1]'),
            (self.nsm.power_iterations >= 1, 'nsm.power_iterations', '>= 1'),
            (self.nsm.refine_iterations >= 0, 'nsm.refine_iterations', '>= 0'),
            (self.estimator.method in METHODS, 'estimator.method', f'one of {METHODS}'),
            (self.estimator.num_threads >= 0, 'estimator.num_threads', '>= 0'),
            (self.refine.icp in ICP_METHODS, 'refine.icp', f'one of {ICP_METHODS}'),
            (self.refine.max_correspondence_distance > 0,
             'refine.max_correspondence_distance', '> 0'),
            (self.refine.max_iterations >= 1, 'refine.max_iterations', '>= 1'),
            (self.acceptance.min_inliers >= 3, 'acceptance.min_inliers', '>= 3'),
            (0 <= self.acceptance.min_inlier_ratio <= 1, 'acceptance.min_inlier_ratio',
             'in [0, 1]'),
            (0 <= self.acceptance.min_agreement <= 1, 'acceptance.min_agreement', 'in [0, 1]'),
            (0 <= self.acceptance.min_constraint <= 1, 'acceptance.min_constraint',
             'in [0, 1]'),
            (0 <= self.odometry.prior_min_fitness <= 1, 'odometry.prior_min_fitness',
             'in [0, 1]'),
        ]
        for ok, name, rule in checks:
            if not ok:
                raise ValueError(f'{name} = {get_field(self, name)!r} is invalid: must be {rule}')
        return self


def profile_config(profile: str) -> GPINetConfig:
    """The built-in typed config of a profile; config/<profile>.yaml mirrors it."""
    if profile == 'indoor':
        return GPINetConfig()
    if profile == 'outdoor':
        return GPINetConfig(
            profile='outdoor',
            preprocess=PreprocessConfig(voxel_size=0.30, min_range=2.0, max_range=80.0),
            # Neighbourhood sizes drive the FPFH cost: budgeted for <= 150 ms per scan.
            features=FeatureConfig(normal_radius=0.9, normal_max_nn=15, fpfh_radius=1.5,
                                   fpfh_max_nn=25, num_keypoints=1500),
            nsm=NSMConfig(inlier_threshold=0.6, sigma_d=0.6, max_seeds=100),
            refine=RefineConfig(max_correspondence_distance=1.0, max_correction_m=2.0),
        )
    raise ValueError(f'unknown profile {profile!r}: choose one of {PROFILES} or a YAML file')


# --- flattening, overrides and YAML ------------------------------------------------------------

def flatten(config: Any, prefix: str = '') -> dict[str, Any]:
    """Dotted names to leaf values: {'features.voxel_size': 0.05, ...}."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        name = f'{prefix}{f.name}'
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def get_field(config: Any, dotted: str) -> Any:
    for part in dotted.split('.'):
        config = getattr(config, part)
    return config


def _coerce(name: str, value: Any, current: Any) -> Any:
    """Cast value to the type of the field it replaces; ints are accepted for floats."""
    kind = type(current)
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif kind is str:
        if isinstance(value, str):
            return value
    raise ValueError(f'{name}: expected {kind.__name__}, got {type(value).__name__} {value!r}')


def with_overrides(config: GPINetConfig, overrides: Mapping[str, Any]) -> GPINetConfig:
    """Return a copy with dotted fields replaced (types checked); unknown names raise."""
    known = flatten(config)
    for name in overrides:
        if name not in known:
            raise ValueError(f'unknown config field {name!r}')

    def rebuild(obj: Any, prefix: str) -> Any:
        changes = {}
        for f in dataclasses.fields(obj):
            name = f'{prefix}{f.name}'
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                changes[f.name] = rebuild(value, name + '.')
            elif name in overrides:
                changes[f.name] = _coerce(name, overrides[name], value)
        return dataclasses.replace(obj, **changes)

    return rebuild(config, '')


def _flatten_dict(d: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in d.items():
        if isinstance(value, Mapping):
            out.update(_flatten_dict(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


def read_params_file(path: str | Path) -> dict[str, Any]:
    """Flat dotted dict from a plain YAML or a ROS params file (``node: ros__parameters:``)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except OSError as exc:
        raise ValueError(f'{path}: cannot read config file ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(data, Mapping):
        raise ValueError(f'{path}: expected a mapping at the top level')
    for value in list(data.values()):   # strip `<node name>: ros__parameters:`
        if isinstance(value, Mapping) and 'ros__parameters' in value:
            data = value['ros__parameters'] or {}
            break
    return _flatten_dict(data)


def core_names() -> set[str]:
    return set(flatten(GPINetConfig()))


def config_from_flat(flat: Mapping[str, Any]) -> GPINetConfig:
    """Build a config from dotted names: the profile's defaults, then the given fields.

    Names outside the core's sections (node-only keys such as ``mode``) are ignored here.
    """
    base = profile_config(str(flat.get('profile', 'indoor')))
    ours = core_names()
    sections = {n.split('.')[0] for n in ours if '.' in n}
    unknown = [n for n in flat if n not in ours and n.split('.')[0] in sections]
    if unknown:
        raise ValueError(f'unknown config field(s): {", ".join(sorted(unknown))}')
    return with_overrides(base, {k: v for k, v in flat.items() if k in ours}).validate()


def load_config(source: str | Path = 'indoor',
                overrides: Mapping[str, Any] | None = None) -> GPINetConfig:
    """A profile name or a YAML/params file, then dotted overrides; validated."""
    text = str(source)
    if text in PROFILES:
        flat: dict[str, Any] = {'profile': text}
    elif text.endswith(('.yaml', '.yml')) or Path(text).exists():
        flat = read_params_file(text)
    else:
        raise ValueError(f'unknown profile {text!r}: choose one of {PROFILES} or a YAML file')
    flat.update(overrides or {})
    return config_from_flat(flat)


def parse_override(text: str) -> tuple[str, Any]:
    """'nsm.k1=40' -> ('nsm.k1', 40), values parsed as YAML scalars."""
    name, sep, value = text.partition('=')
    if not sep or not name:
        raise ValueError(f'override {text!r} must look like section.field=value')
    return name.strip(), yaml.safe_load(value)
