"""Obstacles from ``visualization_msgs/Marker`` and back; the ``~/collision_objects`` input.

Conversion (free functions, testable without ``rclpy.init()``):

- :func:`marker_to_obstacle`: a ``CUBE`` (scale: full x, y, z), ``SPHERE`` (scale x = y = z:
  the diameter) or ``CYLINDER`` (scale x = y: the diameter, z: the length) in the base
  frame (``header.frame_id`` empty or the base frame) to an
  :class:`~cp_ptp_planner.core.collision.Obstacle` named :func:`marker_name`.
- :func:`apply_marker_array`: the scene after a ``MarkerArray``: ``ADD`` (and ``MODIFY``)
  adds or replaces the obstacle of the same ``ns``/``id``, ``DELETE`` removes it,
  ``DELETEALL`` removes every obstacle (also those of the objects file). One bad marker
  refuses the whole message: the scene stays as it was.
- :func:`obstacle_markers`, :func:`collision_markers`: what ``~/markers`` shows.

:class:`CollisionObjects` wires it into a node: the transient-local subscription, the
planner's obstacles, a status per change (OK) or refusal (WARN, naming the marker).
"""

import math

from geometry_msgs.msg import Point
import numpy as np
import pinocchio as pin
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from cp_ptp_planner.core.collision import Obstacle
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.ros import conversions

#: Namespaces of what ``~/markers`` shows for collisions.
OBSTACLES_NS = 'obstacles'
COLLISION_NS = 'collision'
#: Relative tolerance on equal scales (a sphere's x, y, z; a cylinder's x, y).
SCALE_RTOL = 1e-6
_TYPE_NAMES = {Marker.CUBE: 'CUBE', Marker.SPHERE: 'SPHERE', Marker.CYLINDER: 'CYLINDER'}
_SHAPE_TYPES = {'box': Marker.CUBE, 'sphere': Marker.SPHERE, 'cylinder': Marker.CYLINDER}


def marker_name(ns, marker_id):
    """Obstacle name of a marker: ``ns`` for id 0, else ``ns/id`` (``ns`` empty: ``obstacle``).

    So the objects file's ``table`` is the marker ``ns: table, id: 0``.

    :param ns: marker namespace.
    :param marker_id: marker id.
    :returns: a string.
    """
    base = ns or 'obstacle'
    return base if int(marker_id) == 0 else f'{base}/{int(marker_id)}'


def _label(marker):
    return f"marker ns '{marker.ns}' id {marker.id}"


def marker_to_obstacle(marker, base_frame):
    """Convert one ``CUBE``/``SPHERE``/``CYLINDER`` marker to an obstacle.

    :param marker: ``visualization_msgs.msg.Marker`` (action ``ADD`` or ``MODIFY``).
    :param base_frame: the planner's base frame.
    :returns: an :class:`~cp_ptp_planner.core.collision.Obstacle`.
    :raises InvalidInputError: another type, another frame, NaN, non-positive or unequal
        scales, a bad quaternion (naming the marker).
    """
    label = _label(marker)
    conversions.check_frame(marker.header, base_frame, label)
    if marker.type not in _TYPE_NAMES:
        raise InvalidInputError(
            f'{label} has type {marker.type}; only CUBE (1), SPHERE (2) and CYLINDER (3) '
            'markers are obstacles')
    s = marker.scale
    scale = np.array([s.x, s.y, s.z], dtype=float)
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
        raise InvalidInputError(
            f'{label}: scale {scale.tolist()} must be positive finite metres')
    pose = conversions.pose_to_se3(marker.pose, f'{label} pose')
    name = marker_name(marker.ns, marker.id)
    if marker.type == Marker.CUBE:
        return Obstacle(name, 'box', tuple(scale), pose)
    if marker.type == Marker.SPHERE:
        if not np.allclose(scale, scale[0], rtol=SCALE_RTOL, atol=0.0):
            raise InvalidInputError(
                f'{label}: a SPHERE obstacle needs equal scale x, y, z (the diameter), got '
                f'{scale.tolist()}')
        return Obstacle(name, 'sphere', (scale[0] / 2.0,), pose)
    if not math.isclose(scale[0], scale[1], rel_tol=SCALE_RTOL):
        raise InvalidInputError(
            f'{label}: a CYLINDER obstacle needs equal scale x and y (the diameter), got '
            f'{scale.tolist()}')
    return Obstacle(name, 'cylinder', (scale[0] / 2.0, scale[2]), pose)


