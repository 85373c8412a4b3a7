"""ROS parameters of the two nodes, declared from one table each, with units and ranges.

The cores re-check every value (BusConfig, BridgeSettings, FaultInjection);
here a parameter only gets its default, its description and its range.
"""
from __future__ import annotations

import dataclasses
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter

from .core.canbus import SUPPORTED_INTERFACES, BusConfig


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any            # a value; None (unset) for the dynamically typed ones
    description: str        # with the unit
    read_only: bool = False
    minimum: float | None = None
    maximum: float | None = None
    # Integer arrays: an empty list from the command line or YAML arrives with
    # another type (bool or string array), so their type is left free.
    dynamic_typing: bool = False

    def descriptor(self) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(description=self.description, read_only=self.read_only,
                                         dynamic_typing=self.dynamic_typing)
        if self.minimum is not None:
            if isinstance(self.default, bool) or not isinstance(self.default, (int, float)):
                raise TypeError(f'{self.name}: a range needs a numeric default')
            if isinstance(self.default, int):
                descriptor.integer_range = [IntegerRange(from_value=int(self.minimum),
                                                         to_value=int(self.maximum), step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(self.minimum), to_value=float(self.maximum))]
        return descriptor


def bus_specs(description, interface: str, channel: str) -> list[ParameterSpec]:
    """``interface``, ``channel``, ``bitrate``: the same three for bridge and emulator."""
    return [
        ParameterSpec('interface', interface,
                      f'python-can interface: {" or ".join(SUPPORTED_INTERFACES)}', read_only=True),
        ParameterSpec('channel', channel, 'can0 / vcan0 for socketcan, any name for virtual',
                      read_only=True),
        ParameterSpec('bitrate', description.can.bitrate,
                      'bit/s; socketcan takes it from `ip link`, the bus-load figures use it',
                      read_only=True, minimum=10_000, maximum=1_000_000),
    ]


def declare(node, specs) -> None:
    for spec in specs:
        node.declare_parameter(spec.name, spec.default, spec.descriptor())


def current_values(node, specs, changes=()) -> dict:
    """Parameter values by name (None for unset), with pending ``changes`` applied."""
    # get_parameter_or, because get_parameter raises for a declared but unset parameter.
    values = {spec.name: node.get_parameter_or(spec.name, Parameter(spec.name)).value
              for spec in specs}
    values.update({p.name: p.value for p in changes if p.name in values})
    return values


def bus_config(values: dict) -> BusConfig:
    return BusConfig(values['interface'], values['channel'], int(values['bitrate']))


def declare_with_bus(node, description, channel: str, specs) -> tuple[list, dict, BusConfig]:
    """Declare ``interface`` (socketcan), ``channel``, ``bitrate`` and ``specs``.

    Returns (all specs, their values, the bus configuration).
    """
    specs = bus_specs(description, 'socketcan', channel) + list(specs)
    declare(node, specs)
    values = current_values(node, specs)
    return specs, values, bus_config(values)


def on_change(node, specs, check, apply) -> None:
    """Validate changes with ``check(values)`` (ValueError/TypeError refuses, with the
    reason), then ``apply(values, changes)`` once they are set."""
    def validate(changes) -> SetParametersResult:
        try:
            check(current_values(node, specs, changes))
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(
        lambda changes: apply(current_values(node, specs), changes))


def node_ids(name: str, value) -> frozenset:
    """A dynamically typed node-id list parameter as a set of ints (None/[] = none).

    rclpy gives a list, or an array.array for an integer array.
    """
    if value is None:
        return frozenset()
    if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__') or \
            any(isinstance(n, bool) or not isinstance(n, int) for n in value):
        raise ValueError(f'{name} must be a list of CAN node ids, got {value!r}')
    return frozenset(value)
