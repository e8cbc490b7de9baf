"""Start register_node as its own process and stop it the way a terminal would (demo, tests).

The node runs in a new session, so SIGINT reaches its whole process group and nothing else;
``stop_node`` returns its exit code (0 after a clean shutdown).
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Mapping, Sequence

_REPO = Path(__file__).resolve().parents[2]


def installed_executable() -> Path | None:
    """install/gpinet_ros/lib/gpinet_ros/register_node of a colcon build, if there is one."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [
            str(_REPO / 'install' / 'gpinet_ros')]:
        exe = Path(prefix) / 'lib' / 'gpinet_ros' / 'register_node'
        if prefix and exe.is_file() and os.access(exe, os.X_OK):
            return exe
    return None


def node_command(params_file: str | Path, overrides: Mapping[str, object] | None = None,
                 executable: str | Path | None = None,
                 remaps: Mapping[str, str] | None = None) -> list[str]:
    """argv for the node: the given executable, else ``python -m gpinet_ros.ros.node``."""
    cmd = [str(executable)] if executable else [sys.executable, '-m', 'gpinet_ros.ros.node']
    cmd += ['--ros-args', '--params-file', str(params_file)]
    for name, value in (overrides or {}).items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        cmd += ['-p', f'{name}:={text}']
    for src, dst in (remaps or {}).items():
        cmd += ['-r', f'{src}:={dst}']
    return cmd


def start_node(cmd: Sequence[str], env: Mapping[str, str] | None = None,
               log_path: str | Path | None = None) -> subprocess.Popen:
    """Popen in its own session; output to ``log_path`` (or inherited), unbuffered.

    ``python -m`` commands get the source tree on PYTHONPATH (works without colcon); an
    installed executable runs with the environment as given.
    """
    full_env = dict(os.environ if env is None else env)
    full_env.setdefault('PYTHONUNBUFFERED', '1')
    if cmd[0] == sys.executable:
        full_env['PYTHONPATH'] = os.pathsep.join(
            p for p in (str(_REPO), full_env.get('PYTHONPATH', '')) if p)
    out = open(log_path, 'w') if log_path else None   # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(list(cmd), env=full_env, cwd=str(_REPO), stdout=out,
                            stderr=subprocess.STDOUT if out else None, start_new_session=True)
    proc.log_file = out
    return proc


def stop_node(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    """SIGINT to the node's process group, wait; SIGKILL after ``timeout`` (returns -9)."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if getattr(proc, 'log_file', None):
        proc.log_file.close()
    return proc.returncode
