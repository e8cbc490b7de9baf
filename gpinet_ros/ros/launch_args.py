"""The arguments of launch/register.launch.py and how they resolve, in plain Python (no launch).

The launch file declares exactly ``ARGUMENTS`` (so `ros2 launch gpinet_ros register.launch.py
--show-args` lists each with a description and a plain default) and resolves them with
``resolve``: an unknown ``config`` or a missing params file stops the launch with one line
instead of starting the node on other defaults. launch_ros is not on PyPI; this module runs the
same resolution without it:

    python -m gpinet_ros.ros.launch_args --show-args
    python -m gpinet_ros.ros.launch_args config:=odometry rviz:=true
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import sys
from typing import Mapping

from gpinet_ros.ros.config_files import FILES
from gpinet_ros.ros.node_config import NODE_NAME, TOPIC_TYPES

CONFIGS = tuple(FILES)                      # the shipped config/<name>.yaml
RVIZ_CONFIG = 'gpinet.rviz'                 # config/gpinet.rviz
FASTDDS_PROFILE = 'fastdds_large_messages.xml'
PROFILE_VAR = 'FASTRTPS_DEFAULT_PROFILES_FILE'
LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')
TOPICS = tuple(TOPIC_TYPES)                 # remappable, each a launch argument of its name


@dataclass(frozen=True)
class Argument:
    name: str
    default: str
    description: str


ARGUMENTS = (
    Argument('config', 'auto', f'shipped parameters: {" | ".join(CONFIGS)} '
             '(config/<name>.yaml); ignored when params_file is given'),
    Argument('params_file', '', "your own ROS params file instead of `config` "
             "('' = config/<config>.yaml)"),
    Argument('namespace', '', "namespace of the node and of RViz, e.g. car1 ('' = none); "
             'relative topics follow it'),
    Argument('node_name', NODE_NAME, 'name of the node (its logs, /diagnostics status and '
             'parameter services use it)'),
    Argument('log_level', 'info', f'log level of the node: {" | ".join(LOG_LEVELS)}'),
    Argument('fastdds_profile', 'auto', "Fast DDS profiles file for the processes started "
             f"here: 'auto' = ${PROFILE_VAR} if set, else the shipped config/{FASTDDS_PROFILE}"
             "; '' = Fast DDS defaults; or a path"),
    Argument('rviz', 'false', f'true: also start rviz2 with config/{RVIZ_CONFIG}'),
    Argument('fixed_frame', '', "RViz's fixed frame ('' = the config's, odom; pair mode: "
             "the target clouds' frame)"),
) + tuple(Argument(t, t, f'remap of the node topic {t} ({TOPIC_TYPES[t][0]}, '
                   f'{TOPIC_TYPES[t][1]} mode)') for t in TOPICS)
NAMES = tuple(a.name for a in ARGUMENTS)


@dataclass(frozen=True)
class Resolved:
    """What the launch file starts, from the argument values."""

    params_file: str
    fastdds_profile: str                    # the value for $FASTRTPS_DEFAULT_PROFILES_FILE
    log_level: str
    rviz: bool
    rviz_arguments: tuple[str, ...]         # rviz2's command line


def resolve(values: Mapping[str, str], config_dir: str | Path,
            env: Mapping[str, str] | None = None) -> Resolved:
    """Resolve launch argument values; ValueError (one line) for a value that cannot work."""
    env = os.environ if env is None else env
    config_dir = Path(config_dir)
    v = {a.name: a.default for a in ARGUMENTS}
    v.update(values)
    if v['params_file']:
        params = Path(v['params_file']).expanduser()
        if not params.is_file():
            raise ValueError(f'params_file:={v["params_file"]}: no such file')
    elif v['config'] not in CONFIGS:
        raise ValueError(f'config:={v["config"]} is unknown: must be one of '
                         f'{", ".join(CONFIGS)} (or give params_file:=/path/to/file.yaml)')
    else:
        params = config_dir / f'{v["config"]}.yaml'
        if not params.is_file():
            raise ValueError(f'config:={v["config"]}: {params} is missing (reinstall gpinet_ros)')
    if v['log_level'].lower() not in LOG_LEVELS:
        raise ValueError(f'log_level:={v["log_level"]} is unknown: must be one of '
                         f'{", ".join(LOG_LEVELS)}')
    profile = v['fastdds_profile']
    if profile == 'auto':
        profile = env.get(PROFILE_VAR) or str(config_dir / FASTDDS_PROFILE)
    elif profile and not Path(profile).expanduser().is_file():
        raise ValueError(f'fastdds_profile:={profile}: no such file')
    rviz = v['rviz'].lower()
    if rviz not in ('true', 'false'):
        raise ValueError(f'rviz:={v["rviz"]} is invalid: must be true or false')
    rviz_args = ('-d', str(config_dir / RVIZ_CONFIG))
    if v['fixed_frame']:
        rviz_args += ('-f', v['fixed_frame'])
    return Resolved(str(params), profile, v['log_level'].lower(), rviz == 'true', rviz_args)


def show_args() -> str:
    """The argument list as `ros2 launch --show-args` prints it."""
    lines = ['Arguments (pass arguments as \'<name>:=<value>\'):', '']
    for a in ARGUMENTS:
        lines += [f"    '{a.name}':", f'        {a.description}',
                  f"        (default: '{a.default}')", '']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the arguments, or what ``name:=value`` arguments resolve to (1: they cannot)."""
    from gpinet_ros.core.resources import share_path

    argv = sys.argv[1:] if argv is None else argv
    if '--show-args' in argv or '-s' in argv:
        print(show_args())
        return 0
    values = dict(a.split(':=', 1) for a in argv if ':=' in a)
    unknown = sorted(set(values) - set(NAMES))
    try:
        if unknown:
            raise ValueError(f'unknown launch argument(s): {", ".join(unknown)}')
        resolved = resolve(values, share_path('config', f'{CONFIGS[0]}.yaml').parent)
    except ValueError as exc:
        print(f'register.launch.py: {exc}', file=sys.stderr)
        return 1
    for key, value in vars(resolved).items():
        print(f'{key}: {value}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
