"""The sensor model measured from a cloud (core/sensor.py): viewpoint, angular sampling, field
of view, noise, spacing and the scales that follow, on bundled real scans and synthetic
sensors."""

import dataclasses

import numpy as np
import pytest

from gpinet_ros.core.io import read_points
from gpinet_ros.core.resources import share_path
from gpinet_ros.core.sensor import (FPFH_MULTIPLE, SensorModel, cloud_scale, measure_sensor,
                                    pair_scale, scales_from)
from gpinet_ros.learning.synthetic import MeshBuilder, Scene
from gpinet_ros.learning.synthetic.indoor import camera_pose, indoor_scene, sample_camera
from gpinet_ros.learning.synthetic.sensors import PRESETS, DepthCamera


def _data(*parts):
    return read_points(share_path('data', *parts))


@pytest.fixture(scope='module')
def kitti():
    return _data('kitti_clip', 'velodyne', '000000.bin')


@pytest.fixture(scope='module')
def fragment():
    return _data('3dmatch_redkitchen', 'cloud_bin_0.ply')


def _room() -> Scene:
    """A 6 x 5 x 3 m box room with a table-sized block: depth edges and several ranges."""
    mb = MeshBuilder()
    t = 0.1
    mb.box_min((-t, -t, -t), (6 + t, 5 + t, 0.0))
    mb.box_min((-t, -t, 3.0), (6 + t, 5 + t, 3.0 + t))
    mb.box_min((-t, -t, 0), (0.0, 5, 3))
    mb.box_min((6.0, -t, 0), (6 + t, 5, 3))
    mb.box_min((-t, -t, 0), (6, 0.0, 3))
    mb.box_min((-t, 5.0, 0), (6, 5 + t, 3))
    mb.box_min((3.5, 2.0, 0), (4.3, 3.0, 0.8))
    return Scene(*mb.arrays(), kind='test')


def _camera_pose():
    return camera_pose(np.array([1.0, 2.5, 1.5]), 0.0, np.radians(-20.0))


def test_kitti_scan_is_a_panoramic_scan_with_its_beam_pattern(kitti):
    m = measure_sensor(kitti)
    assert m.has_viewpoint and m.panoramic
    assert 'plausible origin' in m.why
    # HDL-64E at 10 Hz: ~0.17 deg between firings, ~0.4 deg between beams on average
    assert 0.12 < m.azimuth_step_deg < 0.25
    assert 0.25 < m.elevation_step_deg < 0.6
    assert m.elevation_fov_deg[0] < -20 and 0 < m.elevation_fov_deg[1] < 5
    assert 0.005 < m.range_noise < 0.05
    assert m.spacing_growth > 0.7


def test_mulran_and_livox_scans_have_a_viewpoint():
    mulran = measure_sensor(_data('mulran_kaist03', 'scans', '000000.pcd'))
    assert mulran.has_viewpoint and mulran.panoramic
    assert 0.25 < mulran.azimuth_step_deg < 0.45      # OS1-64 in 1024 mode: 0.35 deg
    livox = measure_sensor(_data('livox_g3reg', 'source.pcd'))
    assert livox.has_viewpoint and not livox.panoramic
    width = livox.azimuth_fov_deg[1] - livox.azimuth_fov_deg[0]
    height = livox.elevation_fov_deg[1] - livox.elevation_fov_deg[0]
    assert 80 < width < 130 and 15 < height < 40      # a wide, flat rosette field of view


def test_fused_fragment_has_no_single_viewpoint(fragment):
    m = measure_sensor(fragment)
    assert not m.has_viewpoint
    assert m.why.startswith('no single viewpoint')
    assert abs(m.spacing_growth) < 0.2
    assert 0.004 < m.spacing < 0.008                  # 3DMatch's 6 mm sampling


def test_synthetic_depth_frame():
    scene, pose = _room(), _camera_pose()
    cam = DepthCamera(dropout=0.0)
    frame, _ = cam.scan(scene, pose, np.random.default_rng(0))
    m = measure_sensor(frame)
    assert m.has_viewpoint and not m.panoramic
    pixel = cam.hfov_deg / cam.width                  # angular pitch of the pixel grid
    assert abs(m.azimuth_step_deg - pixel) < 0.25 * pixel
    assert abs(m.elevation_step_deg - pixel) < 0.25 * pixel
    width = m.azimuth_fov_deg[1] - m.azimuth_fov_deg[0]
    assert 0.8 * cam.hfov_deg < width < 1.1 * cam.hfov_deg


def test_synthetic_fused_fragments_mostly_have_no_viewpoint():
    """Fragments of furnished rooms (the generator's first five seeds from 10): the spacing
    rule calls 4 of 5 fused (one, seed 14, keeps a spacing growth of 0.42: the known limit
    of the rule on a few clouds; studies/sensor_models)."""
    fused = 0
    for seed in range(10, 15):
        rng = np.random.default_rng(seed)
        scene, room = indoor_scene(rng)
        points, _ = PRESETS['fused_fragment'].scan(scene, sample_camera(scene, room, rng), rng)
        fused += not measure_sensor(points).has_viewpoint
    assert fused >= 4


def test_fields_and_organised_shape_decide_first(fragment):
    sub = fragment[::10]
    assert measure_sensor(sub, fields={'ring': None}).why.startswith('ring field')
    assert measure_sensor(sub, fields={'t': None}).why.startswith('time field')
    organised = measure_sensor(sub, organised_shape=(10, len(sub) // 10))
    assert organised.has_viewpoint and organised.why.startswith('organised')
    assert not measure_sensor(sub, organised_shape=(1, len(sub))).has_viewpoint


def test_looked_is_the_field_of_view():
    scene, pose = _room(), _camera_pose()
    frame, _ = DepthCamera(dropout=0.0).scan(scene, pose, np.random.default_rng(1))
    m = measure_sensor(frame)
    assert m.looked(frame).mean() > 0.99
    assert not m.looked(-frame).any()                 # behind the camera


def test_deterministic_and_bad_input(kitti):
    a, b = measure_sensor(kitti), measure_sensor(kitti.copy())
    assert a == b and np.array_equal(a.coverage, b.coverage)
    noisy = kitti.copy()
    noisy[::7] = np.nan
    assert measure_sensor(noisy).has_viewpoint
    with pytest.raises(ValueError, match='N x 3'):
        measure_sensor(np.zeros((10, 2)))
    with pytest.raises(ValueError, match='too few'):
        measure_sensor(np.full((500, 3), np.nan))


def test_scales_reproduce_the_presets(kitti, fragment):
    # profile outdoor: 0.5 m voxels on KITTI; indoor: 0.05 m on 3DMatch fragments
    assert 0.35 < cloud_scale(kitti) < 0.7
    assert 0.035 < cloud_scale(fragment) < 0.065
    s = scales_from(0.5)
    assert s.voxel == 0.5 and s.fpfh_radius == pytest.approx(FPFH_MULTIPLE * 0.5)
    assert s.voxel < s.inlier_threshold < s.overlap_radius
    assert pair_scale(kitti, fragment) == cloud_scale(kitti)
    assert cloud_scale(measure_sensor(kitti)) == cloud_scale(kitti)
    for bad in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError):
            scales_from(bad)


def test_summary_is_flat_numbers(kitti):
    out = measure_sensor(kitti).summary()
    names = {f.name for f in dataclasses.fields(SensorModel)} - {'frame', 'coverage'}
    assert names <= set(out) and 0 < out['coverage_share'] < 1
