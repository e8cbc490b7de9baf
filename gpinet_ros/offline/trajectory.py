"""Trajectories on disk (TUM and KITTI, through evo's file interface) and their errors against a
reference, computed by evo (https://github.com/MichaelGrupp/evo), not by hand.

Metrics (trajectory_errors()):
- ATE: evo APE, translation part (m), after the SE(3) Umeyama alignment of the estimate's
  positions onto the reference's (no scale), RMSE over the associated poses. Rotation (deg):
  evo APE rotation angle with the first poses aligned instead (align_origin), because
  positions along a straight path leave the Umeyama rotation about that path free (a straight
  clip showed 16 deg of "error" that no pose had).
- RPE: evo RPE between consecutive associated poses (delta 1 frame), translation part (m) and
  rotation angle (deg), RMSE.
- End drift: evo APE (translation part) at the last pose with both trajectories starting at
  the same pose (align_origin), divided by the reference's path length, in %, as KISS-ICP
  reports it.
Poses are associated by their stamps (evo's sync, within max_diff seconds). A KITTI file has
no stamps: its line n is the source's scan n (all scans, published or not), so it is read with
the source's stamps.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

TUM_FIELDS, KITTI_FIELDS = 8, 12


def trajectory(stamps, poses):
    """An evo PoseTrajectory3D of (4, 4) poses at stamps (s)."""
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(poses_se3=[np.asarray(T, np.float64) for T in poses],
                            timestamps=np.asarray(stamps, np.float64))


def write_trajectory(folder: Path, traj) -> tuple[Path, Path]:
    """poses_tum.txt (stamp x y z qx qy qz qw) and poses_kitti.txt (3x4 row-major) of the
    same poses, one line each."""
    from evo.tools import file_interface

    tum, kitti = folder / 'poses_tum.txt', folder / 'poses_kitti.txt'
    file_interface.write_tum_trajectory_file(str(tum), traj)
    file_interface.write_kitti_poses_file(str(kitti), traj)
    return tum, kitti


def _fields(path: Path) -> int:
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f'{path}: cannot read ({exc})') from None
    first = next((ln.split() for ln in lines if ln.strip() and not ln.startswith('#')), None)
    if first is None:
        raise ValueError(f'{path}: no poses')
    return len(first)


def read_reference(path: str | Path, stamps: np.ndarray,
                   calibration: np.ndarray | None = None):
    """The reference trajectory of a TUM or a KITTI pose file (told apart by the number of
    values per line). A KITTI file gets the source's `stamps` (one line per scan) and, with
    a KITTI calib.txt Tr (velodyne -> cam0), is taken as the dataset's camera-frame poses and
    moved into the LiDAR frame, inv(Tr) P Tr, as KISS-ICP does."""
    from evo.tools import file_interface

    path = Path(path)
    fields = _fields(path)
    try:
        if fields == TUM_FIELDS:
            return file_interface.read_tum_trajectory_file(str(path))
        if fields != KITTI_FIELDS:
            raise ValueError(f'{path}: {fields} values per line; a TUM file has '
                             f'{TUM_FIELDS}, a KITTI file {KITTI_FIELDS}')
        poses = file_interface.read_kitti_poses_file(str(path)).poses_se3
    except file_interface.FileInterfaceException as exc:
        raise ValueError(f'{path}: {exc}') from None
    if len(poses) != len(stamps):
        raise ValueError(f'{path}: {len(poses)} KITTI poses for {len(stamps)} scans (a KITTI '
                         'file has one line per scan of the source)')
    if calibration is not None:
        Tr_inv = np.linalg.inv(calibration)
        poses = [Tr_inv @ P @ calibration for P in poses]
    return trajectory(stamps, poses)


def trajectory_errors(estimate, reference, max_diff: float = 0.01) -> dict:
    """ATE, RPE and end drift (module docstring) of `estimate` against `reference`;
    ValueError when fewer than two poses associate."""
    from evo.core import metrics, sync

    try:
        ref, est = sync.associate_trajectories(reference, estimate, max_diff=max_diff)
    except sync.SyncException as exc:
        raise ValueError(f'--gt: {exc}') from None
    if est.num_poses < 2:
        raise ValueError(f'--gt: only {est.num_poses} pose(s) associate with the reference '
                         f'within {max_diff} s')
    aligned = copy.deepcopy(est)
    aligned.align(ref, correct_scale=False)
    origin = copy.deepcopy(est)
    origin.align_origin(ref)
    rel = metrics.PoseRelation
    rmse = metrics.StatisticsType.rmse

    def ape(traj, relation):
        m = metrics.APE(relation)
        m.process_data((ref, traj))
        return m

    def rpe(relation):
        m = metrics.RPE(relation, delta=1, delta_unit=metrics.Unit.frames, all_pairs=False)
        m.process_data((ref, est))
        return m.get_statistic(rmse)

    end = ape(origin, rel.translation_part).error[-1]
    length = ref.path_length
    return {
        'associated': int(est.num_poses),
        'ate_m': ape(aligned, rel.translation_part).get_statistic(rmse),
        'ate_deg': ape(origin, rel.rotation_angle_deg).get_statistic(rmse),
        'rpe_m': rpe(rel.translation_part),
        'rpe_deg': rpe(rel.rotation_angle_deg),
        'end_error_m': float(end),
        'path_length_m': float(length),
        'end_drift_pct': 100.0 * float(end) / length if length > 0 else float('nan'),
    }


def reference_positions(reference, estimate, max_diff: float = 0.01) -> np.ndarray:
    """(M, 3) positions of the whole reference in the estimate's frame (its first associated
    pose moved onto the estimate's, evo's align_origin), for the trajectory plot."""
    from evo.core import sync

    ref, est = sync.associate_trajectories(reference, estimate, max_diff=max_diff)
    moved = copy.deepcopy(reference)
    moved.transform(ref.align_origin(est))
    return moved.positions_xyz
