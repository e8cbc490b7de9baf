import json
import subprocess
import sys

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[2] / 'data'


def _run(*args):
    return subprocess.run([sys.executable, '-m', 'gpinet_ros.core.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_cli_json_on_real_pair():
    d = DATA / '3dmatch_redkitchen'
    out = _run(d / 'cloud_bin_4.ply', d / 'cloud_bin_0.ply', '--profile', 'indoor',
               '--method', 'nsm', '--gt', d / 'gt_0_4.log', '--json')
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert set(report) >= {'transform', 'success', 'num_correspondences', 'num_inliers',
                           'timings_ms'}
    assert len(report['transform']) == 4 and all(len(r) == 4 for r in report['transform'])
    assert report['success'] and report['num_inliers'] <= report['num_correspondences']
    assert report['rotation_error_deg'] < 15 and report['translation_error_m'] < 0.3
    assert report['confidence'] >= 0.5 and report['verification']['accepted']
    assert report['verification']['overlap_src'] > 0.3 and 'alternatives' not in report


def test_cli_errors_are_one_clear_line(tmp_path):
    bad = tmp_path / 'broken.pcd'
    bad.write_text('garbage')
    out = _run(bad, bad)
    assert out.returncode == 2 and 'broken.pcd' in out.stderr
    assert out.stderr.strip().count('\n') == 0 and 'Traceback' not in out.stderr
    out = _run(bad, bad, '--profile', 'nowhere')
    assert out.returncode == 2 and 'unknown profile' in out.stderr


def test_cli_top_k_returns_distinct_verified_alternatives():
    d = DATA / 'kitti_clip' / 'velodyne'
    out = _run(d / '000001.bin', d / '000000.bin', '--profile', 'outdoor', '--top-k', '2',
               '--json')
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    alts = report['alternatives']
    assert 1 <= len(alts) <= 2 and alts[0]['transform'] == report['transform']
    assert all(a['verification']['accepted'] and a['confidence'] >= 0.5 for a in alts)
    assert 'first' in report['attempts'] and 0.0 <= report['score_gap'] <= 1.0


def _pose_file(path, T):
    np.savetxt(path, T)
    return path


def _mulran_reference(j, i):
    P = np.loadtxt(DATA / 'mulran_kaist03' / 'slam_poses.txt').reshape(-1, 3, 4)
    H = np.tile(np.eye(4), (len(P), 1, 1))
    H[:, :3] = P
    return np.linalg.inv(H[i]) @ H[j]          # keyframe j into keyframe i (data/README.md)


def _kitti_reference(j, i):
    pairs = json.loads((DATA / 'pairs.json').read_text())
    name = f'kitti_clip/{j}_to_{i}'
    return np.array(next(p['T_src_to_tgt'] for p in pairs if p['name'] == name))


@pytest.mark.parametrize('name, preset', [('kitti', 'outdoor'), ('mulran', 'outdoor'),
                                          ('3dmatch', 'indoor')])
def test_register_without_profile_measures_the_scale(name, preset, tmp_path, capsys):
    from gpinet_ros.core import cli
    from gpinet_ros.core.profiles import success_thresholds

    if name == 'kitti':
        d = DATA / 'kitti_clip' / 'velodyne'
        src, tgt, T = d / '000005.bin', d / '000003.bin', _kitti_reference(5, 3)
    elif name == 'mulran':
        d = DATA / 'mulran_kaist03' / 'scans'
        src, tgt, T = d / '000008.pcd', d / '000004.pcd', _mulran_reference(8, 4)
    else:
        d = DATA / '3dmatch_redkitchen'
        src, tgt, T = d / 'cloud_bin_4.ply', d / 'cloud_bin_0.ply', None
    gt = d / 'gt_0_4.log' if T is None else _pose_file(tmp_path / 'gt.txt', T)
    code = cli.main([str(src), str(tgt), '--gt', str(gt), '--json'])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report['success'], report['message']
    assert report['profile'] == preset and report['scale']['preset'] == preset
    assert report['scale']['fields']['preprocess.voxel_size'] == report['scale']['scale_m']
    max_re, max_te = success_thresholds(preset)
    assert report['rotation_error_deg'] < max_re and report['translation_error_m'] < max_te
