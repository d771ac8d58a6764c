"""The life of a node process: init, spin, clean shutdown, exit code.

:func:`run` is every node's ``main``: it installs SIGINT/SIGTERM handlers
that request a clean shutdown, builds the node, drives an
``rclpy.experimental.EventsExecutor`` with ``spin_once(timeout_sec=0.1)``
(its ``spin()`` cannot be stopped by signals, and it holds a 500 Hz timer
where the SingleThreadedExecutor misses ticks; a node that sets
``needs_message_info`` gets the SingleThreadedExecutor, the one that passes a
message's info, its DDS source timestamp, to a callback), and returns the
exit code:

* 0 after SIGINT, SIGTERM or an external shutdown;
* 2 when the configuration is invalid (a rejected parameter or plan file):
  one error line is logged, no traceback.

Every node it runs has the parameter ``realtime_priority``
(:mod:`~lipm_mpc_ros.ros.scheduling`: SCHED_FIFO for the whole process, 50
by default, on the wall clock only).

The objects made before spinning are frozen out of the garbage collector
(``gc.freeze``), so that its full collections stay short while the loop runs.
With ``LIPM_MPC_NUMBA=1`` a node that samples feet loads numba's compiled
kernel before it spins (:mod:`lipm_mpc_ros.feet_kernel`: 1-3 s more at
start), and a node's MPC its nominal tick's when the node builds it
(:mod:`lipm_mpc_ros.nominal_kernel`); by default the feet are sampled and
the ticks planned with numpy, and nothing heavy is imported: a node starts
in about a second.

:class:`TriggeredTick` is the control loop's trigger: one tick per control
period, run by the arrival of the measurement when one comes in time (no
wait for a timer), by a watchdog timer otherwise.
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import threading
from collections.abc import Callable

import rclpy
import rclpy.logging
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.timer import Timer

from ..exceptions import LipmMpcError
from .parameters import SettingsParameters
from .processes import die_with_parent
from .scheduling import SchedulingSettings, set_realtime_priority

#: Exit code of a node started with an invalid configuration.
EXIT_CONFIGURATION_ERROR: int = 2
#: Errors that mean "bad parameters or plan file", not a bug.
CONFIGURATION_ERRORS: tuple[type[Exception], ...] = (LipmMpcError, ParameterException)


def run(make_node: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    """Run the node made by ``make_node`` until SIGINT/SIGTERM; returns the exit code.

    Args:
        make_node: Builds the node (after ``rclpy.init``).
        name: Default node name, for the logger of a node that failed to start.
        args: Command line (``--ros-args ...``); None: ``sys.argv``.
    """
    stop = threading.Event()
    handlers = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    die_with_parent()  # started by a harness, demo or benchmark: SIGTERM when it dies
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    executor = None
    try:
        try:
            node = make_node()
        except CONFIGURATION_ERRORS as error:
            rclpy.logging.get_logger(name).error(f"invalid configuration: {error}")
            return EXIT_CONFIGURATION_ERROR
        load_compiled_kernels(node.get_logger())
        scheduling = declare_process_parameters(node)
        if scheduling.value.realtime_priority:
            schedule(node, scheduling.value.realtime_priority, at_start=True)
        # The EventsExecutor is the fast one; it cannot pass a message's info (source timestamp) to a callback.
        executor = SingleThreadedExecutor() if getattr(node, "needs_message_info", False) else EventsExecutor()
        executor.add_node(node)
        # What exists now (imports, the node, its solver) lives as long as the
        # process: freezing it out of the garbage collector's reach keeps a full
        # collection from scanning it while the loop runs (20-30 ms measured for
        # the ~50,000 startup objects; a pause that long is two missed ticks).
        gc.collect()
        gc.freeze()
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    return 0


def declare_process_parameters(node: Node) -> SettingsParameters[SchedulingSettings]:
    """Declare on ``node`` the parameters :func:`run` gives every node (``realtime_priority``), applied on change;
    kept as ``node.process_parameters``."""
    node.process_parameters = SettingsParameters(
        node, SchedulingSettings(), on_change=lambda value: schedule(node, value.realtime_priority))
    return node.process_parameters


def on_simulated_time(node: Node) -> bool:
    """Whether ``node`` runs on simulated time: ``use_sim_time``, or it owns a simulated clock (a lockstep)."""
    use_sim_time = node.get_parameter("use_sim_time").value if node.has_parameter("use_sim_time") else False
    return bool(use_sim_time) or getattr(node, "lockstep", None) is not None


def schedule(node: Node, priority: int, at_start: bool = False) -> bool:
    """Put the node's process under SCHED_FIFO at ``priority`` (0: the normal scheduler), saying what happened;
    whether it was done (refused: a warning, the process keeps its scheduler). On simulated time
    (:func:`on_simulated_time`) the process stays under the normal scheduler (said at start)."""
    if priority and on_simulated_time(node):
        if at_start:
            node.get_logger().info(f"realtime_priority {priority} not applied: on simulated time, the normal"
                                   " scheduler")
        return False
    try:
        threads = set_realtime_priority(priority)
    except OSError as error:
        node.get_logger().warning(f"realtime_priority {priority} refused ({error.strerror or error}): the normal"
                                  " scheduler (root, CAP_SYS_NICE or an rtprio limit allows it)")
        return False
    how = f"SCHED_FIFO priority {priority}" if priority else "the normal scheduler"
    node.get_logger().info(f"realtime_priority {priority}: {how} for the {threads} threads of the process")
    return True


def load_compiled_kernels(logger=None) -> str | None:
    """With ``LIPM_MPC_NUMBA=1``, load numba's compiled feet kernel now if this process samples feet (and log the
    MPC's nominal-tick kernel, :mod:`~lipm_mpc_ros.nominal_kernel`, which the node's MPC loaded when it was built).

    A node calls it before its loop (:func:`run` does): loaded while the loop
    runs, numba stalled the loop's thread by up to 0.3 s (it holds the GIL).
    The feet are sampled when :mod:`lipm_mpc_ros.swing_foot` was imported
    (its :mod:`~lipm_mpc_ros.feet_kernel` is then in ``sys.modules``).

    Returns:
        The kernel's status (logged at info on ``logger``), or None when nothing was asked or nothing samples feet.
    """
    nominal = sys.modules.get("lipm_mpc_ros.nominal_kernel")  # (loaded with the node's MPC, when it was built)
    if logger is not None and nominal is not None and nominal.status() != "not loaded":
        logger.info(f"nominal tick kernel: {nominal.status()}")
    kernel = sys.modules.get("lipm_mpc_ros.feet_kernel")
    if kernel is None or not kernel.wanted():
        return None
    kernel.load()
    if logger is not None:
        logger.info(f"feet kernel: {kernel.status()}")
    return kernel.status()


class TriggeredTick:
    """One ``tick(t)`` per control period ``P``: on an event (a state's arrival) if it comes in time, else on a timer.

    Each period is a slot with a centre ``s``: the first :meth:`event` in
    ``[s - P/2, s + P/2)`` ticks at once (if the last tick is ``P/2`` old);
    if none comes, the watchdog timer ticks at ``s + P/2``. The next centre is
    ``s + P``, pulled halfway to where the event came (``s + P + (t - s)/2``),
    so that the slots lock onto the events' phase: with states at the control
    rate every state ticks the
    moment it arrives; faster states tick once per slot; slower or missing
    ones leave the watchdog to tick every ``P`` (on whatever the tick does
    without a new state). The slots never run more than ``P/2`` ahead of a
    grid that advances ``P`` a slot, so the ticks come ``P`` apart on average
    however fast the events are; consecutive ticks are between ``P/2`` and
    ``2 P`` apart. A stall or a clock jump restarts the slots from now.

    Times are the node clock's seconds (``use_sim_time`` works: the timer is
    on the node clock). ``tick`` is called from the event's callback or from
    the timer's, never both at once (one executor thread).

    Args:
        node: Node that owns the timer (a :class:`~lipm_mpc_ros.ros.diagnostics.GuardedNode`:
            its failures are counted under ``source``).
        period: Control period ``P``, in s.
        tick: Called with the tick's time in s.
        now: The node clock's time in s, or None while it has none (a simulated clock before ``/clock``).
    """

    #: Half width of a slot, in periods: how early or late an event still ticks its slot.
    WINDOW: float = 0.5
    #: How much of an event's offset from its slot's centre the next centre takes.
    PULL: float = 0.5

    def __init__(self, node: Node, period: float, tick: Callable[[float], None], now: Callable[[], float | None],
                 source: str = "control tick") -> None:
        self._tick, self._now = tick, now
        self.period = float(period)
        self._centre: float | None = None  # of the next slot
        self._nominal = math.nan  # a grid P apart that the slots may run at most P/2 ahead of
        self._last = -math.inf  # time of the last tick
        self.event_ticks = 0
        self.watchdog_ticks = 0
        self._timer: Timer = node.guarded_timer(self.period, self.on_timer, source)

    def destroy(self, node: Node) -> None:
        """Destroy the watchdog timer (``node``: its owner); no tick comes after."""
        node.destroy_timer(self._timer)

    def set_period(self, period: float) -> None:
        """A new control period: the slots restart (the next event ticks; the watchdog in ``period``)."""
        self.period = float(period)
        self._centre = None
        self._arm(self._now())

    def event(self, t: float) -> bool:
        """A state arrived at ``t``: tick now if its slot has not ticked yet; whether it ticked."""
        centre, P = self._centre, self.period
        locked = self._locked(t)
        if locked and (t < centre - self.WINDOW * P or t - self._last < self.WINDOW * P):
            return False  # early: the slot's tick will use it (this state or a newer one)
        if locked:
            self._advance(centre + P + self.PULL * (t - centre), t)
        else:
            self._centre = self._nominal = t + P
        self.event_ticks += 1
        self._run(t)
        return True

    def on_timer(self) -> None:
        """The watchdog: tick if the slot's window has passed without an event, else wait for it."""
        t = self._now()
        if t is None:
            return
        centre, P = self._centre, self.period
        locked = self._locked(t)
        if locked and t < centre + self.WINDOW * P - 1e-6 * P:
            self._arm(t)  # an event ticked meanwhile
            return
        if locked:
            self._advance(centre + P, t)
        else:
            self._centre = self._nominal = t + (1.0 - self.WINDOW) * P
        self.watchdog_ticks += 1
        self._run(t)

    def _advance(self, following: float, t: float) -> None:
        """The next slot's centre: ``following``, but never more than half a period ahead of a grid that
        advances ``P`` a slot (so the ticks are ``P`` apart on average) nor within half a period of ``t``."""
        P = self.period
        nominal = self._nominal + P
        self._centre = max(following, nominal - self.WINDOW * P, t + (1.0 - self.WINDOW) * P)
        self._nominal = max(nominal, self._centre)

    def _run(self, t: float) -> None:
        self._last = t
        self._arm(t)
        self._tick(t)

    def _locked(self, t: float) -> bool:
        """Whether the slots still apply at ``t`` (not before the first tick, after a stall or a clock jump)."""
        return self._centre is not None and abs(t - self._centre) <= 4.0 * self.period

    def _arm(self, t: float | None) -> None:
        """Fire the timer at the next slot's end."""
        if t is None or self._centre is None:
            delay = self.period
        else:
            delay = self._centre + self.WINDOW * self.period - t
        if not math.isfinite(delay) or delay <= 0.0:
            delay = 1e-6
        self._timer.timer_period_ns = max(1, round(delay * 1e9))
        self._timer.reset()
