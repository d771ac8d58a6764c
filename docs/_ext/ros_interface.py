"""The nodes' interface, read from the nodes themselves: a Sphinx extension and its data.

The parameter, topic and service reference of the manual is not written by hand: at every build this
extension imports every module of :mod:`lipm_mpc_ros.ros`, finds the node classes (subclasses of
``rclpy.node.Node`` with a ``NAME``), instantiates each one in-process (discovery off, nothing spun) and
reads back what it declared:

* parameters: every parameter the node declared (``Node._parameters``), its descriptor as
  ``ros2 param describe`` gives it (type, range, choices, read-only), its default (the value the node
  starts with, no parameter file) and, for the parameters declared from a settings dataclass through
  :class:`lipm_mpc_ros.ros.parameters.SettingsParameters`, the field's description and unit
  (:func:`lipm_mpc_ros.settings.setting`);
* topics and services: the node's publishers, subscriptions and services once constructed (the lifecycle
  node configures itself at start: ``autostart``). Topics a node creates only under some setting are
  found by instantiating it again with each boolean parameter flipped, and listed with that condition.

So a parameter or topic added to a node appears in the manual by itself, and ``test/test_docs.py`` checks
that the built pages hold every one with its unit, range and default. Directives (MyST: a fenced block
```` ```{ros-parameters} ````):

* ``ros-parameters``: one table per node (name, type, default, unit, range, description);
* ``ros-topics``: one table of every node's topics (node, direction, topic, type, QoS, when);
* ``ros-services``: one table of every node's services except rclpy's standard parameter services;
* ``core-api``: an ``automodule`` per module of the ROS-free core (``lipm_mpc_ros/*.py``).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import os
import pkgutil
import tempfile
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive

PACKAGE = "lipm_mpc_ros"
#: What rclpy declares or creates on every node (documented once, not per node).
RCLPY_TOPICS = frozenset({"/parameter_events", "/rosout"})
RCLPY_SERVICE_SUFFIXES = ("/describe_parameters", "/get_parameters", "/get_parameter_types", "/list_parameters",
                          "/set_parameters", "/set_parameters_atomically", "/get_type_description")
RCLPY_PARAMETERS = {
    "use_sim_time": "Follow /clock (simulated time) instead of the system clock (declared by rclpy)",
    "start_type_description_service": "Offer the ~/get_type_description service (declared by rclpy)",
}
NO_UNIT = "—"


@dataclasses.dataclass(frozen=True)
class ParameterDoc:
    """One declared parameter of one node, as the manual shows it."""

    name: str
    type: str  # bool, integer, double, string, ...
    default: Any
    unit: str  # NO_UNIT when dimensionless or not a quantity
    range: str  # "[low, high]", "one of: a, b", "true, false", "any"
    description: str
    read_only: bool


@dataclasses.dataclass(frozen=True)
class EndpointDoc:
    """A topic (``pub``/``sub``) or a service (``srv``) of one node."""

    direction: str
    name: str
    type: str
    qos: str  # "" for services
    when: str  # "always", or the parameter value under which the node creates it


@dataclasses.dataclass(frozen=True)
class NodeDoc:
    """What one node class declares."""

    name: str  # the default node name (NAME)
    module: str
    parameters: tuple[ParameterDoc, ...]
    endpoints: tuple[EndpointDoc, ...]


# ------------------------------------------------------------------ formatting
def format_number(value: float | int) -> str:
    """A number as the manual writes it: ``0.01``, ``1e-6``, ``100``, ``∞``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if math.isinf(value):
        return "∞" if value > 0 else "-∞"
    text = repr(float(value))  # the shortest text that reads back as the same float
    if text.endswith(".0"):
        text = text[:-2]
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


def format_value(value: Any) -> str:
    """A parameter value: numbers as :func:`format_number`, strings quoted, lists in brackets."""
    if isinstance(value, (bool, int, float)):
        return format_number(value)
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return "[" + ", ".join(format_value(v) for v in list(value)) + "]"
    return str(value)


def _range(descriptor, kind: str) -> str:
    if descriptor.floating_point_range:
        r = descriptor.floating_point_range[0]
        return f"[{format_number(float(r.from_value))}, {format_number(float(r.to_value))}]"
    if descriptor.integer_range:
        r = descriptor.integer_range[0]
        return f"[{format_number(int(r.from_value))}, {format_number(int(r.to_value))}]"
    if descriptor.additional_constraints:
        return descriptor.additional_constraints
    if kind == "bool":
        return "true, false"
    return "any"


def _qos(profile) -> str:
    parts = [profile.reliability.name.lower().replace("_", " "), profile.durability.name.lower().replace("_", " ")]
    if profile.history.name == "KEEP_LAST":
        parts.append(f"depth {profile.depth}")
    else:
        parts.append(profile.history.name.lower().replace("_", " "))
    return ", ".join(parts)


