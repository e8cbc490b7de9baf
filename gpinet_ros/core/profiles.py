"""The profiles, one registry: names, metric scales and the paper's success thresholds.

Everything that depends on the kind of data reads it from here: core.config (the pipeline's
defaults per profile), the model config (its metric scales), the pairs files, the evaluation's
success test, the training data and the trainer. A new profile is a new entry here plus its
tuning in core.config.profile_config.
"""

from __future__ import annotations

from dataclasses import dataclass
import math


# Radii that scale with the voxel grid, in voxels: a stage that looks at a neighbourhood of the
# downsampled cloud sees the same number of points whatever the profile's metric scale.
FPFH_RADIUS_VOXELS = 5.0        # FPFH support: a patch wide enough for a stable histogram
OVERLAP_RADIUS_VOXELS = 2.0     # verification partner: a voxel's quantisation on either side


@dataclass(frozen=True)
class Profile:
    name: str
    use: str                    # the data it is tuned for
    voxel_size: float           # m, preprocess grid; radii and distances scale with it
    inlier_threshold: float     # m, residual under which a correspondence is an inlier
    sigma_d: float              # m, length scale of the spatial compatibility
    max_rotation_deg: float     # success: RE strictly below (GPI-Net / PointDSC protocol)
    max_translation_m: float    # success: TE strictly below
    icp_distance_voxels: float  # ICP matching distance: the error ICP is trusted to correct

    def voxels(self, n: float) -> float:
        """n voxels in metres (to the micrometre, so that 3 x 0.05 reads 0.15)."""
        return round(n * self.voxel_size, 6)

    @property
    def fpfh_radius(self) -> float:
        return self.voxels(FPFH_RADIUS_VOXELS)

    @property
    def overlap_radius(self) -> float:
        return self.voxels(OVERLAP_RADIUS_VOXELS)

    @property
    def icp_distance(self) -> float:
        return self.voxels(self.icp_distance_voxels)


_REGISTRY = {p.name: p for p in (
    Profile('indoor', 'RGB-D fragments (3DMatch-like)', voxel_size=0.05,
            inlier_threshold=0.10, sigma_d=0.10, max_rotation_deg=15.0, max_translation_m=0.30,
            icp_distance_voxels=3.0),
    Profile('outdoor', 'spinning LiDAR (KITTI-like)', voxel_size=0.5,
            inlier_threshold=0.60, sigma_d=0.60, max_rotation_deg=5.0, max_translation_m=0.60,
            icp_distance_voxels=2.0),
)}

PROFILES = tuple(_REGISTRY)       # the presets: tuned parameter sets with shipped models
DEFAULT_PROFILE = 'indoor'        # the preset of training and evaluation when none is named
# `auto`: no preset of its own. The pipeline's metric scales come from the data (the cloud
# scale of core/sensor.py, as named multiples) and everything else from the preset nearest to
# that scale (core/auto.py resolve_auto). Resolved on the first cloud(s), the config's profile
# is that preset's name: shipped weights, verification model and success thresholds are the
# presets' own. The default of the pipeline (gpinet-register, gpinet-odometry, the node).
AUTO = 'auto'
PIPELINE_PROFILES = (AUTO,) + PROFILES
PIPELINE_DEFAULT = AUTO


def get_profile(name: str) -> Profile:
    """The registry entry of `name`; ValueError naming the choices otherwise."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f'unknown profile {name!r}: choose one of {PROFILES}') from None


def nearest_preset(scale: float) -> Profile:
    """The preset whose voxel is nearest to `scale` (m) on a log scale: a ratio, not a
    difference, says how far apart two metric scales are. Between indoor (0.05 m) and outdoor
    (0.5 m) the boundary is their geometric mean, 0.158 m."""
    return min(_REGISTRY.values(), key=lambda p: abs(math.log(scale / p.voxel_size)))


def success_thresholds(profile: str, max_rotation_deg: float | None = None,
                       max_translation_m: float | None = None) -> tuple[float, float]:
    """(RE degrees, TE metres) success thresholds of a profile, each overridable."""
    p = get_profile(profile)
    return (p.max_rotation_deg if max_rotation_deg is None else float(max_rotation_deg),
            p.max_translation_m if max_translation_m is None else float(max_translation_m))


def thresholds_text() -> str:
    """'indoor 15 deg / 0.3 m, outdoor 5 deg / 0.6 m', for help texts."""
    return ', '.join(f'{p.name} {p.max_rotation_deg:g} deg / {p.max_translation_m:g} m'
                     for p in _REGISTRY.values())
