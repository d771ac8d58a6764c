"""Settings dataclasses as ROS parameters: declared, read back, validated on set.

Every field made with :func:`lipm_mpc_ros.settings.setting` becomes one ROS
parameter with the field's name and default, and a descriptor built from its
metadata: the description with the unit (and the choices), a
``FloatingPointRange`` / ``IntegerRange`` from ``low``/``high`` (rclpy enforces
it before any callback runs), ``read_only=False``.

:class:`SettingsParameters` binds one dataclass to a node: it declares the
fields, builds the validated settings from the values the node started with
(defaults, ``--params-file``, ``-p``), and checks each later set request in an
on-set-parameters callback, which rejects with the reason of the
:class:`~lipm_mpc_ros.exceptions.SettingsError` and leaves everything as it
was. Accepted changes are committed in the post-set callback (only once every
callback of the node accepted them) and handed to ``on_change``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..settings import ControllerSettings, describe, with_values

S = TypeVar("S")

_PARAMETER_TYPES: dict[type, int] = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}
_INT64 = (-(2**63), 2**63 - 1)


def parameter_descriptor(f: dataclasses.Field) -> ParameterDescriptor:
    """The ROS descriptor of a settings field (description with unit and choices, range)."""
    meta, kind = f.metadata, type(f.default)
    description = meta["description"] + (f" [{meta['unit']}]" if meta.get("unit") else "")
    descriptor = ParameterDescriptor(name=f.name, type=_PARAMETER_TYPES[kind], read_only=False)
    if meta.get("choices"):
        descriptor.additional_constraints = f"one of: {', '.join(meta['choices'])}"
        description += f" ({descriptor.additional_constraints})"
    descriptor.description = description
    low, high = meta.get("low"), meta.get("high")
    if kind is float and (low is not None or high is not None):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if low is None else float(low),
            to_value=math.inf if high is None else float(high), step=0.0)]
    elif kind is int and (low is not None or high is not None):
        descriptor.integer_range = [IntegerRange(
            from_value=_INT64[0] if low is None else int(low),
            to_value=_INT64[1] if high is None else int(high), step=0)]
    return descriptor


def replace_settings(settings: S, values: Mapping[str, Any]) -> S:
    """A validated copy of ``settings`` with ``values``.

    :class:`ControllerSettings` go through the core's
    :func:`~lipm_mpc_ros.settings.with_values` (types, ranges, cross-field
    rules); other settings dataclasses check their own cross-field rules in
    ``__post_init__`` (their types and ranges are enforced by the descriptors).

    Raises:
        SettingsError: naming the setting and why it is rejected.
    """
    if isinstance(settings, ControllerSettings):
        return with_values(settings, values)
    return dataclasses.replace(settings, **values)


def declare_settings(node: Node, defaults: S) -> S:
    """Declare every field of ``defaults`` on ``node`` and return the settings it starts with.

    Raises:
        SettingsError: if the start values break a rule (rclpy raises its own
            parameter exceptions for a wrong type or a value out of range).
    """
    fields = describe(type(defaults))
    for f in fields:
        node.declare_parameter(f.name, getattr(defaults, f.name), parameter_descriptor(f))
    return read_settings(node, defaults)


def read_settings(node: Node, defaults: S) -> S:
    """The settings of ``node``'s current values of the (declared) fields of ``defaults``.

    Raises:
        SettingsError: if the values break a rule.
    """
    return replace_settings(defaults, {f.name: node.get_parameter(f.name).value for f in describe(type(defaults))})


class SettingsParameters(Generic[S]):
    """One settings dataclass declared as parameters of ``node`` and kept up to date.

    Args:
        node: The node that owns the parameters.
        defaults: Settings whose fields are declared, with their values as defaults.
        on_change: Called with the new settings after an accepted change.
        check: Extra validation of the settings of a set request (not of the
            start values); raises ValueError to reject the request.
        read: Read and validate the start values now (SettingsError if they
            break a rule); False: only declare them, :meth:`read` later (a
            managed node reads its parameters when it is configured).

    Attributes:
        value: The current, validated settings (None until read).
    """

    def __init__(self, node: Node, defaults: S, on_change: Callable[[S], None] | None = None,
                 check: Callable[[S], Any] | None = None, read: bool = True) -> None:
        self._node = node
        self._defaults = defaults
        self._names = frozenset(f.name for f in describe(type(defaults)))
        self._on_change = on_change
        self._check = check
        self.value: S | None = None
        if read:
            self.value = declare_settings(node, defaults)
        else:
            for f in describe(type(defaults)):
                node.declare_parameter(f.name, getattr(defaults, f.name), parameter_descriptor(f))
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    @property
    def fields(self) -> list[dataclasses.Field]:
        """The settings fields declared as parameters, with their metadata (description, unit, range, choices)."""
        return describe(type(self._defaults))

    def read(self) -> S:
        """Read and validate the node's current values into :attr:`value` (SettingsError: unchanged)."""
        self.value = read_settings(self._node, self._defaults)
        return self.value

    def _base(self) -> S | Mapping[str, Any]:
        """What a set request changes: the validated settings, or (not read yet) the node's current values."""
        if self.value is not None:
            return self.value
        return {name: self._node.get_parameter(name).value for name in self._names}

    def _candidate(self, changes: Mapping[str, Any]) -> S:
        base = self._base()
        if isinstance(base, Mapping):
            return replace_settings(self._defaults, {**base, **changes})
        return replace_settings(base, changes)

    def _changes(self, parameters: list[Parameter]) -> dict[str, Any]:
        return {p.name: p.value for p in parameters if p.name in self._names}

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        """On-set callback: accept or reject the request, changing nothing."""
        changes = self._changes(parameters)
        if not changes:
            return SetParametersResult(successful=True)
        try:
            candidate = self._candidate(changes)
            if self._check is not None:
                self._check(candidate)
        except ValueError as error:  # SettingsError, PlanError
            return SetParametersResult(successful=False, reason=str(error))
        except Exception as error:  # never let an exception reach the parameter service
            self._node.get_logger().error(f"validating {sorted(changes)} failed: {error!r}")
            return SetParametersResult(successful=False, reason=f"internal error: {error!r}")
        return SetParametersResult(successful=True)

    def _commit(self, parameters: list[Parameter]) -> None:
        """Post-set callback: the request was accepted by every callback of the node."""
        changes = self._changes(parameters)
        if not changes:
            return
        try:
            self.value = self._candidate(changes)
            if self._on_change is not None:
                self._on_change(self.value)
        except Exception as error:  # validated already; keep the service alive regardless
            self._node.get_logger().error(f"applying {sorted(changes)} failed: {error!r}")
