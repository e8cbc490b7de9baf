"""Profile `auto` (core/auto.py): scales from the data, the rest from the nearest preset."""

import numpy as np
import pytest

from gpinet_ros.core.auto import resolve_auto, SCALE_FIELDS
from gpinet_ros.core.config import (config_from_flat, flatten, GPINetConfig, load_config,
                                    profile_config)
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.profiles import get_profile, nearest_preset, success_thresholds


def _scan(n=20000, far=40.0, seed=0):
    """A crude panoramic scan: a ground ring and a wall ring around the origin."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(3.0, far, n)
    z = np.where(rng.random(n) < 0.5, -1.7, rng.uniform(-1.7, 3.0, n))
    return np.c_[r * np.cos(az), r * np.sin(az), z]


def test_default_config_is_auto_and_refused_unresolved():
    assert GPINetConfig().profile == 'auto' == load_config().profile
    with pytest.raises(ValueError, match="resolved on the data first"):
        Registrator(GPINetConfig())


def test_preset_is_the_nearest_on_a_log_scale():
    # indoor 0.05 m, outdoor 0.5 m: the boundary is their geometric mean, 0.158 m
    assert nearest_preset(0.044).name == 'indoor' and nearest_preset(0.15).name == 'indoor'
    assert nearest_preset(0.17).name == 'outdoor' and nearest_preset(1.05).name == 'outdoor'


def test_scale_fields_are_multiples_of_the_measured_scale():
    cfg, report = resolve_auto(GPINetConfig(), _scan(), _scan(seed=1))
    s = report.scale
    assert report.preset == cfg.profile == 'outdoor' and 0.16 < s < 5.0
    assert len(report.clouds) == 2 and s == pytest.approx(max(c.scale for c in report.clouds))
    assert cfg.preprocess.voxel_size == pytest.approx(s, abs=1e-6)
    assert cfg.features.fpfh_radius == pytest.approx(5 * s, abs=1e-5)
    assert cfg.nsm.inlier_threshold == pytest.approx(1.55 * s, abs=1e-5) == cfg.nsm.sigma_d
    assert cfg.acceptance.overlap_radius == pytest.approx(2 * s, abs=1e-5)
    out = get_profile('outdoor')
    assert cfg.refine.max_correspondence_distance == pytest.approx(
        out.icp_distance_voxels * s, abs=1e-5)
    # the minimum range too: outdoor's 2 m is 4 of its 0.5 m voxels
    assert cfg.preprocess.min_range == pytest.approx(4 * s, abs=1e-5)
    assert set(report.fields) == set(SCALE_FIELDS) and not report.kept
    # everything that is not a scale is the preset's
    preset = flatten(profile_config('outdoor'))
    assert {k: v for k, v in flatten(cfg).items() if k not in SCALE_FIELDS} == \
        {k: v for k, v in preset.items() if k not in SCALE_FIELDS}
    assert 'preset outdoor' in report.text() and report.summary()['scale_m'] == round(s, 6)


def test_explicit_fields_win_over_auto():
    src = _scan()
    # a set voxel is the scale: nothing measured, the other scale fields follow it
    cfg, report = resolve_auto(config_from_flat({'preprocess.voxel_size': 0.3}), src)
    assert report.clouds == () and cfg.preprocess.voxel_size == 0.3 and cfg.profile == 'outdoor'
    assert cfg.features.fpfh_radius == pytest.approx(1.5)
    # a set scale field and a set non-scale field win; named explicitly, even a value equal
    # to the unresolved config's (outdoor's min_range is 2.0, auto's placeholder 0.0)
    flat = {'profile': 'auto', 'features.fpfh_radius': 1.0, 'preprocess.min_range': 0.0,
            'effort.max_seeds': 123}
    cfg, report = resolve_auto(config_from_flat(flat), src, explicit=set(flat) - {'profile'})
    assert cfg.features.fpfh_radius == 1.0 and cfg.preprocess.min_range == 0.0
    assert cfg.effort.max_seeds == 123 and cfg.preprocess.voxel_size == report.scale
    assert set(report.kept) == {'features.fpfh_radius', 'preprocess.min_range',
                                'effort.max_seeds'}
    assert 'features.fpfh_radius' not in report.fields
    # a preset is left alone
    outdoor = profile_config('outdoor')
    assert resolve_auto(outdoor, src) == (outdoor, None)


def test_params_file_node_keys_are_not_core_fields():
    """config/odometry_auto.yaml's node-only keys (mode, qos.depth) do not stop resolving,
    as gpinet-odometry --profile FILE passes every key it read; a misspelt core field does."""
    from gpinet_ros.core.config import requested_flat
    from gpinet_ros.core.resources import share_path

    flat = requested_flat(share_path('config', 'odometry_auto.yaml'))
    assert 'mode' in flat and 'qos.depth' in flat
    cfg, report = resolve_auto(config_from_flat(flat), _scan(), explicit=set(flat))
    assert cfg.profile == 'outdoor' and not report.kept
    with pytest.raises(ValueError, match='unknown config field.*odometry.local_map'):
        resolve_auto(GPINetConfig(), _scan(), explicit={'odometry.local_map'})


def test_unmeasurable_cloud_is_a_clear_error():
    with pytest.raises(ValueError, match='cannot measure the scale of the target cloud'):
        resolve_auto(GPINetConfig(), _scan(), _scan()[:20])
    with pytest.raises(ValueError, match='the scan cloud: only 0 finite points'):
        resolve_auto(GPINetConfig(), np.zeros((500, 3)))       # all at the sensor


def test_16_beam_pair_is_accepted_with_the_default_config():
    from gpinet_ros.learning.sensor_sets import synthetic_pairs

    pair = next(p for p in synthetic_pairs('spin16', 'test') if '/drive_street/' in p.name)
    cfg, report = resolve_auto(GPINetConfig(), pair.src, pair.tgt)
    assert report.preset == 'outdoor'
    result = Registrator(cfg).register(pair.src, pair.tgt)
    assert result.success, result.message
    re, te = result.errors(pair.T_target_source)
    max_re, max_te = success_thresholds(cfg.profile)
    assert re < max_re and te < max_te