def _type_name(cls: type) -> str:
    """``geometry_msgs/msg/Vector3Stamped`` from the generated class."""
    package = cls.__module__.split(".")[0]
    kind = cls.__module__.split(".")[1]
    return f"{package}/{kind}/{cls.__name__}"


# ------------------------------------------------------------------ introspection
def node_classes() -> list[type]:
    """Every node class of :mod:`lipm_mpc_ros.ros`: Node subclasses with a ``NAME``, by module."""
    from rclpy.node import Node

    package = importlib.import_module(f"{PACKAGE}.ros")
    found = []
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"{PACKAGE}.ros.{info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, Node) and cls.__module__ == module.__name__ and isinstance(getattr(cls, "NAME", None), str):
                found.append(cls)
    return found


def _settings_fields(node) -> dict[str, dataclasses.Field]:
    """The settings fields behind the node's parameters (every SettingsParameters attribute of the node)."""
    from lipm_mpc_ros.ros.parameters import SettingsParameters

    fields = {}
    holders = [node] + [v for v in vars(node).values() if hasattr(v, "__dict__") and not isinstance(v, type)]
    for holder in holders:  # the node's own, and those of its parts (an input adapter that declares its own)
        for value in vars(holder).values():
            if isinstance(value, SettingsParameters):
                fields.update({f.name: f for f in value.fields})
    return fields


_TYPE_NAMES = {1: "bool", 2: "integer", 3: "double", 4: "string", 5: "byte[]", 6: "bool[]", 7: "integer[]",
               8: "double[]", 9: "string[]"}


def _parameters(node) -> list[ParameterDoc]:
    fields = _settings_fields(node)
    names = sorted(node._parameters)
    docs = []
    for name, descriptor in zip(names, node.describe_parameters(names)):
        value = node.get_parameter(name).value
        kind = _TYPE_NAMES.get(descriptor.type, "any")
        f = fields.get(name)
        if f is not None:
            description, unit = f.metadata["description"], f.metadata.get("unit") or NO_UNIT
        else:
            description, unit = descriptor.description or RCLPY_PARAMETERS.get(name, ""), NO_UNIT
        docs.append(ParameterDoc(name, kind, value, unit, _range(descriptor, kind), description,
                                 bool(descriptor.read_only)))
    return docs


def _endpoints(node) -> set[tuple[str, str, str, str]]:
    found = set()
    for p in node.publishers:
        if p.topic_name not in RCLPY_TOPICS:
            found.add(("pub", p.topic_name, _type_name(p.msg_type), _qos(p.qos_profile)))
    for s in node.subscriptions:
        if s.topic_name not in RCLPY_TOPICS:
            found.add(("sub", s.topic_name, _type_name(s.msg_type), _qos(s.qos_profile)))
    from rclpy.lifecycle import LifecycleNode

    if isinstance(node, LifecycleNode):  # rcl's lifecycle state machine publishes it (not in node.publishers)
        found.add(("pub", node.get_fully_qualified_name() + "/transition_event", "lifecycle_msgs/msg/TransitionEvent",
                   "rcl lifecycle default"))
    for s in node.services:
        name = s.srv_name if s.srv_name.startswith("/") else "/" + s.srv_name
        if not name.endswith(RCLPY_SERVICE_SUFFIXES):
            found.add(("srv", name, _type_name(s.srv_type), ""))
    return found


