"""Health of a node: what its callbacks rejected or failed on, and its diagnostics.

* :class:`IncidentLog` counts rejected messages and failed callbacks, logs
  them (at most once per second and source) and turns recent ones into a
  diagnostics :class:`Condition` (WARN for a rejection, ERROR for a failure).
* :func:`guarded` wraps a callback so that no exception leaves it;
  :class:`GuardedNode` creates its subscriptions and timers that way.
* :class:`DiagnosticsReporter` publishes the node's ``DiagnosticStatus`` on
  ``/diagnostics`` every 0.1 s of steady time, so that it keeps reporting
  (``no clock``) while a simulated clock has not started. The status is named
  by the node's full name (:func:`status_name`: ``/r1/lipm_mpc: controller``
  for the mpc node in namespace ``/r1``), its hardware_id is that full name:
  two robots' nodes on one ``/diagnostics`` are told apart.
"""

from __future__ import annotations

import functools
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from .messages import ERROR, OK, RELIABLE_QOS, WARN, diagnostic_array, diagnostic_status, time_to_seconds

#: Period of the diagnostics, in s (steady time).
DIAGNOSTICS_PERIOD: float = 0.1
#: How long a rejected message (WARN) or a failed callback (ERROR) stays on the diagnostics, in s.
INCIDENT_HOLD: float = 1.0
#: Shortest interval between two log lines of the same source, in s.
LOG_PERIOD: float = 1.0


@dataclass(frozen=True)
class Condition:
    """A diagnostic level (``OK``/``WARN``/``ERROR`` bytes) with its short reason."""

    level: bytes
    message: str


def worst(conditions: Iterable[Condition | None], default: str = "ok") -> Condition:
    """The most severe of ``conditions`` (the first one among equals); OK ``default`` if none."""
    found = [c for c in conditions if c is not None]
    return max(found, key=lambda c: c.level) if found else Condition(OK, default)


class IncidentLog:
    """Rejected messages and failed callbacks of one node.

    Attributes:
        rejected: Messages rejected since start (bad values, bad plans).
        failures: Callbacks that raised an unexpected exception since start.
    """

    def __init__(self, logger: RcutilsLogger) -> None:
        self._logger = logger
        self.rejected = 0
        self.failures = 0
        self._last_rejection: tuple[float, str] | None = None  # (monotonic time, message)
        self._last_failure: tuple[float, str] | None = None
        self._logged: dict[str, float] = {}

    def reject(self, source: str, reason: str) -> None:
        """Count a message of ``source`` rejected for ``reason`` (logged as a warning)."""
        self.rejected += 1
        message = f"rejected {source}: {reason}"
        self._last_rejection = (time.monotonic(), message)
        if self._should_log(source):
            self._logger.warning(f"{message} (rejected messages: {self.rejected})")

    def fail(self, source: str, error: BaseException) -> None:
        """Count an unexpected exception of ``source`` (logged as an error, with its traceback)."""
        self.failures += 1
        message = f"{source} failed: {type(error).__name__}: {error}"
        self._last_failure = (time.monotonic(), message)
        if self._should_log(source):
            trace = "".join(traceback.format_exception(error)).rstrip()
            self._logger.error(f"{message} (failures: {self.failures})\n{trace}")

    @property
    def last_failure(self) -> str | None:
        """Message of the latest failure, if any."""
        return None if self._last_failure is None else self._last_failure[1]

    def condition(self) -> Condition | None:
        """ERROR for a failure, else WARN for a rejection, in the last :data:`INCIDENT_HOLD` s."""
        now = time.monotonic()
        for incident, level in ((self._last_failure, ERROR), (self._last_rejection, WARN)):
            if incident is not None and now - incident[0] <= INCIDENT_HOLD:
                return Condition(level, incident[1])
        return None

    def _should_log(self, source: str) -> bool:
        now = time.monotonic()
        if now - self._logged.get(source, -float("inf")) < LOG_PERIOD:
            return False
        self._logged[source] = now
        return True


def guarded(callback: Callable[..., Any], incidents: IncidentLog, source: str,
            rejects: tuple[type[Exception], ...] = (ValueError,)) -> Callable[..., None]:
    """``callback`` such that no exception leaves it.

    Exceptions of the ``rejects`` types (the conversions' ValueError, the
    core's PlanError and SettingsError) count as a rejected message of
    ``source``; any other exception as a failure.
    """
    @functools.wraps(callback)
    def wrapper(*args: Any) -> None:
        try:
            callback(*args)
        except rejects as error:
            incidents.reject(source, str(error))
        except Exception as error:
            incidents.fail(source, error)

    return wrapper


class GuardedNode(Node):
    """A node whose subscription and timer callbacks never raise (see :func:`guarded`).

    Attributes:
        incidents: What its callbacks rejected or failed on.
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.incidents = IncidentLog(self.get_logger())

    def guarded_subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None], qos: QoSProfile,
                             raw: bool = False) -> Subscription:
        """A subscription whose rejected messages (ValueError) and failures count under ``topic``."""
        return self.create_subscription(msg_type, topic, guarded(callback, self.incidents, topic), qos, raw=raw)

    def guarded_timer(self, period: float, callback: Callable[[], None], source: str,
                      clock: Clock | None = None) -> Timer:
        """A timer (on the node clock unless ``clock`` is given) whose failures count under ``source``."""
        return self.create_timer(period, guarded(callback, self.incidents, source, rejects=()), clock=clock)


Report = tuple[Iterable[Condition | None], Mapping[str, Any]]


def status_name(node: str, what: str) -> str:
    """Name of the status ``what`` (e.g. ``controller``) of the node of full name ``node`` (e.g. ``/r1/lipm_mpc``):
    ``/r1/lipm_mpc: controller``."""
    return f"{node}: {what}"


class DiagnosticsReporter:
    """Publishes one status of ``node`` on ``/diagnostics`` every :data:`DIAGNOSTICS_PERIOD` s.

    Args:
        node: The node; its full name (``node.get_fully_qualified_name()``,
            namespace included) is the status' hardware_id and names it, its
            incident log's condition and ``rejected_messages`` count are added
            to every status.
        what: What the status is about, e.g. ``controller``: the status is
            named ``f"{full name}: {what}"`` (:func:`status_name`), e.g.
            ``/lipm_mpc: controller``, ``/r1/lipm_mpc: controller``.
        build: Called with the node's time in s (None while the clock reads 0,
            i.e. a simulated clock before the first ``/clock``); returns the
            node's conditions and its values.

    The status shows the most severe condition; among equals, ``no clock``
    first, then the incident log's, then the node's in their order.
    """

    def __init__(self, node: GuardedNode, what: str, build: Callable[[float | None], Report]) -> None:
        self._node, self._build = node, build
        self.hardware_id = node.get_fully_qualified_name()
        self.name = status_name(self.hardware_id, what)
        self._publisher = node.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
        node.guarded_timer(DIAGNOSTICS_PERIOD, self.publish, "diagnostics",
                           clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> DiagnosticArray:
        """Build the status now, publish it and return it."""
        now = self._node.get_clock().now()
        incidents = self._node.incidents
        clock = Condition(ERROR, "no clock") if now.nanoseconds == 0 else None
        conditions, values = self._build(None if clock else time_to_seconds(now))
        status = worst([clock, incidents.condition(), *conditions])
        values = {**values, "rejected_messages": incidents.rejected}
        array = diagnostic_array(now.to_msg(), [
            diagnostic_status(self.name, self.hardware_id, status.level, status.message, values)])
        self._publisher.publish(array)
        return array
