import pytest

from gpinet_ros.core.config import (flatten, load_config, parse_override, profile_config,
                                    read_params_file, with_overrides)


def test_profiles_carry_the_benchmark_settings():
    # the paper's thresholds; outdoor voxels are 0.5 m, not its 0.3 m (voxel_sweep.py)
    indoor, outdoor = profile_config('indoor'), profile_config('outdoor')
    assert indoor.preprocess.voxel_size == 0.05 and indoor.nsm.inlier_threshold == 0.10
    assert outdoor.preprocess.voxel_size == 0.5 and outdoor.nsm.inlier_threshold == 0.6
    assert outdoor.nsm.sigma_d == 0.6 and outdoor.features.fpfh_radius == 2.5


def test_leaf_types_are_ros_parameter_types():
    for name, value in flatten(profile_config('indoor')).items():
        assert type(value) in (bool, int, float, str), name


def test_overrides_are_typed_and_checked():
    cfg = with_overrides(profile_config('indoor'), {'nsm.inlier_threshold': 1})
    assert cfg.nsm.inlier_threshold == 1.0 and isinstance(cfg.nsm.inlier_threshold, float)
    with pytest.raises(ValueError, match='unknown config field'):
        with_overrides(cfg, {'nsm.nope': 1})
    with pytest.raises(ValueError, match='expected int'):
        with_overrides(cfg, {'nsm.k1': 2.5})
    with pytest.raises(ValueError, match='expected bool'):
        with_overrides(cfg, {'correspondences.mutual': 1})
    # PyYAML reads 1e-4 (no dot) as a string; it is still a float literal
    assert with_overrides(cfg, dict([parse_override('nsm.sigma_d=1e-4')])).nsm.sigma_d == 1e-4
    with pytest.raises(ValueError, match='expected float'):
        with_overrides(cfg, {'nsm.sigma_d': 'e-4'})


def test_validate_names_the_bad_field():
    with pytest.raises(ValueError, match='nsm.k2'):
        load_config('indoor', {'nsm.k2': 100})
    with pytest.raises(ValueError, match='preprocess.voxel_size'):
        load_config('outdoor', {'preprocess.voxel_size': -1.0})
    with pytest.raises(ValueError, match='unknown profile'):
        load_config('underwater')


def test_params_file_form_and_plain_yaml(tmp_path):
    (tmp_path / 'p.yaml').write_text(
        'gpinet_register:\n  ros__parameters:\n    mode: odometry\n    profile: outdoor\n'
        '    nsm:\n      k1: 40\n')
    assert read_params_file(tmp_path / 'p.yaml')['nsm.k1'] == 40
    cfg = load_config(tmp_path / 'p.yaml')                      # node-only `mode` is ignored
    assert cfg.profile == 'outdoor' and cfg.nsm.k1 == 40
    assert cfg.preprocess == profile_config('outdoor').preprocess  # profile defaults beneath
    (tmp_path / 'q.yaml').write_text('profile: indoor\nnsm:\n  kk: 1\n')
    with pytest.raises(ValueError, match='nsm.kk'):
        load_config(tmp_path / 'q.yaml')
    with pytest.raises(ValueError, match='cannot read'):
        load_config(tmp_path / 'missing.yaml')


def test_parse_override():
    assert parse_override('nsm.k1=40') == ('nsm.k1', 40)
    assert parse_override('estimator.method=gpinet') == ('estimator.method', 'gpinet')
    with pytest.raises(ValueError):
        parse_override('nsm.k1')
