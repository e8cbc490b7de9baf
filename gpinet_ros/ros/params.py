"""Dotted ROS parameters generated from the config dataclasses, plus validated runtime updates.

``declare_config(node)`` walks ``dataclasses.fields`` of NodeConfig and of the core's
GPINetConfig (defaults of the profile named by the ``profile`` parameter) and declares every
leaf (``mode``, ``sync.slop``, ``nsm.inlier_threshold`` ...) with a descriptor: type, range,
description and read-only flag. Nothing is declared by hand, so a field added to a dataclass is a
parameter at once. ``apply_updates`` turns a parameter change into new configs, or a ValueError
whose text becomes the rejection reason.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from gpinet_ros.core.config import flatten, GPINetConfig, profile_config, PROFILES
from gpinet_ros.core.config import with_overrides
from gpinet_ros.ros.node_config import NodeConfig

# Core parameters that need a new model or device: fixed after start.
CORE_READ_ONLY_SECTIONS = ('estimator',)
CORE_READ_ONLY = ('profile',)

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

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, type=_TYPES[type(self.default)],
                                description=self.description, read_only=self.read_only)
        if self.value_range is not None and isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.value_range[0]), to_value=float(self.value_range[1]))]
        elif self.value_range is not None and type(self.default) is int:
            d.integer_range = [IntegerRange(
                from_value=int(self.value_range[0]), to_value=int(self.value_range[1]), step=1)]
        return d


def specs(config: Any, core: bool, prefix: str = '') -> list[ParamSpec]:
    """ParamSpecs of every leaf of a (nested) config dataclass, in field order."""
    out: list[ParamSpec] = []
    for f in dataclasses.fields(config):
        value, name = getattr(config, f.name), f'{prefix}{f.name}'
        if dataclasses.is_dataclass(value):
            out.extend(specs(value, core, name + '.'))
            continue
        meta = f.metadata or {}
        if core:
            section = name.split('.')[0]
            read_only = section in CORE_READ_ONLY_SECTIONS or name in CORE_READ_ONLY
            value_range = meta.get('range')
            description = meta.get('description', '')
        else:
            read_only, value_range = bool(meta.get('read_only')), meta.get('range')
            description = meta.get('description', '')
        if read_only:
            description += ' [read-only]'
        out.append(ParamSpec(name, value, description, value_range, read_only))
    return out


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


def declare_config(node: Node, node_default: NodeConfig | None = None
                   ) -> tuple[GPINetConfig, NodeConfig]:
    """Declare all node and core parameters on ``node``; return the validated configs.

    Raises ValueError (unknown profile, a rule of validate() broken) or rclpy's
    InvalidParameterValueException / InvalidParameterTypeException (out of range, wrong type).
    """
    node_default = node_default or NodeConfig()
    node_values = _declare(node, specs(node_default, core=False))
    profile = node.declare_parameter('profile', 'indoor', ParameterDescriptor(
        name='profile', type=ParameterType.PARAMETER_STRING, read_only=True,
        description=f'core defaults: one of {PROFILES} [read-only]')).value
    if profile not in PROFILES:
        raise ValueError(f'profile = {profile!r} is invalid: must be one of {PROFILES}')
    core_specs = [s for s in specs(profile_config(profile), core=True) if s.name != 'profile']
    core_values = _declare(node, core_specs)
    unknown = sorted(set(getattr(node, '_parameter_overrides', {}))
                     - set(node_values) - set(core_values) - {'profile', 'use_sim_time'})
    if unknown:
        node.get_logger().warning(f'unknown parameter(s) ignored: {", ".join(unknown)}')
    core = with_overrides(profile_config(profile), core_values).validate()
    node_cfg = with_overrides(node_default, node_values).validate()
    return core, node_cfg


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
