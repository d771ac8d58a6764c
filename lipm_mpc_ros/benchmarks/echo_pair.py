"""The bare pair of ``bench realtime``: two rclpy processes that do what our two nodes do, minus the work.

* ``source`` publishes an ``Odometry`` every ``1 / rate_hz`` s from a timer,
  stamped with the time it is sent (the fake robot's ``com_state``, without
  the integration);
* ``echo`` answers each ``Odometry`` at once with a ``Vector3Stamped``
  carrying its stamp (the mpc node's ``jerk_command``, without the
  prediction, the solve and the triggered tick).

Same runtime as the nodes (:func:`lipm_mpc_ros.ros.runtime.run`: an
EventsExecutor spun by ``spin_once``, the startup objects frozen out of the
garbage collector), same QoS, same message types: what is left between a
state and its answer is rclpy, the middleware and the scheduler, the floor
our figures are compared with. Topics: ``echo/com_state`` and
``echo/jerk_command`` (remappable).

Run: ``python -m lipm_mpc_ros.benchmarks.echo_pair {source|echo} --ros-args -p rate_hz:=100``.
"""

from __future__ import annotations

import sys

from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node

from ..ros.messages import RELIABLE_QOS, STREAM_QOS
from ..ros.runtime import run

#: Topics of the bare pair.
STATE_TOPIC, COMMAND_TOPIC = "echo/com_state", "echo/jerk_command"


class EchoSource(Node):
    """Publishes an Odometry stamped with its send time every ``1 / rate_hz`` s (node clock)."""

    NAME = "echo_source"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        rate = self.declare_parameter("rate_hz", 100.0, ParameterDescriptor(
            description="Rate of the Odometry messages [Hz]",
            floating_point_range=[FloatingPointRange(from_value=0.1, to_value=10000.0, step=0.0)])).value
        self._msg = Odometry()
        self._msg.header.frame_id, self._msg.child_frame_id = "odom", "com"
        self._publisher = self.create_publisher(Odometry, STATE_TOPIC, RELIABLE_QOS)
        self.create_timer(1.0 / rate, self.on_timer)

    def on_timer(self) -> None:
        self._msg.header.stamp = self.get_clock().now().to_msg()
        self._publisher.publish(self._msg)


class Echo(Node):
    """Answers each Odometry with a Vector3Stamped carrying its stamp (zero vector)."""

    NAME = "echo"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        self._msg = Vector3Stamped()
        self._msg.header.frame_id = "odom"
        self._publisher = self.create_publisher(Vector3Stamped, COMMAND_TOPIC, RELIABLE_QOS)
        self.create_subscription(Odometry, STATE_TOPIC, self.on_state, STREAM_QOS)

    def on_state(self, msg: Odometry) -> None:
        self._msg.header.stamp = msg.header.stamp
        self._publisher.publish(self._msg)


ROLES: dict[str, type[Node]] = {"source": EchoSource, "echo": Echo}


def main(args: list[str] | None = None) -> int:
    """``echo_pair {source|echo} [--ros-args ...]``; the exit code (2 for an unknown role)."""
    argv = list(sys.argv[1:] if args is None else args)
    if not argv or argv[0] not in ROLES:
        print(f"usage: python -m lipm_mpc_ros.benchmarks.echo_pair {{{'|'.join(ROLES)}}} [--ros-args ...]",
              file=sys.stderr)
        return 2
    role = ROLES[argv[0]]
    return run(role, role.NAME, [sys.argv[0], *argv[1:]])


if __name__ == "__main__":
    sys.exit(main())