def apply_marker_array(current, msg, base_frame):
    """Apply a ``MarkerArray`` to a scene, all or nothing.

    :param current: ``{name: Obstacle}``, the scene now (not changed).
    :param msg: ``visualization_msgs.msg.MarkerArray``.
    :param base_frame: the planner's base frame.
    :returns: the new ``{name: Obstacle}``.
    :raises InvalidInputError: naming the first bad marker; nothing is applied.
    """
    scene = dict(current)
    for marker in msg.markers:
        if marker.action in (Marker.ADD, Marker.MODIFY):
            obstacle = marker_to_obstacle(marker, base_frame)
            scene[obstacle.name] = obstacle
        elif marker.action == Marker.DELETE:
            scene.pop(marker_name(marker.ns, marker.id), None)
        elif marker.action == Marker.DELETEALL:
            scene.clear()
        else:
            raise InvalidInputError(
                f'{_label(marker)} has action {marker.action}; use ADD (0), DELETE (2) or '
                'DELETEALL (3)')
    return scene


def obstacle_to_marker(obstacle, frame_id, marker_id, ns=OBSTACLES_NS, padding=0.0):
    """Build the RViz marker of an obstacle (grown by ``padding``), translucent orange.

    :param obstacle: an :class:`~cp_ptp_planner.core.collision.Obstacle`.
    :param frame_id: the base frame.
    :param marker_id: marker id.
    :param ns: marker namespace.
    :param padding: m added as the collision check does.
    :returns: a ``visualization_msgs.msg.Marker``; its ``text`` is the obstacle's name.
    """
    marker = Marker(header=Header(frame_id=frame_id), ns=ns, id=int(marker_id),
                    type=_SHAPE_TYPES[obstacle.shape], action=Marker.ADD)
    marker.pose = conversions.se3_to_pose(obstacle.pose)
    p = float(padding)
    if obstacle.shape == 'box':
        x, y, z = obstacle.size
        marker.scale.x, marker.scale.y, marker.scale.z = x + 2 * p, y + 2 * p, z + 2 * p
    elif obstacle.shape == 'sphere':
        d = 2.0 * (obstacle.size[0] + p)
        marker.scale.x = marker.scale.y = marker.scale.z = d
    else:
        radius, length = obstacle.size
        marker.scale.x = marker.scale.y = 2.0 * (radius + p)
        marker.scale.z = length + 2 * p
    marker.color = ColorRGBA(r=1.0, g=0.5, b=0.1, a=0.5)
    marker.text = obstacle.name
    return marker


def obstacle_markers(obstacles, frame_id, previous_count=0, padding=0.0):
    """Markers of every obstacle (ids 0..), and ``DELETE`` for ids no longer used.

    :param obstacles: obstacles in a fixed order (e.g. sorted by name).
    :param frame_id: the base frame.
    :param previous_count: how many obstacle markers were shown before.
    :param padding: m, drawn as checked.
    :returns: a list of ``Marker``.
    """
    markers = [obstacle_to_marker(o, frame_id, k, padding=padding)
               for k, o in enumerate(obstacles)]
    for k in range(len(obstacles), previous_count):
        markers.append(Marker(header=Header(frame_id=frame_id), ns=OBSTACLES_NS, id=k,
                              action=Marker.DELETE))
    return markers


