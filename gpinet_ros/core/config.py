"""Typed configuration of the registration pipeline, one frozen dataclass per section.

Each section maps 1:1 onto a block of the YAML files in ``config/`` and onto the node's
dotted ROS parameters (``preprocess.voxel_size`` ...). Fields are only bool, int, float or str,
so every one of them can be a ROS parameter; sentinels replace None (documented per field).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from .profiles import AUTO, get_profile, PIPELINE_DEFAULT, PIPELINE_PROFILES, PROFILES

INDOOR, OUTDOOR = get_profile('indoor'), get_profile('outdoor')
METHODS = ('gpinet', 'nsm')
ICP_METHODS = ('none', 'gicp', 'vgicp', 'plane_icp', 'icp')


def _param(default: Any, description: str, lo: float | None = None, hi: float | None = None,
           choices: tuple[str, ...] | None = None, read_only: bool = False) -> Any:
    """A config field with the metadata that validate() and the ROS descriptors read.

    ``read_only``: fixed once the node has started (a new model, device or QoS is needed).
    """
    return field(default=default, metadata={
        'description': description, 'range': None if lo is None else (lo, hi),
        'choices': choices, 'read_only': read_only})


@dataclass(frozen=True)
class PreprocessConfig:
    """Cleaning and downsampling applied to every cloud."""

    voxel_size: float = _param(INDOOR.voxel_size, 'voxel grid in metres; radii below scale '
                                                  'with it', 1e-3, 10.0)
    min_range: float = _param(0.0, 'drop points closer to the sensor (m); 0 = keep all',
                              0.0, 1000.0)
    max_range: float = _param(0.0, 'drop points farther from the sensor (m); 0 = keep all',
                              0.0, 1000.0)
    min_points: int = _param(100, 'fewer points after downsampling is an error', 3, 10**6)
    max_points: int = _param(5_000_000, 'larger inputs are refused before any work', 10, 10**8)


@dataclass(frozen=True)
class FeatureConfig:
    """Normals (small_gicp, k nearest) and FPFH (Open3D), computed for the keypoints only."""

    normal_neighbors: int = _param(30, 'neighbours per normal / covariance', 3, 1000)
    fpfh_radius: float = _param(INDOOR.fpfh_radius, 'FPFH support radius (m)', 1e-3, 100.0)
    fpfh_max_nn: int = _param(100, 'FPFH neighbours at most; drives the cost', 3, 1000)
    num_keypoints: int = _param(2500, 'keypoint budget per cloud = correspondence budget',
                                10, 100_000)
    seed: int = _param(0, 'keypoint sampling seed (deterministic per cloud)', 0, 2**31 - 1)


@dataclass(frozen=True)
class CorrespondenceConfig:
    """Nearest neighbours in L2-normalised FPFH space."""

    mutual: bool = _param(False, 'keep only mutual nearest neighbours (one-directional '
                                 'works better for learned filters)')


@dataclass(frozen=True)
class NSMConfig:
    """Seeds, two-stage neural spatial matching and hypothesis selection."""

    inlier_threshold: float = _param(INDOOR.inlier_threshold, 'residual (m) under which a '
                                     'correspondence is an inlier', 1e-3, 100.0)
    sigma_d: float = _param(INDOOR.sigma_d, 'length scale (m) of the spatial compatibility',
                            1e-3, 100.0)
    seed_ratio: float = _param(0.1, 'share of correspondences kept as seeds after NMS',
                               1e-3, 1.0)
    max_seeds: int = _param(200, 'cap on hypotheses (CPU budget)', 1, 10_000)
    k1: int = _param(30, 'consensus set size after stage one', 3, 1000)
    k2: int = _param(20, 'consensus set size after stage two (<= k1)', 3, 1000)
    power_iterations: int = _param(10, 'power-iteration steps for the leading eigenvector',
                                   1, 1000)
    refine_iterations: int = _param(20, 're-weighted least-squares rounds on the inliers',
                                    0, 1000)


@dataclass(frozen=True)
class EstimatorConfig:
    """Which inlier scorer feeds the NSM, and where it runs."""

    # `method` names the inlier *scorer* only: either way the pose comes from the same seeds,
    # two-stage NSM and refinement (core/pipeline.py).
    method: str = _param('nsm', "inlier scorer feeding the NSM: 'gpinet' (learned scores + "
                                "features) or 'nsm' (spectral, network-free)", choices=METHODS,
                         read_only=True)
    weights: str = _param('', "GPI-Net weights file; '' = the profile's shipped weights",
                          read_only=True)
    fallback_to_nsm: bool = _param(False, 'unusable weights or device: run network-free on '
                                          'the CPU instead of failing', read_only=True)
    device: str = _param('cpu', "torch device of both methods, e.g. 'cpu', 'cuda', 'cuda:1'",
                         read_only=True)
    num_threads: int = _param(0, "torch intra-op threads; 0 = torch's default", 0, 256,
                              read_only=True)


@dataclass(frozen=True)
class RefineConfig:
    """Local refinement of the global estimate on the downsampled clouds (small_gicp)."""

    icp: str = _param('gicp', 'local refinement after the global estimate',
                      choices=ICP_METHODS)
    max_correspondence_distance: float = _param(INDOOR.icp_distance, 'ICP matching distance (m)',
                                                1e-3, 100.0)
    voxel_resolution: float = _param(0.2, "vgicp: voxel size of the target's Gaussian map (m)",
                                     1e-3, 100.0)
    max_iterations: int = _param(30, 'ICP iterations at most', 1, 1000)
    max_correction_deg: float = _param(10.0, 'larger ICP rotations are rejected as '
                                             'divergence', 0.0, 180.0)
    max_correction_m: float = _param(0.5, 'larger ICP translations are rejected as '
                                          'divergence', 0.0, 1000.0)
    num_threads: int = _param(2, 'small_gicp threads (normals, KD-tree, ICP); 0 = all cores',
                              0, 256)


@dataclass(frozen=True)
class AcceptanceConfig:
    """When a result counts as a success: cheap inlier pre-filters, then verification on
    the dense clouds (core/verification.py) decides."""

    min_inliers: int = _param(5, 'pre-filter: inlier correspondences needed', 3, 10**6)
    min_inlier_ratio: float = _param(0.002, 'pre-filter: inlier share needed', 0.0, 1.0)
    min_agreement: float = _param(0.0, 'pre-filter: share of strong hypotheses that must '
                                       'agree with the chosen one', 0.0, 1.0)
    min_constraint: float = _param(0.05, 'geometry must pin down all 6 DoF '
                                         '(core/degeneracy.py)', 0.0, 1.0)
    max_slide: float = _param(0.25, 'degeneracy test of a pose under min_constraint: ICP '
                                    'restarted 2/3 of refine.max_correspondence_distance off '
                                    "along the clouds' weak motions must come back to within "
                                    'this share of the offset (core/degeneracy.slide_test); '
                                    '0 = the constraint score alone vetoes', 0.0, 10.0)
    min_confidence: float = _param(0.5, 'verification confidence needed (calibrated '
                                        'probability that the pose is right)', 0.0, 1.0)
    overlap_radius: float = _param(INDOOR.overlap_radius, 'verification: a point has a '
                                   'partner in the other cloud within this distance (m)',
                                   1e-3, 100.0)
    max_verify_points: int = _param(6000, 'verification: points sampled per cloud (cost)',
                                    100, 10**6)
    free_space: bool = _param(True, 'verification: check that no source point lies in '
                                    'space the target sensor saw through (targets seen '
                                    'from one viewpoint: scans, depth frames; skipped, and '
                                    'said, for fused fragments and maps)')
    # one value for every sensor: the excess over the target's own resampling means the same
    # on all of them (correct calibration poses of every sensor class stay under 0.025:
    # doc/sensors.md, "The free-space test from the sensor model")
    max_free_space: float = _param(0.06, 'verification: veto when the share of the source '
                                         "in the target's free space exceeds the target's "
                                         'own resampling by more than this', 0.0, 1.0)
    free_space_bin_deg: float = _param(0.5, "verification: the finest bin of the target's "
                                            'range image (degrees); the bin is twice the '
                                            "target sensor's measured angular step",
                                            0.1, 30.0)


@dataclass(frozen=True)
class EffortConfig:
    """Adaptive effort: when the first attempt does not verify, try harder (in this order,
    stopping at the first attempt that verifies) within a budget of work, so that the same
    pair gets the same decision on a quiet and on a busy machine; wall-clock time only caps."""

    max_attempts: int = _param(5, 'escalation attempts after the first at most (the steps '
                                  'rivals, mutual, seeds, keypoints, scorer, in this order); '
                                  '0 = first attempt only', 0, 10)
    max_time_ms: float = _param(120_000.0, 'wall-clock cap (ms): no new escalation attempt '
                                           'starts after this much time on the pair, and the '
                                           'message says so; a safety net, not the budget',
                                1.0, 3_600_000.0)
    rivals: int = _param(3, 'distinct runner-up hypotheses refined and verified before new '
                            'matching is tried', 0, 100)
    keypoints: int = _param(5000, 'keypoint budget of the escalated attempt; 0 = skip',
                            0, 100_000)
    max_seeds: int = _param(400, 'hypotheses of the escalated attempts', 1, 10_000)
    other_scorer: bool = _param(True, "try the other inlier scorer last (GPI-Net's shipped "
                                      'weights for nsm, nsm for gpinet)')
    sure_confidence: float = _param(0.95, 'an accepted pose less confident than this must '
                                          'beat its distinct rivals (ambiguity check)',
                                    0.0, 1.0)
    ambiguity_margin: float = _param(0.2, 'reject as ambiguous when a distinct rival verifies '
                                          'within this confidence of the chosen pose',
                                     0.0, 1.0)
    doubt_unsure: bool = _param(True, 'an accepted pose under sure_confidence that no '
                                      'runner-up makes ambiguous is checked against the most '
                                      'thorough search (keypoints, max_seeds), budget or not: '
                                      'a distinct pose it finds that verifies as well makes it '
                                      'ambiguous; none of its hypotheses near the pose leaves '
                                      'it unreproduced (rejected)')
    ambiguity_tight_z: float = _param(2.0, 'a rival within ambiguity_margin makes the pose '
                                           'ambiguous only when it fits about as tightly: its '
                                           'tight_share at most this many standard errors '
                                           "below the chosen pose's (large = confidence "
                                           'alone)', 0.0, 1000.0)
    # rival_gap: in a symmetric scene each mode is supported by its own share of the FPFH
    # inliers, so a wrong first choice leaves the true mode's support close to its own (gap
    # under about 0.5; synthetic room/748, 120 deg off, has 0.51); a scene with one solution
    # leaves the other modes chance support (gap near 1). The value is the margin between
    # (rival_modes.py counts the sure pairs each value contests).
    rival_gap: float = _param(0.55, 'a sure pose whose best hypothesis of another mode '
                                    '(score_gap, same_mode_share) has more than 1 - rival_gap '
                                    'of its FPFH support (a symmetric or repetitive scene) is '
                                    'checked against its rivals like an unsure one; 0 = never',
                              0.0, 1.0)
    # rival_tries: same-mode runner-ups are skipped, so the best few remaining hypotheses are
    # the other modes themselves; a rival mode is among the first few or it has too little
    # support to matter (3 and 6 gave the same decisions on all four splits)
    rival_tries: int = _param(3, 'runner-up hypotheses of another mode refined (ICP) and '
                                 'verified at most when a sure pose is contested (rival_gap)',
                              1, 1000)
    same_mode_share: float = _param(0.5, 'a hypothesis at least this share of whose FPFH '
                                         'inliers are inliers of the accepted pose too is that '
                                         'pose from another seed, not a rival: it is left out '
                                         'of score_gap and of the rival check (0 = never)',
                                    0.0, 1.0)
    top_k: int = _param(1, 'distinct verified hypotheses to return '
                           '(RegistrationResult.alternatives); > 1 verifies rivals always',
                        1, 100)
    distinct_deg: float = _param(INDOOR.max_rotation_deg, 'hypotheses further apart in '
                                 'rotation are distinct (the success threshold)', 0.0, 180.0)
    distinct_m: float = _param(INDOOR.max_translation_m, 'hypotheses further apart in '
                               'translation are distinct', 0.0, 1000.0)


@dataclass(frozen=True)
class OdometryConfig:
    """Scan-to-scan odometry on top of pair registration."""

    constant_velocity: bool = _param(True, 'predict each scan from the last plausible motion '
                                           '(scaled by the stamps); off: from identity')
    track: bool = _param(True, 'track each scan by VGICP against the last accepted one and run '
                               'the global registration only when tracking is not verified; '
                               'off: global registration on every scan')
    global_every: int = _param(0, 'every N tracked scans also run the global registration and '
                                  'report the disagreement on /diagnostics; 0 = off', 0, 10**6)
    max_speed: float = _param(40.0, 'a tracked motion faster than this (m/s) is implausible: '
                                    'register globally instead', 0.0, 1000.0)
    max_rotation_rate: float = _param(180.0, 'a tracked rotation faster than this (deg/s) is '
                                             'implausible: register globally instead',
                                      0.0, 100000.0)
    max_gap_periods: float = _param(2.5, 'stamps further apart than this many sensor periods '
                                         '(the median spacing of the last accepted scans; '
                                         'odometry.scan_period until one is known) mean '
                                         'dropped scans or a pause: register globally first; '
                                         '0 = never', 0.0, 1e6)
    scan_period: float = _param(0.1, 'assumed time between scans (s) when none are given '
                                     '(library use without stamps)', 1e-3, 3600.0)
    min_track_overlap: float = _param(0.5, "share of the scan's points that tracking ICP must "
                                           'match (cheap gate before verification)', 0.0, 1.0)
    # 10: the lowest end drift on the 16-beam street and the depth-camera room, within 0.1% of
    # the best on the solid-state street and MulRan, at the time of 0 (studies/local_map_default)
    local_map_scans: int = _param(10, 'track against a local map (VGICP voxels in the odom '
                                      'frame) of the accepted scans, voxels unseen for this '
                                      'many scans dropped, as KISS-ICP; 0 = against the last '
                                      'accepted scan only', 0, 10**4)
    agree_deg: float = _param(1.0, 'second opinion on a tracked step under '
                                   'effort.sure_confidence: a second tracking (the other '
                                   'target and prior) must land within this rotation (deg), '
                                   'else the global estimate must agree within '
                                   'effort.distinct_deg / distinct_m', 0.0, 180.0)
    agree_m: float = _param(0.2, 'the same for translation (m)', 0.0, 1000.0)
    verify_points: int = _param(2000, "points per cloud that verify a tracked scan (cost; "
                                      'the global step uses acceptance.max_verify_points)',
                                100, 10**6)
    deskew: bool = _param(False, 'undo motion distortion with the predicted motion, from a '
                                 "per-point 't'/'time' field or else from the azimuth")
    # off by default: the held part of such a step is the prior's guess, not a measurement,
    # and a step the geometry cannot pin down is refused (issue 26's ruling); on, for a stack
    # that fuses the covariance (it is large along the held motions) with wheel odometry
    hold_weak_motions: bool = _param(False, 'a tracked step refused only as degenerate (a '
                                            'corridor, a wall) keeps the constant-velocity '
                                            'prior along the weak motions and ICP along the '
                                            'others, published when that pose verifies at '
                                            'effort.sure_confidence (core/weak_motion.py); '
                                            'off: refused')


@dataclass(frozen=True)
class GPINetConfig:
    """The whole pipeline for one profile."""

    profile: str = _param(PIPELINE_DEFAULT, f"defaults of one of the presets {PROFILES}, or "
                          f"'{AUTO}': scales measured on the first cloud(s), the rest from "
                          'the nearest preset (core/auto.py)', choices=PIPELINE_PROFILES,
                          read_only=True)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    correspondences: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)
    nsm: NSMConfig = field(default_factory=NSMConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    acceptance: AcceptanceConfig = field(default_factory=AcceptanceConfig)
    effort: EffortConfig = field(default_factory=EffortConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)

    def validate(self) -> 'GPINetConfig':
        """Raise ValueError naming the first bad field; return self when all are valid."""
        if self.profile not in PIPELINE_PROFILES:
            raise ValueError(f'profile = {self.profile!r} is invalid: must be one of '
                             f'{PIPELINE_PROFILES}')
        check_fields(self)
        pre, nsm = self.preprocess, self.nsm
        cross = [
            (pre.max_range == 0 or pre.max_range > pre.min_range, 'preprocess.max_range',
             '0 or > preprocess.min_range'),
            (pre.max_points > pre.min_points, 'preprocess.max_points', '> preprocess.min_points'),
            (nsm.k2 <= nsm.k1, 'nsm.k2', '<= nsm.k1'),
        ]
        for ok, name, rule in cross:
            if not ok:
                raise ValueError(f'{name} = {get_field(self, name)!r} is invalid: must be {rule}')
        return self


def _leaves(config: Any, prefix: str = ''):
    """(dotted name, value, field metadata) of every leaf."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            yield from _leaves(value, f'{prefix}{f.name}.')
        else:
            yield f'{prefix}{f.name}', value, f.metadata


