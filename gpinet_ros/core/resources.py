"""Locate files installed under share/gpinet_ros (weights, config, data) in every layout:
the source tree, a colcon install prefix, a pip install, or any prefix on AMENT_PREFIX_PATH."""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = 'gpinet_ros'


def _candidates() -> list[Path]:
    here = Path(__file__).resolve()
    roots = [here.parents[2]]                      # source tree: <repo>/gpinet_ros/core
    unresolved = Path(__file__).absolute()
    if len(unresolved.parents) > 5:                # <prefix>/lib/pythonX/site-packages/...
        roots.append(unresolved.parents[5] / 'share' / PACKAGE)
    roots.append(Path(sys.prefix) / 'share' / PACKAGE)
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            roots.append(Path(prefix) / 'share' / PACKAGE)
    return list(dict.fromkeys(roots))          # the venv prefix may come twice


def share_path(*parts: str) -> Path:
    """First existing <root>/<parts...>; ValueError listing where it looked otherwise."""
    tried = []
    for root in _candidates():
        path = root.joinpath(*parts)
        if path.exists():
            return path
        tried.append(str(path))
    raise ValueError(f'{"/".join(parts)} not found (looked in: {", ".join(tried)})')
