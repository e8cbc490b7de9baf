"""gpinet-eval's split of a success flag: accepted / rejected x correct / wrong, no-overlap
pairs (listed without T_src_to_tgt), precision and recall; the full pipeline as a method."""

import json
from pathlib import Path

import numpy as np

from gpinet_ros.evaluation import evaluate as E
from gpinet_ros.evaluation import pairs as P

DATA = Path(__file__).resolve().parents[2] / 'data'


def test_decision_split_counts_and_rates():
    rows = [dict(accepted=True, success=True), dict(accepted=True, success=True),
            dict(accepted=True, success=False), dict(accepted=False, success=True),
            dict(accepted=False, success=False, no_overlap=True),
            dict(accepted=None, success=True)]                 # a method without a flag
    d = E.decision_split(rows)
    assert (d['accepted_correct'], d['accepted_wrong'], d['rejected_correct'],
            d['rejected_wrong']) == (2, 1, 1, 1)
    assert d['no_overlap_pairs'] == 1 and d['no_overlap_rejected'] == 1
    assert d['precision'] == 2 / 3 and d['recall'] == 2 / 3
    assert E.decision_split([dict(accepted=None, success=True)]) is None


def test_no_overlap_pairs_round_trip_and_make_pairs(tmp_path):
    pairs = P.load_bundled_no_overlap(DATA)
    assert pairs and all(p.T_target_source is None for p in pairs)
    assert {p.profile for p in pairs} == {'indoor', 'outdoor'}
    out = tmp_path / 'no_overlap.json'
    assert E.main(['make-pairs', 'bundled', str(DATA), '--no-overlap', '-o', str(out)]) == 0
    raw = json.loads(out.read_text())
    assert all('T_src_to_tgt' not in item for item in raw)
    back = P.read_pairs(out)
    assert [p.name for p in back] == [p.name for p in pairs]


def test_pipeline_method_flag_on_a_positive_and_a_no_overlap_pair(tmp_path, capsys):
    kitti = DATA / 'kitti_clip' / 'velodyne'
    ref = json.loads((DATA / 'kitti_clip' / 'reference_poses.json').read_text())['pairs']
    items = [{'name': 'kitti/1_to_0', 'src': str(kitti / '000001.bin'),
              'tgt': str(kitti / '000000.bin'), 'T_src_to_tgt': ref['1_to_0'],
              'profile': 'outdoor'},
             {'name': 'kitti_vs_mulran', 'src': str(kitti / '000002.bin'),
              'tgt': str(DATA / 'mulran_kaist03' / 'scans' / '000010.pcd'),
              'profile': 'outdoor'}]
    (tmp_path / 'p.json').write_text(json.dumps(items))
    out = tmp_path / 'r.json'
    rc = E.main(['--pairs', str(tmp_path / 'p.json'), '--methods', 'pipeline,nsm',
                 '--set', 'effort.max_attempts=1', '--json', str(out), '--no-progress'])
    assert rc == 0
    report = json.loads(out.read_text())
    d = report['summary']['pipeline']['decisions']
    assert d['accepted_correct'] == 1 and d['accepted_wrong'] == 0
    assert d['no_overlap_pairs'] == 1 and d['no_overlap_rejected'] == 1
    assert report['summary']['pipeline']['RR'] == 1.0           # over the overlapping pair
    assert 'decisions' not in report['summary']['nsm']          # no flag, no split
    assert 'success flag' in capsys.readouterr().out
    rows = [r for r in report['pairs'] if r['method'] == 'pipeline']
    assert np.isfinite(rows[0]['confidence']) and rows[1]['accepted'] is False