def check_fields(config: Any) -> None:
    """ValueError naming the first leaf outside its metadata 'range' or 'choices'."""
    for name, value, meta in _leaves(config):
        lo, hi = meta.get('range') or (None, None)
        if lo is not None and not lo <= value <= hi:
            raise ValueError(f'{name} = {value!r} is invalid: must be in [{lo}, {hi}]')
        if meta.get('choices') and value not in meta['choices']:
            raise ValueError(f'{name} = {value!r} is invalid: must be one of '
                             f'{meta["choices"]}')


def profile_config(profile: str) -> GPINetConfig:
    """The built-in typed config of a profile; config/<profile>.yaml mirrors it. The field
    defaults above are the indoor profile's; scales come from core/profiles.py. `auto`'s
    fields are those placeholders until core/auto.py resolves it on the data."""
    if profile == AUTO:
        return GPINetConfig()
    if profile == 'indoor':
        return GPINetConfig(profile='indoor')
    if profile == 'outdoor':
        return GPINetConfig(
            profile='outdoor',
            # 0.5 m voxels, not the paper's 0.3 m: 11k instead of 20k points per HDL-64 scan
            # make every stage cheaper, and with the same keypoint budget more keypoints have
            # a true partner (as many or more inliers on the KITTI clip; voxel_sweep.py).
            preprocess=PreprocessConfig(voxel_size=OUTDOOR.voxel_size, min_range=2.0,
                                        max_range=80.0),
            # Neighbourhood sizes drive the FPFH cost (Open3D's runs on one core).
            features=FeatureConfig(normal_neighbors=15, fpfh_radius=OUTDOOR.fpfh_radius,
                                   fpfh_max_nn=25,
                                   num_keypoints=1500),
            nsm=NSMConfig(inlier_threshold=OUTDOOR.inlier_threshold, sigma_d=OUTDOOR.sigma_d,
                          max_seeds=100),
            # VGICP looks correspondences up in a voxel map instead of a KD-tree: half the
            # cost of GICP on these scans, within 0.01 deg / 0.5 cm of it on the KITTI clip.
            refine=RefineConfig(icp='vgicp', voxel_resolution=1.0,
                                max_correspondence_distance=OUTDOOR.icp_distance,
                                max_correction_m=2.0),
            # Correct LiDAR poses 10-20 m apart carry 3-17 FPFH inliers: the inlier gates
            # only pre-filter, verification decides. Plane / corridor scores stay under
            # 0.002; synthetic streets with a correct pose score 0.02-0.04 (0.05 rejected them).
            # 2000 verified points per direction, not 5000: the same decisions on all four
            # verification splits, 3 ms less per new LiDAR pair (results/
            # bench_verification_outdoor_2000.txt)
            acceptance=AcceptanceConfig(min_constraint=0.015,
                                        overlap_radius=OUTDOOR.overlap_radius,
                                        max_verify_points=2000),
            # no outdoor pose was sure and wrong on any split: the contest (4 of 113 sure LiDAR
            # pairs at 0.25, results/rival_modes.txt) is insurance, at the gap indoor first used
            effort=EffortConfig(max_seeds=300,
                                distinct_deg=OUTDOOR.max_rotation_deg,
                                distinct_m=OUTDOOR.max_translation_m, rival_gap=0.25),
        )
    raise ValueError(f'unknown profile {profile!r}: choose one of {PIPELINE_PROFILES} or a '
                     'YAML file')


