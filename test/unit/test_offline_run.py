"""gpinet-odometry end to end on the bundled KITTI clip: as a KITTI folder and as rosbag2
files in both storages (written here with rosbags), with --gt; its bad-input errors."""

import csv
import json
from pathlib import Path
import re
import shutil

import numpy as np
import pytest

from gpinet_ros.offline import run

pytest.importorskip('evo')
pytest.importorskip('rosbags')

from offline_bags import write_bag  # noqa: E402

CLIP = Path(__file__).resolve().parents[2] / 'data' / 'kitti_clip'
SCANS = sorted((CLIP / 'velodyne').glob('*.bin'))
START_NS = 1_700_000_000 * 10**9        # bag stamps: a real epoch, not 0


def _odometry(capsys, *argv):
    code = run.main([str(a) for a in argv] + ['--no-progress'])
    out, err = capsys.readouterr()
    return code, out, err


def _table(out: str) -> dict:
    """{metric: value} of the printed summary table."""
    rows = {}
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 3 and re.fullmatch(r'-?[0-9.]+', cells[1]):
            rows[cells[0]] = float(cells[1])
    return rows


def _rows(out_dir: Path) -> list[dict]:
    with open(out_dir / 'scans.csv', newline='') as f:
        return list(csv.DictReader(f))


def _evo_metrics(est_file: Path, gt_file: Path, gt_stamps=None) -> dict:
    """The summary's metrics computed with evo directly from the files (see
    offline/trajectory.py for what each one is)."""
    import copy

    from evo.core import metrics, sync
    from evo.core.trajectory import PoseTrajectory3D
    from evo.tools import file_interface

    est = file_interface.read_tum_trajectory_file(str(est_file))
    if gt_stamps is None:
        ref = file_interface.read_tum_trajectory_file(str(gt_file))
    else:
        ref = PoseTrajectory3D(poses_se3=file_interface.read_kitti_poses_file(
            str(gt_file)).poses_se3, timestamps=np.asarray(gt_stamps))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    aligned, origin = copy.deepcopy(est), copy.deepcopy(est)
    aligned.align(ref, correct_scale=False)
    origin.align_origin(ref)
    rel, rmse = metrics.PoseRelation, metrics.StatisticsType.rmse

    def ape(traj, relation):
        m = metrics.APE(relation)
        m.process_data((ref, traj))
        return m

    def rpe(relation):
        m = metrics.RPE(relation, delta=1, delta_unit=metrics.Unit.frames)
        m.process_data((ref, est))
        return m.get_statistic(rmse)

    return {'ATE translation (RMSE, SE(3)-aligned)':
            ape(aligned, rel.translation_part).get_statistic(rmse),
            'ATE rotation (RMSE, first poses aligned)':
            ape(origin, rel.rotation_angle_deg).get_statistic(rmse),
            'RPE translation (RMSE, per scan)': rpe(rel.translation_part),
            'RPE rotation (RMSE, per scan)': rpe(rel.rotation_angle_deg),
            'End drift (last pose error / path length)':
            100 * ape(origin, rel.translation_part).error[-1] / ref.path_length}


