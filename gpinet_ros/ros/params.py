"""Dotted ROS parameters generated from the config dataclasses, plus validated runtime updates.

``declare_config(node)`` walks ``dataclasses.fields`` of NodeConfig and of the core's
GPINetConfig (defaults of the profile named by the ``profile`` parameter; ``auto``'s are
placeholders the node replaces on the first input, node.py) and declares every
leaf (``mode``, ``sync.slop``, ``nsm.inlier_threshold`` ...) with a descriptor: type, range,
description and read-only flag. Nothing is declared by hand, so a field added to a dataclass is a
parameter at once. ``apply_updates`` turns a parameter change into new configs, or a ValueError
whose text becomes the rejection reason.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import re
from typing import Any, Callable, Iterable, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from gpinet_ros.core.config import _coerce as coerce_value
from gpinet_ros.core.config import flatten, GPINetConfig, profile_config
from gpinet_ros.core.config import with_overrides
from gpinet_ros.core.profiles import PIPELINE_PROFILES
from gpinet_ros.ros.node_config import NodeConfig

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One leaf of a config dataclass, as a ROS parameter."""

    name: str
    default: Any
    description: str
    value_range: tuple[float, float] | None
    read_only: bool
    choices: tuple[str, ...] | None = None

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, type=_TYPES[type(self.default)],
                                description=self.description, read_only=self.read_only)
        if self.choices:                            # `ros2 param describe` shows both
            d.additional_constraints = f'one of: {", ".join(self.choices)}'
        if self.value_range is not None and isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.value_range[0]), to_value=float(self.value_range[1]))]
        elif self.value_range is not None and type(self.default) is int:
            d.integer_range = [IntegerRange(
                from_value=int(self.value_range[0]), to_value=int(self.value_range[1]), step=1)]
        return d


def specs(config: Any, prefix: str = '') -> list[ParamSpec]:
    """ParamSpecs of every leaf of a (nested) config dataclass, in field order (the ``_param``
    metadata of core/config.py: description, range, choices, read-only)."""
    out: list[ParamSpec] = []
    for f in dataclasses.fields(config):
        value, name = getattr(config, f.name), f'{prefix}{f.name}'
        if dataclasses.is_dataclass(value):
            out.extend(specs(value, name + '.'))
            continue
        meta = f.metadata
        description, choices = meta['description'], meta.get('choices')
        if choices:
            description += f' (one of: {", ".join(choices)})'
        if meta['read_only']:
            description += ' [read-only]'
        out.append(ParamSpec(name, value, description, meta.get('range'), meta['read_only'],
                             choices))
    return out


def int_to_double(spec_list: Iterable[ParamSpec]) -> Callable[[list], list]:
    """A pre-set callback: an INTEGER given for a double parameter becomes a DOUBLE.

    `ros2 param set /node nsm.inlier_threshold 1` sends an INTEGER; the YAML path already casts
    (``_cast_int_overrides``), so run time accepts it too, and the parameter stays a double.
    """
    doubles = {s.name for s in spec_list if isinstance(s.default, float)}

    def cast(params: list) -> list:
        return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                if p.name in doubles and p.type_ == Parameter.Type.INTEGER else p
                for p in params]
    return cast


def _cast_int_overrides(node: Node, spec_list: Iterable[ParamSpec]) -> list[str]:
    """A YAML `1` given for a double parameter: cast it to 1.0 rather than refuse to start."""
    overrides = getattr(node, '_parameter_overrides', None)   # rclpy keeps file/CLI values here
    cast = []
    if not isinstance(overrides, dict):
        return cast
    for spec in spec_list:
        p = overrides.get(spec.name)
        if (isinstance(spec.default, float) and p is not None
                and p.type_ == Parameter.Type.INTEGER):
            overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE, float(p.value))
            cast.append(spec.name)
    return cast


def _declare(node: Node, spec_list: list[ParamSpec]) -> dict[str, Any]:
    for name in _cast_int_overrides(node, spec_list):
        node.get_logger().warning(f'parameter {name}: integer given for a double, cast to float '
                                  '(write 1.0 in YAML)')
    return {s.name: node.declare_parameter(s.name, s.default, s.descriptor()).value
            for s in spec_list}