# --- flattening, overrides and YAML ------------------------------------------------------------

def flatten(config: Any, prefix: str = '') -> dict[str, Any]:
    """Dotted names to leaf values: {'preprocess.voxel_size': 0.05, ...}."""
    return {name: value for name, value, _ in _leaves(config, prefix)}


def get_field(config: Any, dotted: str) -> Any:
    for part in dotted.split('.'):
        config = getattr(config, part)
    return config


_EXPONENT_FLOAT = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+')


def _coerce(name: str, value: Any, current: Any) -> Any:
    """Cast value to the type of the field it replaces; ints are accepted for floats, and so
    are exponent strings such as '1e-4', which YAML 1.1 (PyYAML) reads as text."""
    kind = type(current)
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str) and _EXPONENT_FLOAT.fullmatch(value.strip()):
            return float(value)
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif kind is str:
        if isinstance(value, str):
            return value
    raise ValueError(f'{name}: expected {kind.__name__}, got {type(value).__name__} {value!r}')


def dataclass_from_dict(cls: type, data: Mapping[str, Any], section: str) -> Any:
    """A flat dataclass from a mapping, strictly: unknown keys and wrong types raise
    ValueError (ints are accepted for floats); missing keys keep their defaults."""
    if not isinstance(data, Mapping):
        raise ValueError(f'{section} config must be a mapping')
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f'unknown {section} config field(s): {", ".join(unknown)}')
    return cls(**{name: _coerce(f'{section}.{name}', value, fields[name].default)
                  for name, value in data.items()})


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
    base = profile_config(str(flat.get('profile', PIPELINE_DEFAULT)))
    ours = core_names()
    sections = {n.split('.')[0] for n in ours if '.' in n}
    unknown = [n for n in flat if n not in ours and n.split('.')[0] in sections]
    if unknown:
        raise ValueError(f'unknown config field(s): {", ".join(sorted(unknown))}')
    return with_overrides(base, {k: v for k, v in flat.items() if k in ours}).validate()


def load_config(source: str | Path = PIPELINE_DEFAULT,
                overrides: Mapping[str, Any] | None = None) -> GPINetConfig:
    """A profile name or a YAML/params file, then dotted overrides; validated."""
    return config_from_flat(requested_flat(source, overrides))


def requested_flat(source: str | Path = PIPELINE_DEFAULT,
                   overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The dotted fields a user asked for: a profile name or a YAML/params file's keys, then
    the overrides. Under `auto` these are the fields that win over the measured ones."""
    text = str(source)
    if text in PIPELINE_PROFILES:
        flat: dict[str, Any] = {'profile': text}
    elif text.endswith(('.yaml', '.yml')) or Path(text).exists():
        flat = read_params_file(text)
    else:
        raise ValueError(f'unknown profile {text!r}: choose one of {PIPELINE_PROFILES} or a '
                         'YAML file')
    flat.update(overrides or {})
    return flat


def parse_override(text: str) -> tuple[str, Any]:
    """'nsm.k1=40' -> ('nsm.k1', 40), values parsed as YAML scalars."""
    name, sep, value = text.partition('=')
    if not sep or not name:
        raise ValueError(f'override {text!r} must look like section.field=value')
    return name.strip(), yaml.safe_load(value)
