"""How well a cloud's geometry pins down a rigid pose (plane, line and corridor detection).

For point-to-plane alignment each point constrains translation along its normal n and rotation
about p x n. The spectra of sum(n n^T) and sum((p x n)(p x n)^T) tell which directions are
constrained: a plane leaves in-plane translation and rotation about its normal free, a corridor
leaves translation along its axis free. The score is the smaller of the two eigenvalue ratios
(smallest / largest), in [0, 1]; near 0 means some motion is unobservable.
"""

from __future__ import annotations

import numpy as np


def constraint_score(points: np.ndarray, normals: np.ndarray) -> float:
    """min over {translation, rotation} of lambda_min / lambda_max; 0 for < 10 points."""
    if len(points) < 10:
        return 0.0
    n = normals / np.maximum(np.sqrt(np.einsum('ij,ij->i', normals, normals)), 1e-12)[:, None]
    p = points - points.mean(axis=0)
    scatter = p.T @ p / len(p)                  # (3, 3); its trace is the squared extent
    extent = np.sqrt(np.trace(scatter))
    if not np.isfinite(extent) or extent < 1e-9:
        return 0.0
    # Collinear points: their normals are arbitrary, so judge the layout itself first.
    spread = np.linalg.eigvalsh(scatter)
    if spread[1] / max(spread[2], 1e-12) < 1e-3:
        return 0.0
    m = np.cross(p, n) / extent
    ratios = []
    for A in (n, m):
        eig = np.linalg.eigvalsh(A.T @ A)
        ratios.append(eig[0] / max(eig[-1], 1e-12))
    return float(max(0.0, min(ratios)))
