"""One profile registry (core/profiles.py): config, model config, pairs, metrics, data and the
trainer all read names, scales and success thresholds from it."""

import dataclasses

import pytest

from gpinet_ros.core import profiles
from gpinet_ros.core.config import GPINetConfig, profile_config
from gpinet_ros.core.model import model_config_for_profile
from gpinet_ros.evaluation import pairs
from gpinet_ros.learning.train import TrainConfig


@pytest.mark.parametrize('name', profiles.PROFILES)
def test_every_user_reads_the_registry(name):
    p = profiles.get_profile(name)
    cfg = profile_config(name)
    assert cfg.profile == name
    assert (cfg.preprocess.voxel_size, cfg.nsm.inlier_threshold, cfg.nsm.sigma_d) == (
        p.voxel_size, p.inlier_threshold, p.sigma_d)
    model = model_config_for_profile(name)
    assert (model.inlier_threshold, model.sigma_d) == (p.inlier_threshold, p.sigma_d)
    assert profiles.success_thresholds(name) == (p.max_rotation_deg, p.max_translation_m)
    TrainConfig(profile=name).validate()


def test_names_and_default_are_one_tuple():
    field = {f.name: f for f in dataclasses.fields(GPINetConfig)}['profile']
    assert field.metadata['choices'] is profiles.PIPELINE_PROFILES
    assert pairs.PROFILES is profiles.PROFILES
    assert GPINetConfig() == profile_config(profiles.PIPELINE_DEFAULT)
    assert profiles.PROFILES == ('indoor', 'outdoor')
    assert profiles.PIPELINE_PROFILES == ('auto', 'indoor', 'outdoor')


def test_unknown_profile_names_the_choices():
    for call in (profiles.get_profile, profiles.success_thresholds, model_config_for_profile,
                 profile_config):
        with pytest.raises(ValueError, match='indoor'):
            call('underwater')
    with pytest.raises(ValueError, match='train.profile'):
        TrainConfig(profile='underwater').validate()