def _instantiate(cls: type, overrides: dict[str, Any]):
    from rclpy.parameter import Parameter

    from lipm_mpc_ros.ros.runtime import declare_process_parameters

    node = cls(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    declare_process_parameters(node)  # what runtime.run adds to every node it runs (realtime_priority)
    return node


def _introspect(cls: type) -> NodeDoc:
    node = _instantiate(cls, {})
    try:
        parameters = _parameters(node)
        always = _endpoints(node)
    finally:
        node.destroy_node()
    conditional: dict[tuple[str, str, str, str], list[str]] = {}
    for p in parameters:
        if p.type != "bool":
            continue
        flipped = not p.default
        try:
            node = _instantiate(cls, {p.name: flipped})
        except Exception:  # a combination the node refuses: nothing to document
            continue
        try:
            for endpoint in _endpoints(node) - always:
                conditional.setdefault(endpoint, []).append(f"{p.name}: {format_number(flipped)}")
        finally:
            node.destroy_node()
    endpoints = [EndpointDoc(*e, when="always") for e in always]
    endpoints += [EndpointDoc(*e, when=" or ".join(sorted(w))) for e, w in conditional.items()]
    order = {"sub": 0, "pub": 1, "srv": 2}
    endpoints.sort(key=lambda e: (order[e.direction], e.when != "always", e.name))
    return NodeDoc(cls.NAME, cls.__module__, tuple(parameters), tuple(endpoints))


_CACHE: list[NodeDoc] | None = None


def node_interfaces() -> list[NodeDoc]:
    """What every node declares (computed once per process; rclpy initialized and shut down here)."""
    global _CACHE
    if _CACHE is not None:
        return _CACHE
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"  # nothing leaves the process, no domain needed
    os.environ.setdefault("ROS_LOG_DIR", str(Path(tempfile.gettempdir()) / "lipm_mpc_ros-docs-ros-log"))
    import rclpy

    context_owned = not rclpy.ok()
    if context_owned:
        rclpy.init(args=["--ros-args", "--log-level", "FATAL"])
    try:
        _CACHE = [_introspect(cls) for cls in node_classes()]
    finally:
        if context_owned:
            rclpy.shutdown()
    return _CACHE


def package_dir() -> Path:
    """The directory of the imported :mod:`lipm_mpc_ros` (the working tree in an editable install)."""
    return Path(importlib.import_module(PACKAGE).__file__).resolve().parent


def core_modules() -> list[str]:
    """The modules of the ROS-free core: ``lipm_mpc_ros/*.py`` but ``__init__``."""
    return sorted(f"{PACKAGE}.{p.stem}" for p in package_dir().glob("*.py") if p.stem != "__init__")


def _depend_on_code(directive: Directive) -> None:
    """Make the page be rebuilt whenever any module of the package changes (what the tables are read from)."""
    env = directive.state.document.settings.env
    for path in sorted(package_dir().rglob("*.py")):
        env.note_dependency(str(path))


# ------------------------------------------------------------------ rendering
def _cell(text: str, literal: bool = False) -> nodes.entry:
    paragraph = nodes.paragraph()
    paragraph += nodes.literal(text=text) if literal else nodes.Text(text)
    return nodes.entry("", paragraph)


def _table(headers: list[str], rows: list[list[tuple[str, bool]]], widths: list[int], ids: str = "") -> nodes.table:
    table = nodes.table(classes=["ros-interface"])
    if ids:
        table["ids"].append(ids)
    group = nodes.tgroup(cols=len(headers))
    table += group
    for width in widths:
        group += nodes.colspec(colwidth=width)
    head = nodes.thead()
    group += head
    row = nodes.row()
    for h in headers:
        row += _cell(h)
    head += row
    body = nodes.tbody()
    group += body
    for cells in rows:
        row = nodes.row()
        for text, literal in cells:
            row += _cell(text, literal)
        body += row
    return table


class RosParameters(Directive):
    """Every node's parameters, one section per node."""

    def run(self):
        _depend_on_code(self)
        result = []
        for doc in node_interfaces():
            section_id = f"parameters-{doc.name.replace('_', '-')}"
            title = nodes.rubric(text=f"{doc.name} ({doc.module})")
            result.append(title)
            rows = [[(p.name, True), (p.type + (", read-only" if p.read_only else ""), False),
                     (format_value(p.default), True), (p.unit, False), (p.range, False), (p.description, False)]
                    for p in doc.parameters]
            result.append(_table(["name", "type", "default", "unit", "range", "description"], rows,
                                 [18, 8, 10, 8, 14, 42], ids=section_id))
        return result


class RosTopics(Directive):
    """Every node's topics, one table."""

    def run(self):
        _depend_on_code(self)
        rows = [[(doc.name, False), (e.direction, False), (e.name, True), (e.type, True), (e.qos, False),
                 (e.when, False)]
                for doc in node_interfaces() for e in doc.endpoints if e.direction != "srv"]
        return [_table(["node", "dir", "topic", "type", "QoS", "when"], rows, [12, 5, 22, 30, 20, 11],
                       ids="ros-topics-table")]


class RosServices(Directive):
    """Every node's services (rclpy's parameter services aside), one table."""

    def run(self):
        _depend_on_code(self)
        rows = [[(doc.name, False), (e.name, True), (e.type, True), (e.when, False)]
                for doc in node_interfaces() for e in doc.endpoints if e.direction == "srv"]
        return [_table(["node", "service", "type", "when"], rows, [12, 34, 40, 14], ids="ros-services-table")]


class CoreApi(Directive):
    """``automodule`` for every module of the core, so a new module is in the API reference by itself.

    The directives are written as MyST (autodoc's in an ``eval-rst`` block: its output is reStructuredText)
    and parsed in place.
    """

    def run(self):
        _depend_on_code(self)
        from docutils.statemachine import StringList

        text = []
        for module in core_modules():
            text += [f"## `{module}`", "", "```{eval-rst}", f".. automodule:: {module}", "   :members:", "```", ""]
        container = nodes.section()
        container.document = self.state.document
        self.state.nested_parse(StringList(text, source="core-api"), self.content_offset, container,
                                match_titles=True)
        return container.children


def setup(app):
    app.add_directive("ros-parameters", RosParameters)
    app.add_directive("ros-topics", RosTopics)
    app.add_directive("ros-services", RosServices)
    app.add_directive("core-api", CoreApi)
    return {"version": "1", "parallel_read_safe": False, "parallel_write_safe": True}
