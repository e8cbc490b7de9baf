"""gpinet-register's human output on every refusal path (no traceback, the reason shown), and
--plot / --save-aligned for an accepted and a refused pair."""

import dataclasses
import json
from pathlib import Path
import subprocess
import sys

import numpy as np

from gpinet_ros.core import cli, decision
from gpinet_ros.core.io import read_points

from shapes import plane

KITTI = Path(__file__).resolve().parents[2] / 'data' / 'kitti_clip' / 'velodyne'
PAIR = [KITTI / '000001.bin', KITTI / '000000.bin', '--profile', 'outdoor']
PNG = b'\x89PNG\r\n\x1a\n'


def _register(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert 'Traceback' not in out + err
    return code, out, err


def _refused(code, out, err, says):
    assert code == 1, err
    assert 'success False' in out and says in out
    assert 'transform T_target_source' in out and 'timings ms' in out     # printed to the end
    assert err.strip().splitlines() == [next(ln for ln in err.splitlines()
                                             if 'registration rejected' in ln)]


def test_prefilter_refusal_prints_and_plots(capsys, tmp_path):
    """Verification never ran (KeyError 'overlap_src' before): the pre-filter's reason."""
    code, out, err = _register(capsys, *PAIR, '--set', 'acceptance.min_inlier_ratio=0.99',
                               '--plot', tmp_path / 'refused.png')
    _refused(code, out, err, 'inlier ratio')
    assert 'not measured: pre-filter: inlier ratio' in out
    assert (tmp_path / 'refused.png').read_bytes()[:8] == PNG


def test_verification_refusal(capsys):
    code, out, err = _register(capsys, *PAIR, '--set', 'acceptance.min_confidence=1.0')
    _refused(code, out, err, '< acceptance.min_confidence 1.0')
    assert 'overlap ' in out.splitlines()[2]              # the measurements line


def test_too_few_correspondences(capsys):
    code, out, err = _register(capsys, *PAIR, '--set', 'acceptance.min_inliers=100000')
    _refused(code, out, err, 'correspondences')
    assert 'confidence  none  (no pose was estimated' in out


def test_degenerate_geometry(capsys, tmp_path):
    cloud = plane(np.random.default_rng(7))
    np.save(tmp_path / 'tgt.npy', cloud)
    np.save(tmp_path / 'src.npy', cloud + np.array([0.3, 0.1, 0.0]))
    code, out, err = _register(capsys, tmp_path / 'src.npy', tmp_path / 'tgt.npy')
    _refused(code, out, err, 'degenerate geometry (constraint')


def test_ambiguous(capsys, monkeypatch):
    """A distinct rival that verifies as well as the chosen pose (a symmetric scene): the
    rival is the chosen pose shifted 2 m, so the real ambiguity rule refuses the pair."""
    def rival_of(cand, rivals, params):
        T = cand.transform.copy()
        T[0, 3] += 2.0
        return dataclasses.replace(cand, transform=T, origin='a shifted copy')

    monkeypatch.setattr(decision, 'rival_of', rival_of)
    code, out, err = _register(capsys, *PAIR, '--set', 'effort.sure_confidence=1.0',
                               '--set', 'effort.doubt_unsure=false')
    _refused(code, out, err, 'ambiguous: a distinct pose (0 deg, 2.00 m away, a shifted copy)')
    assert 'overlap ' in out.splitlines()[2]


def test_unusable_input_is_one_line_error(capsys, tmp_path):
    np.save(tmp_path / 'few.npy', np.random.default_rng(0).normal(size=(50, 3)))
    code, out, err = _register(capsys, tmp_path / 'few.npy', *PAIR[1:])
    assert code == 2 and out == ''
    assert err.strip().count('\n') == 0 and 'preprocess.min_points' in err


def test_accepted_pair_plot_and_aligned_source(capsys, tmp_path):
    code, out, err = _register(capsys, *PAIR, '--json', '--plot', tmp_path / 'pair.png',
                               '--save-aligned', tmp_path / 'aligned.npy')
    assert code == 0, err
    report = json.loads(out)
    assert report['success']
    assert (tmp_path / 'pair.png').read_bytes()[:8] == PNG
    src = read_points(PAIR[0])
    T = np.array(report['transform'])
    np.testing.assert_allclose(np.load(tmp_path / 'aligned.npy'), src @ T[:3, :3].T + T[:3, 3],
                               atol=1e-9)


def test_output_paths_are_checked_before_registering(capsys, tmp_path):
    code, _, err = _register(capsys, *PAIR, '--plot', tmp_path / 'pair.jpg')
    assert code == 2 and '--plot' in err and '.png' in err
    code, _, err = _register(capsys, *PAIR, '--save-aligned', tmp_path / 'nowhere' / 'a.ply')
    assert code == 2 and 'does not exist' in err


def test_register_imports_no_plotting_or_offline_libraries():
    code = ('import sys, gpinet_ros.core.cli\n'
            'print(sorted(m for m in ("matplotlib", "evo", "rosbags", "tqdm", '
            '"gpinet_ros.offline") if m in sys.modules))\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '[]'