def collision_markers(link_points, frame_id, text=''):
    """Red stick figure of the robot in a colliding configuration (ns ``collision``).

    :param link_points: ``(K, 3)`` base, joint origins and TCP in the base frame.
    :param frame_id: the base frame.
    :param text: shown above the TCP (e.g. the colliding pair).
    :returns: a list of ``Marker`` (line strip id 0, joints id 1, text id 2).
    """
    header = Header(frame_id=frame_id)
    points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in link_points]
    red = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
    line = Marker(header=header, ns=COLLISION_NS, id=0, type=Marker.LINE_STRIP,
                  action=Marker.ADD, points=points, color=red)
    line.pose.orientation.w = 1.0
    line.scale.x = 0.02
    joints = Marker(header=header, ns=COLLISION_NS, id=1, type=Marker.SPHERE_LIST,
                    action=Marker.ADD, points=points, color=red)
    joints.pose.orientation.w = 1.0
    joints.scale.x = joints.scale.y = joints.scale.z = 0.04
    label = Marker(header=header, ns=COLLISION_NS, id=2, type=Marker.TEXT_VIEW_FACING,
                   action=Marker.ADD, text=text, color=red)
    tip = link_points[-1]
    label.pose = conversions.se3_to_pose(pin.SE3(np.eye(3), np.asarray(tip) + [0, 0, 0.08]))
    label.scale.z = 0.04
    return [line, joints, label]


class CollisionObjects:
    """The ``~/collision_objects`` subscription of a node and the scene it keeps.

    :param node: the ``rclpy`` node.
    :param planner: its :class:`~cp_ptp_planner.core.planner.Planner` (the objects file's
        obstacles are already set there).
    :param base_frame: the base frame.
    :param status: ``status(level, event, message, values)`` publishing on ``~/status``.
    :param markers_pub: the ``~/markers`` publisher.
    :param callback_group: for the subscription.
    """

    def __init__(self, node, planner, base_frame, status, markers_pub, callback_group=None):
        self._node = node
        self._planner = planner
        self._base_frame = base_frame
        self._status = status
        self._markers_pub = markers_pub
        self._shown = 0
        self.scene = {o.name: o for o in planner.obstacles}
        qos = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.subscription = node.create_subscription(
            MarkerArray, '~/collision_objects', self._on_markers, qos,
            callback_group=callback_group)

    def _on_markers(self, msg):
        topic = self._node.resolve_topic_name('~/collision_objects')
        try:
            scene = apply_marker_array(self.scene, msg, self._base_frame)
        except InvalidInputError as err:
            self._status('WARN', 'collision_objects',
                         f'refused {topic} message (the obstacles are unchanged): {err}',
                         {'obstacles': len(self.scene), 'reason': str(err)})
            return
        self.scene = scene
        self._planner.set_obstacles([scene[name] for name in sorted(scene)])
        names = ', '.join(sorted(scene)) or 'none'
        self._status('OK', 'collision_objects',
                     f'{len(scene)} obstacle(s) from {topic}: {names}',
                     {'obstacles': len(scene), 'names': names})
        self.publish()

    def markers(self):
        """Return the obstacle markers to add to a ``~/markers`` message."""
        obstacles = [self.scene[name] for name in sorted(self.scene)]
        out = obstacle_markers(obstacles, self._base_frame, self._shown,
                               self._planner.settings.collision.padding)
        self._shown = len(obstacles)
        return out

    def publish(self):
        """Publish the obstacles on ``~/markers``."""
        self._markers_pub.publish(MarkerArray(markers=self.markers()))

    def show_collision(self, error):
        """Publish the colliding configuration of a rejected plan on ``~/markers``.

        :param error: the :class:`~cp_ptp_planner.core.errors.CollisionError`.
        """
        if error.q is None:
            return
        text = ' - '.join(error.pair or ())
        points = self._planner.link_points(error.q)
        self._markers_pub.publish(MarkerArray(
            markers=collision_markers(points, self._base_frame, text) + self.markers()))
