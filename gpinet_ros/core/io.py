"""Point-cloud readers and writers: .ply, .pcd (Open3D), KITTI .bin (float32 x4), .npy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

SUFFIXES = ('.ply', '.pcd', '.bin', '.npy')


def read_points(path: str | Path) -> np.ndarray:
    """Read a cloud as an (N, 3) float64 array; ValueError with a one-line reason otherwise."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f'{path}: unsupported point-cloud format {suffix!r} '
                         f'(expected one of {", ".join(SUFFIXES)})')
    if not path.is_file():
        raise ValueError(f'{path}: no such file')
    try:
        points = _READERS[suffix](path)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from None
    except Exception as exc:  # noqa: BLE001 - format libraries raise anything on broken files
        raise ValueError(f'{path}: unreadable ({type(exc).__name__}: {exc})') from None
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f'{path}: no points read (broken or empty file)')
    return points


def _read_open3d(path: Path) -> np.ndarray:
    import open3d as o3d  # deferred: `--help` and ROS-only users need not load Open3D

    if path.stat().st_size == 0:
        raise ValueError('empty file')
    pcd = o3d.io.read_point_cloud(str(path), format='auto', print_progress=False)
    return np.asarray(pcd.points, dtype=np.float64)


def _read_kitti_bin(path: Path) -> np.ndarray:
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size == 0 or raw.size % 4:
        raise ValueError(f'KITTI .bin size {raw.size * 4} bytes is not a multiple of 16 (x y z r)')
    return raw.reshape(-1, 4)[:, :3].astype(np.float64)


def _read_npy(path: Path) -> np.ndarray:
    arr = np.load(path, allow_pickle=False)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise ValueError(f'.npy array of shape {arr.shape} is not N x 3 (or N x >=3)')
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f'.npy dtype {arr.dtype} is not numeric')
    return np.ascontiguousarray(arr[:, :3], dtype=np.float64)


_READERS = {'.ply': _read_open3d, '.pcd': _read_open3d, '.bin': _read_kitti_bin,
            '.npy': _read_npy}


def write_points(path: str | Path, points: np.ndarray) -> None:
    """Write (N, 3) points in the format given by the suffix (.bin gets reflectance 0)."""
    path = Path(path)
    points = np.asarray(points, dtype=np.float64)
    suffix = path.suffix.lower()
    if suffix == '.npy':
        np.save(path, points)
    elif suffix == '.bin':
        out = np.zeros((len(points), 4), np.float32)
        out[:, :3] = points
        out.tofile(path)
    elif suffix in ('.ply', '.pcd'):
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        if not o3d.io.write_point_cloud(str(path), pcd):
            raise ValueError(f'{path}: Open3D could not write the file')
    else:
        raise ValueError(f'{path}: unsupported point-cloud format {suffix!r}')
