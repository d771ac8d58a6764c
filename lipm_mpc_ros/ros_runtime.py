"""The life of a node process: init, spin, clean shutdown, exit code.

:func:`run` is every node's ``main``: it installs SIGINT/SIGTERM handlers
that request a clean shutdown, builds the node, drives an
``rclpy.experimental.EventsExecutor`` with ``spin_once(timeout_sec=0.1)``
(its ``spin()`` cannot be stopped by signals, and it holds a 500 Hz timer
where the SingleThreadedExecutor misses ticks), and returns the exit code:

* 0 after SIGINT, SIGTERM or an external shutdown;
* 2 when the configuration is invalid (a rejected parameter or plan file):
  one error line is logged, no traceback.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

import rclpy
import rclpy.logging
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .exceptions import LipmMpcError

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
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    executor = None
    try:
        try:
            node = make_node()
        except CONFIGURATION_ERRORS as error:
            rclpy.logging.get_logger(name).error(f"invalid configuration: {error}")
            return EXIT_CONFIGURATION_ERROR
        executor = EventsExecutor()
        executor.add_node(node)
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