def _check_run(out_dir: Path, printed: str, gt: Path, gt_stamps=None) -> np.ndarray:
    rows = _rows(out_dir)
    assert len(rows) == len(SCANS)
    published = [r for r in rows if r['published'] == '1']
    tum = np.loadtxt(out_dir / 'poses_tum.txt', ndmin=2)
    kitti = np.loadtxt(out_dir / 'poses_kitti.txt', ndmin=2)
    assert len(tum) == len(kitti) == len(published) >= len(SCANS) - 1   # one line per published
    np.testing.assert_allclose(tum[:, 0], [float(r['stamp']) for r in published], atol=1e-6)
    np.testing.assert_allclose(kitti[:, [3, 7, 11]], tum[:, 1:4], atol=1e-9)
    assert all(r['path'] in ('origin', 'track', 'global', 'recovered') for r in published)
    assert all(float(r['total_ms']) > 0 for r in rows)      # timings_ms of every scan
    table = _table(printed)
    expected = _evo_metrics(out_dir / 'poses_tum.txt', gt, gt_stamps)
    for name, value in expected.items():
        decimals = 2 if name.startswith('End drift') else 3
        assert table[name] == pytest.approx(value, abs=0.6 * 10**-decimals), name
    # the reference is good to ~0.1 m (data/README.md): the odometry must be that close
    assert table['ATE translation (RMSE, SE(3)-aligned)'] < 0.15
    assert table['RPE rotation (RMSE, per scan)'] < 0.5
    assert (out_dir / 'trajectory.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    return tum


def test_kitti_folder_with_tum_reference_and_map(tmp_path, capsys):
    from gpinet_ros.core.auto import SCALE_FIELDS
    from gpinet_ros.core.config import flatten, load_config
    from gpinet_ros.core.io import read_points

    out = tmp_path / 'results'
    code, printed, err = _odometry(capsys, CLIP, '--gt', CLIP / 'poses_tum.txt', '--out', out,
                                   '--map', tmp_path / 'map.ply')
    assert code == 0, err
    _check_run(out, printed, CLIP / 'poses_tum.txt')
    # the config used: profile auto resolved on the first scan (the outdoor preset, the
    # measured scales), written so that --profile config.yaml repeats the run
    used, outdoor = flatten(load_config(out / 'config.yaml')), flatten(load_config('outdoor'))
    assert used['profile'] == 'outdoor' and 0.3 < used['preprocess.voxel_size'] < 0.7
    assert {k: v for k, v in used.items() if k not in SCALE_FIELDS} == \
        {k: v for k, v in outdoor.items() if k not in SCALE_FIELDS}
    assert 'scale: auto' in printed and 'preset outdoor' in (out / 'config.yaml').read_text()
    cloud = read_points(tmp_path / 'map.ply')
    assert len(cloud) > 1000 and np.ptp(cloud[:, 0]) > 50              # the scans, in one


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_rosbag2_with_kitti_reference(tmp_path, capsys, storage):
    bag = write_bag(tmp_path / 'bag', storage, {'/velodyne_points': SCANS}, START_NS)
    out = tmp_path / 'results'
    code, printed, err = _odometry(capsys, bag, '--gt', CLIP / 'poses_kitti.txt', '--out', out)
    assert code == 0, err
    suffix = {'sqlite3': 'db3', 'mcap': 'mcap'}[storage]
    assert f'({suffix}), topic /velodyne_points' in printed
    stamps = START_NS * 1e-9 + 0.1 * np.arange(len(SCANS))
    tum = _check_run(out, printed, CLIP / 'poses_kitti.txt', stamps)
    np.testing.assert_allclose(tum[:, 0], stamps[-len(tum):], atol=1e-6)   # header stamps


def test_reference_pose_files_chain_the_json():
    pairs = json.loads((CLIP / 'reference_poses.json').read_text())['pairs']
    P = [np.eye(4)]
    for j in range(1, len(SCANS)):
        P.append(P[-1] @ np.array(pairs[f'{j}_to_{j - 1}']))
    kitti = np.loadtxt(CLIP / 'poses_kitti.txt')
    np.testing.assert_allclose(kitti, [T[:3].reshape(-1) for T in P], atol=1e-9)
    tum = np.loadtxt(CLIP / 'poses_tum.txt')
    np.testing.assert_allclose(tum[:, 0], 0.1 * np.arange(len(SCANS)), atol=1e-12)
    np.testing.assert_allclose(tum[:, 1:4], kitti[:, [3, 7, 11]], atol=1e-9)


def test_kitti_reference_with_calibration_is_moved_into_the_lidar_frame(tmp_path):
    """A KITTI sequence's poses are of camera 0: with calib.txt's Tr (velodyne -> cam0) the
    reference becomes inv(Tr) P Tr, the LiDAR's poses."""
    from gpinet_ros.core.geometry import axis_angle_matrix, make_transform
    from gpinet_ros.offline.trajectory import read_reference

    Tr = make_transform(axis_angle_matrix(np.array([1.0, 0.0, 0.0]), np.pi / 2),
                        np.array([0.1, -0.2, 0.3]))
    lidar = [make_transform(axis_angle_matrix(np.array([0, 0, 1.0]), 0.1 * i),
                            np.array([i, 0.5 * i, 0.0])) for i in range(3)]
    cam = tmp_path / 'poses.txt'
    rows = [(Tr @ P @ np.linalg.inv(Tr))[:3].ravel() for P in lidar]
    cam.write_text('\n'.join(' '.join(f'{v:.12f}' for v in row) for row in rows))
    ref = read_reference(cam, np.array([0.0, 0.1, 0.2]), Tr)
    np.testing.assert_allclose(ref.poses_se3, lidar, atol=1e-9)
    np.testing.assert_allclose(ref.timestamps, [0.0, 0.1, 0.2])


def test_unreadable_scan_is_reported_and_the_run_goes_on(tmp_path, capsys):
    scans = tmp_path / 'scans'
    scans.mkdir()
    for f in SCANS[:3]:
        shutil.copy(f, scans / f.name)
    (scans / '000001.bin').write_bytes(b'\x00' * 10)       # not x y z r float32 records
    out = tmp_path / 'results'
    code, printed, err = _odometry(capsys, scans, '--out', out)
    assert code == 0, err
    assert '000001.bin unreadable' in err and 'Traceback' not in err
    rows = _rows(out)
    assert [r['path'] for r in rows][1] == 'unreadable' and len(rows) == 3
    assert 'multiple of 16' in rows[1]['message']
    assert len(np.loadtxt(out / 'poses_tum.txt', ndmin=2)) == 2       # scans 0 and 2
    assert _table(printed)['unreadable'] == 1


def _one_line_error(code, err, says):
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith('gpinet-odometry: error: ') and says in lines[0], lines


def test_two_cloud_topics_without_topic_is_one_line_error(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', 'sqlite3', {'/front': SCANS[:1], '/rear': SCANS[:1]},
                    START_NS)
    code, _, err = _odometry(capsys, bag, '--out', tmp_path / 'results')
    _one_line_error(code, err, '2 PointCloud2 topics (/front, /rear): choose one with --topic')
    assert not (tmp_path / 'results').exists()          # refused before any output


@pytest.mark.parametrize('make, says', [
    (lambda d: d, 'no .ply/.pcd/.bin/.npy files'),                          # empty folder
    (lambda d: d / 'missing', 'no such file or folder'),
    (lambda d: (d / 'velodyne').mkdir() or d, 'no .ply/.pcd/.bin/.npy files'),   # empty KITTI
])
def test_empty_or_missing_data_is_one_line_error(tmp_path, capsys, make, says):
    data = tmp_path / 'data'
    data.mkdir()
    code, _, err = _odometry(capsys, make(data), '--out', tmp_path / 'results')
    _one_line_error(code, err, says)


def test_bad_reference_is_refused_before_the_run(tmp_path, capsys):
    short = tmp_path / 'short_kitti.txt'
    short.write_text('\n'.join((CLIP / 'poses_kitti.txt').read_text().splitlines()[:3]))
    code, _, err = _odometry(capsys, CLIP, '--gt', short, '--out', tmp_path / 'results')
    _one_line_error(code, err, '3 KITTI poses for 6 scans')
    odd = tmp_path / 'odd.txt'
    odd.write_text('1 2 3\n')
    code, _, err = _odometry(capsys, CLIP, '--gt', odd, '--out', tmp_path / 'results')
    _one_line_error(code, err, '3 values per line')


def test_default_output_is_a_new_folder_under_gpinet_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = run.build_parser().parse_args([str(CLIP)])
    first, second = run._out_folder(args), run._out_folder(args)
    assert first.parent == second.parent == tmp_path / 'gpinet_results'
    assert first != second and first.name.endswith('kitti_clip')
