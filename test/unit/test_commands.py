"""Every command line shares one convention (core/cli_common.py): `--set`, and bad input,
arguments or config reported in one line `PROG: error: ...` with exit code 2."""

import pytest

from gpinet_ros.core import cli
from gpinet_ros.core.cli_common import parse_sets
from gpinet_ros.evaluation import evaluate
from gpinet_ros.learning import data, train
from gpinet_ros.offline import run


@pytest.mark.parametrize('main, argv, prog, says', [
    (cli.main, ['a.ply', 'b.ply', '--set', 'nsm.k1'], 'gpinet-register', 'section.field=value'),
    (cli.main, ['a.ply', 'b.ply', '--set', 'nsm.nope=1'], 'gpinet-register', 'nsm.nope'),
    (evaluate.main, ['--set', 'nsm.k1=forty', '--no-progress'], 'gpinet-eval', 'nsm.k1'),
    (evaluate.main, ['make-pairs', '3dmatch', '/nonexistent', '/nonexistent/gt.log'],
     'gpinet-eval make-pairs', 'gt.log'),
    (train.main, ['--set', 'train.lr', '--out', '/nonexistent/run'], 'gpinet-train',
     'section.field=value'),
    (train.main, ['--set', 'train.epochs=0', '--out', '/nonexistent/run'], 'gpinet-train',
     'train.epochs'),
    (data.main, ['--out', '/nonexistent/cache'], 'gpinet-make-data', '--num-pairs'),
    (run.main, ['scans/', '--set', 'nsm.k1'], 'gpinet-odometry', 'section.field=value'),
    (run.main, ['/nonexistent/bag'], 'gpinet-odometry', 'no such file or folder'),
])
def test_bad_input_is_one_line_and_exit_2(main, argv, prog, says, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'{prog}: error: ') and says in err[0], err


def test_set_values_parse_as_yaml_scalars():
    assert parse_sets(['nsm.k1=40', 'estimator.method=gpinet', 'odometry.constant_velocity=false',
                       'nsm.sigma_d=0.5']) == {'nsm.k1': 40, 'estimator.method': 'gpinet',
                                               'odometry.constant_velocity': False,
                                               'nsm.sigma_d': 0.5}


def test_make_pairs_is_a_subcommand_in_the_help(capsys):
    with pytest.raises(SystemExit):
        evaluate.main(['--help'])
    assert 'make-pairs' in capsys.readouterr().out.split('options:')[0]
    with pytest.raises(SystemExit):
        evaluate.main(['make-pairs', '--help'])
    out = capsys.readouterr().out
    assert all(d in out for d in ('3dmatch', 'kitti', 'bundled'))
