"""Figures (matplotlib, Agg backend): a trajectory's top view for gpinet-odometry and a pair
before / after registration for gpinet-register --plot.

Correspondence lines use the RViz markers' colours (core/correspondences.py): an accepted pair
draws inliers green and outliers red, a refused one every correspondence orange under the
refused pose, as the markers' 'rejected' namespace does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpinet_ros.core.correspondences import (evenly_spaced, INLIER_RGBA, OUTLIER_RGBA,
                                             REJECTED_RGBA)
from gpinet_ros.core.geometry import transform_points

# path of an OdometryStep -> colour of its scans in the trajectory plot
PATH_COLORS = {'origin': 'black', 'track': 'tab:blue', 'global': 'tab:purple',
               'recovered': 'tab:orange'}
SOURCE_COLOR, TARGET_COLOR = 'tab:blue', 'dimgray'
MAX_PLOT_POINTS = 8000          # per cloud and panel: enough to see structure, files stay small
MAX_LINES = {'inliers': 300, 'outliers': 100}   # outliers are long: fewer keep inliers visible
VIEW_PERCENTILES = (1.0, 99.0)  # panels frame the clouds' bulk, not a far stray point or line


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')       # files only: no display needed
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path, dpi: int) -> Path:
    import io

    from PIL import Image       # matplotlib's own dependency

    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=dpi, bbox_inches='tight')
    _pyplot().close(fig)
    # a 256-colour palette: scatter plots compress several times smaller, no visible loss
    Image.open(buf).convert('RGB').quantize(256).save(path, format='png', optimize=True)
    return path


def trajectory_figure(path: str | Path, positions: np.ndarray, paths: list[str],
                      reference: np.ndarray | None = None, title: str = '',
                      dpi: int = 80) -> Path:
    """Top view (x, y) of the scans' poses: a line through the published ones, each scan a
    dot coloured by the path that served it, failed scans a red cross at the pose they left
    unchanged; `reference` (M, 3), when given, dashed grey."""
    plt = _pyplot()
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    fig, ax = plt.subplots(figsize=(6, 5))
    ok = np.array([p != 'failed' for p in paths], bool)
    if reference is not None and len(reference):
        ax.plot(reference[:, 0], reference[:, 1], '--', color='gray', lw=1.2, label='reference')
    ax.plot(positions[ok, 0], positions[ok, 1], '-', color='lightsteelblue', lw=1.5, zorder=1)
    for name, color in PATH_COLORS.items():
        sel = np.array([p == name for p in paths], bool)
        if sel.any():
            ax.scatter(positions[sel, 0], positions[sel, 1], s=22, color=color, zorder=2,
                       label=f'{name} ({int(sel.sum())})')
    if (~ok).any():
        ax.scatter(positions[~ok, 0], positions[~ok, 1], s=70, marker='x', color='red',
                   zorder=3, label=f'failed ({int((~ok).sum())})')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.grid(alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    ax.set_title(title, fontsize=9)
    return _save(fig, path, dpi)


def _thin(points: np.ndarray) -> np.ndarray:
    return points[evenly_spaced(np.arange(len(points)), MAX_PLOT_POINTS)]


def _lines(ax, starts: np.ndarray, ends: np.ndarray, axes: tuple[int, int], rgba,
           dots: bool = False) -> None:
    """Correspondence lines; `dots` also marks their target ends (inlier lines are short)."""
    from matplotlib.collections import LineCollection

    if len(starts):
        segs = np.stack([starts[:, axes], ends[:, axes]], axis=1)
        ax.add_collection(LineCollection(segs, colors=[rgba], linewidths=0.7))
        if dots:
            ax.scatter(ends[:, axes[0]], ends[:, axes[1]], s=6, color=[rgba], zorder=3)


def _frame(ax, clouds: list[np.ndarray], axes: tuple[int, int]) -> None:
    both = np.concatenate(clouds)[:, axes]
    lo, hi = np.percentile(both, VIEW_PERCENTILES, axis=0)
    pad = 0.05 * np.maximum(hi - lo, 1e-3)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])


def pair_figure(path: str | Path, src: np.ndarray, tgt: np.ndarray, transform: np.ndarray,
                correspondences: np.ndarray, inlier_mask: np.ndarray, accepted: bool,
                title: str, dpi: int = 80) -> Path:
    """Source and target, top view (x, y) and side view (x, z), before (source as given) and
    after (source moved by `transform`, T_target_source); the after panels carry the
    correspondences, source ends moved, in the markers' colours."""
    plt = _pyplot()
    T = np.asarray(transform, np.float64)
    src, tgt = _thin(np.asarray(src, np.float64)), _thin(np.asarray(tgt, np.float64))
    corr = np.asarray(correspondences, np.float64).reshape(-1, 6)
    mask = np.asarray(inlier_mask, bool).reshape(-1)
    finite = bool(np.isfinite(T).all())
    moved = transform_points(T, src) if finite else src
    corr_src = transform_points(T, corr[:, :3]) if finite and len(corr) else corr[:, :3]
    fig, axs = plt.subplots(2, 2, figsize=(10, 7))
    views = (('top view (x, y)', (0, 1)), ('side view (x, z)', (0, 2)))
    for row, (stage, cloud) in enumerate((('before', src), ('after', moved))):
        for col, (view, axes) in enumerate(views):
            ax = axs[row, col]
            ax.scatter(tgt[:, axes[0]], tgt[:, axes[1]], s=0.3, color=TARGET_COLOR,
                       alpha=0.5, rasterized=True, label='target')
            ax.scatter(cloud[:, axes[0]], cloud[:, axes[1]], s=0.3, color=SOURCE_COLOR,
                       alpha=0.5, rasterized=True, label='source')
            if row == 1 and len(corr):
                if accepted:
                    out = evenly_spaced(np.flatnonzero(~mask), MAX_LINES['outliers'])
                    inl = evenly_spaced(np.flatnonzero(mask), MAX_LINES['inliers'])
                    _lines(ax, corr_src[out], corr[out, 3:], axes, OUTLIER_RGBA)
                    _lines(ax, corr_src[inl], corr[inl, 3:], axes, INLIER_RGBA, dots=True)
                else:
                    idx = evenly_spaced(np.arange(len(corr)), MAX_LINES['outliers'])
                    _lines(ax, corr_src[idx], corr[idx, 3:], axes, REJECTED_RGBA)
            ax.set_title(f'{stage}: {view}', fontsize=9)
            _frame(ax, [tgt, cloud], axes)
            ax.grid(alpha=0.3)
    axs[0, 0].legend(loc='upper right', fontsize=8, markerscale=15)
    if len(corr):
        shown = ', at most {} / {} drawn'.format(*MAX_LINES.values())
        key = (f'inliers ({int(mask.sum())}, green) / outliers ({int((~mask).sum())}, red)'
               f'{shown}' if accepted else
               f'correspondences under the refused pose ({len(corr)}, orange, at most '
               f'{MAX_LINES["outliers"]} drawn)')
        axs[1, 0].set_xlabel(key, fontsize=8)
    fig.suptitle(title, fontsize=9, wrap=True)
    return _save(fig, path, dpi)