def declare_config(node: Node, node_default: NodeConfig | None = None,
                   cli: dict[str, Any] | None = None) -> tuple[GPINetConfig, NodeConfig]:
    """Declare all node and core parameters on ``node``; return the validated configs.

    ``cli``: the ``-p`` values of the command line (``cli_overrides``), type-checked here
    because rcl silently keeps a `/**` params file's value over a ``-p`` of another type.
    Raises ValueError (unknown profile, a rule of validate() broken, a ``-p`` of the wrong
    type) or rclpy's InvalidParameterValueException / InvalidParameterTypeException.
    """
    node_default = node_default or NodeConfig()
    node_specs = specs(node_default)
    node_values = _declare(node, node_specs)
    profile_spec, = (s for s in specs(GPINetConfig()) if s.name == 'profile')
    profile = _declare(node, [profile_spec])['profile']
    if profile not in PIPELINE_PROFILES:
        raise ValueError(f'profile = {profile!r} is invalid: must be one of '
                         f'{PIPELINE_PROFILES}')
    core_specs = [s for s in specs(profile_config(profile)) if s.name != 'profile']
    core_values = _declare(node, core_specs)
    defaults = {s.name: s.default for s in node_specs + core_specs + [profile_spec]}
    for name, value in (cli or {}).items():
        if name in defaults:
            try:
                coerce_value(name, value, defaults[name])
            except ValueError as exc:
                raise ValueError(f'-p {name}:={value}: {exc}') from None
    node.add_pre_set_parameters_callback(int_to_double(node_specs + core_specs))
    unknown = sorted(set(getattr(node, '_parameter_overrides', {}))
                     - set(node_values) - set(core_values) - {'profile', 'use_sim_time'})
    if unknown:
        node.get_logger().warning(f'unknown parameter(s) ignored: {", ".join(unknown)}')
    core = with_overrides(profile_config(profile), core_values).validate()
    node_cfg = with_overrides(node_default, node_values).validate()
    return core, node_cfg


def given_core_params(node: Node) -> set[str]:
    """The core fields given to the node (params file, ``-p``): under profile ``auto`` they
    win over the measured ones (core/auto.py)."""
    names = set(flatten(GPINetConfig())) - {'profile'}
    return names & set(getattr(node, '_parameter_overrides', {}) or {})


def apply_updates(core: GPINetConfig, node_cfg: NodeConfig, params: Iterable[Parameter]
                  ) -> tuple[GPINetConfig, NodeConfig]:
    """New configs after a parameter change; ValueError (the rejection reason) when invalid."""
    core_names, node_names = set(flatten(core)), set(flatten(node_cfg))
    core_changes, node_changes = {}, {}
    for p in params:
        if p.name in core_names:
            core_changes[p.name] = p.value
        elif p.name in node_names:
            node_changes[p.name] = p.value
    new_core = with_overrides(core, core_changes).validate() if core_changes else core
    new_node = with_overrides(node_cfg, node_changes).validate() if node_changes else node_cfg
    return new_core, new_node


def unchanged_read_only(node: Node, params: Iterable[Parameter]) -> list[Parameter]:
    """The read-only parameters among ``params`` that would keep their current value.

    `ros2 param load` of the file the node started with sets every parameter again; rclpy
    refuses any set of a read-only one, so the node lets these through as a successful no-op
    (an INTEGER for a double counts as its float, as ``int_to_double`` casts it).
    """
    out = []
    for p in params:
        if not node.has_parameter(p.name) or not node.describe_parameter(p.name).read_only:
            continue
        current = node.get_parameter(p.name)
        same_type = p.type_ == current.type_ or (
            current.type_ == Parameter.Type.DOUBLE and p.type_ == Parameter.Type.INTEGER)
        if same_type and p.value == current.value:
            out.append(p)
    return out


def missing_params_file(argv: Sequence[str]) -> str | None:
    """The first ``--params-file`` of the command line that is not a readable file."""
    return next((path for path in params_files(argv)
                 if not (Path(path).is_file() and os.access(path, os.R_OK))), None)


def params_files(argv: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths among the ROS arguments of a command line."""
    out, in_ros = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(argv):
            out.append(argv[i + 1])
    return out


def cli_overrides(argv: Sequence[str]) -> dict[str, Any]:
    """``-p name:=value`` of the ROS arguments for every node, values parsed as YAML (as rcl)."""
    out, in_ros = {}, False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg in ('-p', '--param') and i + 1 < len(argv):
            name, sep, text = argv[i + 1].partition(':=')
            if sep and ':' not in name:             # `node:name:=v` targets one node
                try:
                    out[name] = yaml.safe_load(text)
                except yaml.YAMLError:
                    out[name] = text
    return out


def node_key_matches(key: str, fqn: str) -> bool:
    """Whether a params-file node key (``/**``, ``/*/name``, ``ns/name`` ...) selects the node
    with fully qualified name ``fqn``: ``*`` is one name token, ``**`` any number (rcl's rule)."""
    parts = []
    for tok in key.strip('/').split('/'):
        parts.append('(/[^/]+)*' if tok == '**' else '/[^/]+' if tok == '*'
                     else '/' + re.escape(tok))
    return re.fullmatch(''.join(parts), fqn) is not None


def unmatched_params_files(files: Iterable[str], fqn: str) -> list[tuple[str, list[str]]]:
    """(file, its node keys) of each params file none of whose node keys selects ``fqn``:
    rcl silently ignores such a file, so the node would start on its built-in defaults."""
    out = []
    for path in files:
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue                            # rcl init has reported it already
        keys = [str(k) for k, v in data.items() if isinstance(v, dict)
                and 'ros__parameters' in v] if isinstance(data, dict) else []
        if not any(node_key_matches(k, fqn) for k in keys):
            out.append((path, keys))
    return out
