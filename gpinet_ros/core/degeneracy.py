"""How well a cloud's geometry pins down a rigid pose (plane, line and corridor detection).

For point-to-plane alignment each point constrains translation along its normal n and rotation
about p x n. The spectra of sum(n n^T) and sum((p x n)(p x n)^T) tell which directions are
constrained: a plane leaves in-plane translation and rotation about its normal free, a corridor
leaves translation along its axis free. The score is the smaller of the two eigenvalue ratios
(smallest / largest), in [0, 1]; near 0 means some motion is unobservable.

A fragment that shows only a floor and one wall (a dihedral) is degenerate too: translation
along their common edge is free. No point's normal faces that direction, so the smallest
eigenvalue is normal noise; sliding the source along the edge keeps the verification's
confidence high, and ICP started off along it does not come back. Such a pose is right only by
chance, so the veto is right (synthetic room/202 of the test split is one: constraint 0.006).

The score is a cheap gate, not the decision: normal noise puts a floor under the smallest
eigenvalue, so a cloud that a few dozen facing points do pin down (a box face across the
edge, a door frame) scores as low as a bare dihedral. A pose under acceptance.min_constraint
is therefore put through slide_test: ICP restarted off along the weak motions must come back
(acceptance.max_slide). Pinned-down geometry brings ICP back to where it started, up to the
noise of the fit; an unobservable motion leaves ICP where it was put, so the share of the offset
left separates the two (the calibration numbers: benchmarks/calib_decisions.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import GPINetConfig, RefineConfig
from .refine import worker_threads

# The slide test starts ICP this share of refine.max_correspondence_distance off: far enough
# that a pose the geometry does not pin down stays visibly off, near enough that ICP still
# finds its partners when the geometry does pin it down.
SLIDE_SHIFT = 2.0 / 3.0


@dataclass(frozen=True)
class SlideParams:
    """What slide_test reads, from the config (slide_params)."""

    min_constraint: float       # acceptance.min_constraint: which motions are weak
    refine: RefineConfig        # the ICP that is restarted
    num_threads: int            # small_gicp threads (refine.num_threads, 0 resolved)

    @property
    def shift(self) -> float:
        return SLIDE_SHIFT * self.refine.max_correspondence_distance


def slide_params(config: GPINetConfig) -> SlideParams:
    return SlideParams(config.acceptance.min_constraint, config.refine,
                       worker_threads(config.refine.num_threads))


def constraint_score(points: np.ndarray, normals: np.ndarray) -> float:
    """min over {translation, rotation} of lambda_min / lambda_max; 0 for < 10 points."""
    if len(points) < 10:
        return 0.0
    n, p = _unit(normals), _centred(points)
    scatter = p.T @ p / len(p)                  # (3, 3); its trace is the squared extent
    extent = np.sqrt(np.trace(scatter))
    if not np.isfinite(extent) or extent < 1e-9:
        return 0.0
    m = _cross(p, n) / extent
    # one batched call: three 3x3 LAPACK calls cost a third of this function
    spread, *blocks = np.linalg.eigvalsh(np.stack([scatter, n.T @ n, m.T @ m]))
    # Collinear points: their normals are arbitrary, so judge the layout itself first.
    if spread[1] / max(spread[2], 1e-12) < 1e-3:
        return 0.0
    return float(max(0.0, min(eig[0] / max(eig[-1], 1e-12) for eig in blocks)))


def weak_motions(points: np.ndarray, normals: np.ndarray) -> list[tuple[str, float, np.ndarray]]:
    """The weakest motion of each block of constraint_score: [(kind, ratio, motion)], kind
    'translation' (motion: unit direction) or 'rotation' (motion: unit axis through the
    cloud's centroid), ratio that block's lambda_min / lambda_max. Empty for < 10 points."""
    if len(points) < 10:
        return []
    n, p = _unit(normals), _centred(points)
    extent = max(float(np.sqrt(np.einsum('ij,ij->', p, p) / len(p))), 1e-9)
    out = []
    for kind, A in (('translation', n), ('rotation', _cross(p, n) / extent)):
        eig, vec = np.linalg.eigh(A.T @ A)
        out.append((kind, float(max(0.0, eig[0] / max(eig[-1], 1e-12))), vec[:, 0]))
    return out


def _centred(points: np.ndarray) -> np.ndarray:
    """Points about their centroid; the mean as a BLAS product (numpy's axis-0 mean of an
    (N, 3) array is several times slower)."""
    return points - (np.ones(len(points)) @ points) / len(points)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b, column by column (np.cross is 1.5x slower on (N, 3) arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _unit(normals: np.ndarray) -> np.ndarray:
    return normals / np.maximum(np.sqrt(np.einsum('ij,ij->i', normals, normals)),
                                1e-12)[:, None]


def slide_test(src, tgt, T: np.ndarray, params: SlideParams,
               stop_at: float = np.inf) -> tuple[float, str]:
    """Whether the geometry pins the pose T (T_target_source) down along the motions that
    constraint_score calls weak; src / tgt: CloudFeatures.

    For every block (translation, rotation) of either cloud whose ratio is under
    acceptance.min_constraint, ICP (refine.*) is started from the pose moved both ways along
    the block's weakest motion (weak_motions) by SLIDE_SHIFT (2/3) of
    refine.max_correspondence_distance (a rotation about the cloud's centroid by the angle that
    moves its points that far on average). Returns the worst share of the start offset still
    left after ICP (RMS displacement of the source points from ICP restarted at T itself, over
    their displacement at the start) and which motion it was: about 0 when ICP comes back (the
    geometry constrains the motion), about 1 when it stays where it was started (a plane, a
    corridor, a floor and one wall), more when it drifts off. (0, '') when no block is weak. A
    motion within about 25 deg of one already tried (both clouds weak the same way) is not
    tried again; the test stops at the first run that leaves stop_at or more.

    A source sampled exactly like the target (most of its points coincide with target points
    under T: a shifted copy, as in tests) locks GICP onto the shared sampling pattern along a
    free direction, so it proves nothing: (1.0, 'copy') then, the constraint score decides."""
    from .geometry import axis_angle_matrix, make_transform, transform_points
    from .refine import icp_refine

    ref = params.refine
    weak = [(side, kind, v) for side, cloud in (('source', src), ('target', tgt))
            for kind, ratio, v in weak_motions(cloud.points, cloud.normals)
            if ratio < params.min_constraint]
    if not weak:
        return 0.0, ''
    points = src.points

    def icp(T0):
        return icp_refine(src.icp, tgt.icp, T0, ref)[0]

    shift = params.shift
    home = icp(np.asarray(T, np.float64))
    moved = transform_points(home, points)              # the source in the target frame
    _, sq = tgt.icp.tree.batch_knn_search(np.ascontiguousarray(moved), 1,
                                          num_threads=params.num_threads)
    if np.mean(sq[:, 0] < (1e-4 * shift) ** 2) > 0.5:
        return 1.0, 'copy'
    worst, which, tried = 0.0, '', []
    for side, kind, v in weak:
        pts = moved if side == 'source' else tgt.points
        v = (home[:3, :3] @ v) if side == 'source' else v   # in the target frame
        if any(k == kind and abs(float(u @ v)) > 0.9 for k, u in tried):
            continue                    # both clouds weak the same way: one test does
        tried.append((kind, v))
        for sign in (1.0, -1.0):
            if kind == 'translation':
                M = make_transform(np.eye(3), sign * shift * v)
            else:
                centre = pts.mean(axis=0)
                r = pts - centre
                perp = r - np.outer(r @ v, v)
                arm = float(np.sqrt(np.einsum('ij,ij->', perp, perp) / len(perp)))
                Rm = axis_angle_matrix(v, sign * shift / max(arm, 1e-9))
                M = make_transform(Rm, centre - Rm @ centre)
            start = _rms(moved @ M[:3, :3].T + M[:3, 3] - moved)
            left = _rms(transform_points(icp(M @ home), points) - moved) / max(start, 1e-12)
            if left > worst:
                worst, which = left, f'{side} {kind}'
            if worst >= stop_at:
                return worst, which
    return worst, which


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.einsum('ij,ij->', d, d) / max(1, len(d))))
