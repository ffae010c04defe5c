"""The ``main()`` of the package's nodes: init, spin, clean up, exit status."""

import rclpy
from rclpy.executors import ExternalShutdownException

from cp_ptp_planner.core.errors import PlanningError


def run_node(node_class, name, args=None, executor_factory=None):
    """Spin one ``node_class()`` until Ctrl-C, SIGTERM or shutdown; return the exit status.

    A node that cannot start (an unknown robot, a parameter out of range: a
    :class:`~cp_ptp_planner.core.errors.PlanningError`) is reported in one FATAL log line
    with the reason and gives status 1, without a traceback.

    :param node_class: a ``rclpy.node.Node`` subclass constructible without arguments.
    :param name: the node's default name (the logger of the FATAL line).
    :param args: command-line arguments for ``rclpy.init`` (``None``: ``sys.argv``).
    :param executor_factory: makes the executor to spin with, after ``rclpy.init``
        (``None``: rclpy's default executor).
    :returns: 0 after a clean shutdown, 1 when the node could not start.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = node_class()
        rclpy.spin(node, executor=executor_factory() if executor_factory else None)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PlanningError as err:
        if node is not None:
            raise
        rclpy.logging.get_logger(name).fatal(f'cannot start: {err}')
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
