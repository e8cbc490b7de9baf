import numpy as np
import pytest

from gpinet_ros.core.io import read_points, write_points


@pytest.mark.parametrize('suffix', ['.ply', '.pcd', '.bin', '.npy'])
def test_readers_round_trip(tmp_path, rng, suffix):
    pts = rng.normal(size=(500, 3)).astype(np.float32).astype(np.float64)
    path = tmp_path / f'cloud{suffix}'
    write_points(path, pts)
    back = read_points(path)
    assert back.shape == (500, 3) and back.dtype == np.float64
    np.testing.assert_allclose(back, pts, atol=1e-6)


def test_npy_with_extra_columns_keeps_xyz(tmp_path, rng):
    arr = rng.normal(size=(20, 5))
    np.save(tmp_path / 'c.npy', arr)
    np.testing.assert_allclose(read_points(tmp_path / 'c.npy'), arr[:, :3])


@pytest.mark.parametrize('name, content, needle', [
    ('c.xyz', b'1 2 3\n', 'unsupported'),
    ('c.bin', b'\x00' * 10, 'multiple of 16'),
    ('c.ply', b'ply\nformat garbage\n', 'c.ply'),
    ('c.pcd', b'', 'empty'),
    ('c.npy', b'not a numpy file', 'c.npy'),
])
def test_broken_files_give_one_line_error_naming_the_file(tmp_path, name, content, needle):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError) as err:
        read_points(path)
    msg = str(err.value)
    assert str(path) in msg and needle in msg and '\n' not in msg


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match='no such file'):
        read_points(tmp_path / 'nope.ply')


def test_npy_wrong_shape(tmp_path):
    np.save(tmp_path / 'c.npy', np.zeros((10, 2)))
    with pytest.raises(ValueError, match='not N x 3'):
        read_points(tmp_path / 'c.npy')
