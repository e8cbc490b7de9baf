"""offline/sources.py: bags decoded without ROS, topic choice, KITTI stamps and calibration."""

from pathlib import Path
import shutil

import numpy as np
import pytest

from gpinet_ros.core.io import read_points
from gpinet_ros.offline.sources import is_rosbag, open_source, read_kitti_calibration

pytest.importorskip('rosbags')

from offline_bags import write_bag  # noqa: E402

CLIP = Path(__file__).resolve().parents[2] / 'data' / 'kitti_clip'
SCANS = sorted((CLIP / 'velodyne').glob('*.bin'))


def test_bag_clouds_decode_like_the_files_and_keep_header_stamps(tmp_path):
    bag = write_bag(tmp_path / 'bag', 'mcap', {'/a': SCANS[:2], '/b': SCANS[2:3]}, 5 * 10**9)
    source = open_source(bag, topic='/a')
    assert source.kind == 'rosbag2' and source.count == 2
    scans = list(source.scans())
    assert [s.stamp for s in scans] == pytest.approx([5.0, 5.1])       # header, not bag time
    for scan, f in zip(scans, SCANS):
        np.testing.assert_array_equal(scan.points, read_points(f))
        assert scan.times is None and scan.error == ''
    with pytest.raises(ValueError, match=r"no PointCloud2 topic '/c' \(topics: /a"):
        open_source(bag, topic='/c')


def test_kitti_sequence_stamps_and_calibration(tmp_path):
    seq = tmp_path / 'seq'
    shutil.copytree(CLIP / 'velodyne', seq / 'velodyne')
    source = open_source(seq, rate=5.0)
    assert source.kind == 'kitti' and source.calibration is None
    assert [s.stamp for s in source.scans()] == pytest.approx(np.arange(6) / 5.0)
    (seq / 'times.txt').write_text('\n'.join(f'{0.1037 * i:.6f}' for i in range(6)))
    Tr = np.arange(12, dtype=float).reshape(3, 4)
    (seq / 'calib.txt').write_text('P0: ' + ' 0' * 12 + '\nTr: ' + ' '.join(map(str, Tr.ravel())))
    source = open_source(seq)
    assert [s.stamp for s in source.scans()] == pytest.approx(0.1037 * np.arange(6))
    np.testing.assert_array_equal(source.calibration[:3], Tr)
    np.testing.assert_array_equal(read_kitti_calibration(seq / 'calib.txt')[3], [0, 0, 0, 1])
    (seq / 'times.txt').write_text('0.0\n0.1\n')
    with pytest.raises(ValueError, match='2 stamps for 6 scans'):
        open_source(seq)


def test_what_counts_as_a_bag(tmp_path):
    (tmp_path / 'scans').mkdir()
    assert not is_rosbag(tmp_path / 'scans') and not is_rosbag(SCANS[0])
    assert is_rosbag(tmp_path / 'x.mcap') and is_rosbag(tmp_path / 'x.db3')
    (tmp_path / 'scans' / 'metadata.yaml').write_text('not a bag')
    assert is_rosbag(tmp_path / 'scans')
    with pytest.raises(ValueError, match='cannot read the rosbag2'):
        open_source(tmp_path / 'scans')
    with pytest.raises(ValueError, match='--rate must be positive'):
        open_source(CLIP, rate=0)
