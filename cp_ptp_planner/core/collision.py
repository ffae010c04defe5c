"""Collision checking: the robot against itself and against obstacles, with Pinocchio + coal.

The robot's collision geometry comes from its URDF (``<collision>`` elements, loaded with
``pinocchio.buildGeomFromUrdf``); pairs of links that its SRDF disables (neighbours that
always touch, links that can never meet) are never checked
(``pinocchio.removeCollisionPairs``). Every mesh is replaced by its convex hull (coal's
qhull): a hull contains its mesh, so a motion found free is free for the mesh too, and the
convex shapes give coal fast exact distances (GJK/EPA) instead of triangle-by-triangle ones.

Obstacles are boxes, spheres and cylinders in the robot's base frame
(:class:`Obstacle`). A :class:`CollisionScene` holds the robot geometry with a set of
obstacles grown by a padding, answers :meth:`~CollisionScene.collisions` and
:meth:`~CollisionScene.distance` for one configuration, and checks whole motions
(:meth:`~CollisionScene.check_motion`): at every sample and at extra configurations between
the samples, so that no point of the robot moves more than ``max_step`` from one checked
configuration to the next. The bound for that uses the joint speeds and the link extents:
a point of link ``i`` at most ``r_ji`` away from the axis of joint ``j`` moves at most
``sum_j r_ji * |dq_j|`` when the joints move by ``dq``; between two samples ``dt`` apart
each joint moves at most ``dt * (max(|qd_k|, |qd_k+1|) + a_max * dt / 2)`` (its velocity
cannot leave the two sample velocities by more than the acceleration limit allows). Far from
contact, distance certificates replace most of those checks: the exact distance of every
pair at one sample, against how much the joint motion after it can shrink each pair's
distance, proves a whole stretch of the motion free (:meth:`CollisionScene.check_motion`).

Links fixed to the world (the base) are not checked against obstacles: no motion changes
whether they touch (the table the arm stands on touches its base plate).

A scene owns its Pinocchio ``Data`` and coal buffers: use one per thread.
"""

from dataclasses import dataclass, field
import math
import os
import pathlib
import sys

import coal
import numpy as np
import pinocchio as pin
import yaml

from cp_ptp_planner.core.errors import CollisionError, InvalidInputError

__all__ = ['Obstacle', 'SHAPES', 'CollisionScene', 'RobotGeometry', 'load_robot_geometry',
           'obstacles_from_data', 'load_obstacles', 'find_objects_file', 'DEFAULT_MAX_STEP']

#: Obstacle shapes and the meaning of their ``size``.
SHAPES = {'box': ('x', 'y', 'z'), 'sphere': ('radius',), 'cylinder': ('radius', 'length')}
#: Default largest motion of a robot point between two checked configurations, m.
DEFAULT_MAX_STEP = 0.005
#: After a contact, how many configurations on the deepest overlap is looked for.
_DEPTH_SCAN = 400
#: A distance certificate keeps this much (m) of every pair's distance in reserve (far above
#: the tolerance of coal's GJK distances).
CERTIFICATE_RESERVE = 1e-4
#: Samples after a certificate that covered fewer than :data:`_SHORT_CERTIFICATE` samples
#: are checked one by one (near contact, distances would be computed for little gain).
_PLAIN_RUN = 16
_SHORT_CERTIFICATE = 4
#: A certificate looks at most this many samples ahead (then a new one starts there).
_CERTIFICATE_WINDOW = 256


def _identity():
    return pin.SE3.Identity()


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle in the robot's base frame.

    :param name: unique name, used in messages (``"obstacle 'table'"``).
    :param shape: ``'box'`` (size: full lengths x, y, z), ``'sphere'`` (size: radius) or
        ``'cylinder'`` (size: radius, length along its z axis), metres.
    :param size: the numbers above (a single number is taken for a sphere's radius).
    :param pose: ``pinocchio.SE3`` of the shape's centre in the base frame.
    :raises InvalidInputError: empty name, unknown shape, wrong count, non-positive or
        non-finite sizes, a pose that is not a finite rigid transform.
    """

    name: str
    shape: str
    size: tuple
    pose: pin.SE3 = field(default_factory=_identity)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise InvalidInputError(f'an obstacle needs a non-empty name, got {self.name!r}')
        if self.shape not in SHAPES:
            raise InvalidInputError(
                f'obstacle {self.name!r}: unknown shape {self.shape!r}; use one of '
                + ', '.join(repr(s) for s in SHAPES))
        try:
            size = tuple(float(v) for v in np.atleast_1d(np.asarray(self.size, dtype=float)))
        except (TypeError, ValueError):
            raise InvalidInputError(
                f'obstacle {self.name!r}: size must be numbers, got {self.size!r}') from None
        wanted = SHAPES[self.shape]
        if len(size) != len(wanted):
            raise InvalidInputError(
                f'obstacle {self.name!r}: a {self.shape} needs {len(wanted)} size value(s) '
                f'({", ".join(wanted)}, m), got {len(size)}')
        for label, value in zip(wanted, size):
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidInputError(
                    f'obstacle {self.name!r}: {label} = {value} must be a positive finite '
                    'number of metres')
        object.__setattr__(self, 'size', size)
        if not isinstance(self.pose, pin.SE3):
            raise InvalidInputError(
                f'obstacle {self.name!r}: pose must be a pinocchio.SE3, got '
                f'{type(self.pose).__name__}')
        R, p = self.pose.rotation, self.pose.translation
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
            raise InvalidInputError(f'obstacle {self.name!r}: pose contains NaN or Inf')
        if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0.0:
            raise InvalidInputError(
                f'obstacle {self.name!r}: pose rotation is not a rotation matrix; normalise '
                'the quaternion')
        object.__setattr__(self, 'pose', pin.SE3(R.copy(), p.copy()))

    def geometry(self, padding=0.0):
        """Build the coal shape, grown by ``padding`` on every side.

        :param padding: m, >= 0 (a box gets ``2 * padding`` longer edges, a sphere and a
            cylinder ``padding`` more radius, a cylinder ``2 * padding`` more length).
        :returns: a ``coal.Box``, ``coal.Sphere`` or ``coal.Cylinder``.
        """
        p = float(padding)
        if self.shape == 'box':
            x, y, z = self.size
            return coal.Box(x + 2 * p, y + 2 * p, z + 2 * p)
        if self.shape == 'sphere':
            return coal.Sphere(self.size[0] + p)
        radius, length = self.size
        return coal.Cylinder(radius + p, length + 2 * p)

    def bounding_radius(self, padding=0.0):
        """Radius of a sphere about the centre that holds the (padded) shape, m."""
        p = float(padding)
        if self.shape == 'box':
            return float(np.linalg.norm(np.asarray(self.size) / 2.0 + p))
        if self.shape == 'sphere':
            return self.size[0] + p
        return float(math.hypot(self.size[0] + p, self.size[1] / 2.0 + p))

    def to_data(self):
        """Plain data, as in an objects file (inverse of :func:`obstacles_from_data`).

        :returns: ``{'name', 'shape', 'size', 'position', 'orientation'}`` with the
            orientation a quaternion ``[x, y, z, w]``.
        """
        quat = pin.Quaternion(self.pose.rotation)
        return {'name': self.name, 'shape': self.shape, 'size': list(self.size),
                'position': [float(v) for v in self.pose.translation],
                'orientation': [float(quat.x), float(quat.y), float(quat.z), float(quat.w)]}


def obstacles_from_data(data, source='obstacles'):
    """Build obstacles from plain data (the parsed objects file).

    Accepted: a list of entries, or a mapping with key ``obstacles`` holding the list. Each
    entry: ``name``, ``shape``, ``size`` (list, or one number for a sphere), optional
    ``position`` ``[x, y, z]`` (m, default 0) and ``orientation`` quaternion ``[x, y, z, w]``
    (default identity; normalised here when within 1 % of unit length).

    :param data: the parsed YAML.
    :param source: where it came from, for messages.
    :returns: a list of :class:`Obstacle`.
    :raises InvalidInputError: naming the entry and what is wrong.
    """
    if isinstance(data, dict):
        data = data.get('obstacles')
    if data is None:
        return []
    if not isinstance(data, list):
        raise InvalidInputError(
            f'{source}: expected a list of obstacles (or a mapping with key "obstacles")')
    out, names = [], set()
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise InvalidInputError(f'{source}: entry {i} is not a mapping: {entry!r}')
        unknown = set(entry) - {'name', 'shape', 'size', 'position', 'orientation'}
        if unknown:
            raise InvalidInputError(
                f'{source}: entry {i} has unknown key(s) {sorted(unknown)}; use name, shape, '
                'size, position, orientation')
        name = entry.get('name', '')
        label = f'{source}: obstacle {i} ({name!r})'
        try:
            position = np.asarray(entry.get('position', [0.0, 0.0, 0.0]), dtype=float)
            quat = np.asarray(entry.get('orientation', [0.0, 0.0, 0.0, 1.0]), dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError(f'{label}: position and orientation must be numbers') \
                from None
        if position.shape != (3,) or quat.shape != (4,):
            raise InvalidInputError(
                f'{label}: position needs 3 numbers and orientation 4 (x, y, z, w)')
        norm = float(np.linalg.norm(quat))
        if not (np.all(np.isfinite(quat)) and abs(norm - 1.0) <= 0.01):
            raise InvalidInputError(
                f'{label}: orientation {quat.tolist()} is not a unit quaternion [x, y, z, w]')
        rotation = pin.Quaternion(*(quat[[3, 0, 1, 2]] / norm)).toRotationMatrix()
        try:
            obstacle = Obstacle(name, entry.get('shape', ''), entry.get('size', ()),
                                pin.SE3(rotation, position))
        except InvalidInputError as err:
            raise InvalidInputError(f'{source}: {err}') from None
        if obstacle.name in names:
            raise InvalidInputError(f'{label}: the name is used twice; names must be unique')
        names.add(obstacle.name)
        out.append(obstacle)
    return out


def _config_dirs():
    here = pathlib.Path(__file__).resolve()
    yield here.parents[2] / 'config'
    yield pathlib.Path(sys.prefix) / 'share' / 'cp_ptp_planner' / 'config'
    try:
        from ament_index_python.packages import get_package_share_directory
        yield pathlib.Path(get_package_share_directory('cp_ptp_planner')) / 'config'
    except (ImportError, LookupError, OSError, ValueError):
        return  # ament_index missing, AMENT_PREFIX_PATH unset or package not registered


def find_objects_file(path):
    """Resolve an objects file name.

    As given (absolute, or relative to the current directory), else in the package's
    ``config`` directory (source checkout, venv ``share``, or the colcon install), so
    ``ur5_obstacles.yaml`` works from anywhere.

    :param path: file name or path.
    :returns: a ``pathlib.Path`` of an existing file.
    :raises InvalidInputError: when none exists (the message lists where it looked).
    """
    given = pathlib.Path(os.path.expanduser(str(path)))
    candidates = [given]
    if not given.is_absolute():
        candidates += [d / given for d in _config_dirs()]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise InvalidInputError(
        f'obstacles file {str(path)!r} not found; looked in: '
        + ', '.join(str(c) for c in candidates))


def load_obstacles(path):
    """Read an objects file (YAML; see :func:`obstacles_from_data` for the format).

    :param path: the file.
    :returns: a list of :class:`Obstacle`.
    :raises InvalidInputError: a missing or unreadable file, or a bad entry.
    """
    path = pathlib.Path(path)
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except (OSError, yaml.YAMLError) as exc:
        raise InvalidInputError(f'cannot read the obstacles file {path}: {exc}') from None
    return obstacles_from_data(data, str(path))


# ----------------------------------------------------------------- robot geometry


@dataclass
class RobotGeometry:
    """The collision geometry of a robot model (what :func:`load_robot_geometry` returns).

    :ivar model: a ``pinocchio.GeometryModel`` with the self-collision pairs to check, or
        ``None`` when the robot has no usable collision geometry.
    :ivar note: why there is none (``''`` when there is).
    :ivar srdf_path: the SRDF whose disabled pairs were removed, or ``None``.
    """

    model: object
    note: str = ''
    srdf_path: str = None


def _package_dirs(urdf_path):
    dirs = []
    here = pathlib.Path(urdf_path).resolve().parent
    for _ in range(4):
        dirs.append(str(here))
        here = here.parent
    try:
        import example_robot_data
        # Its meshes are 'package://example-robot-data/robots/...': the share directory.
        robots = example_robot_data.getModelPath('ur_description/urdf/ur5_robot.urdf')
        dirs.append(os.path.dirname(os.path.dirname(os.path.normpath(robots))))
    except (ImportError, OSError):  # pragma: no cover - example-robot-data is a dependency
        pass
    return dirs


def load_robot_geometry(model, urdf_path, srdf_path=None):
    """Load the collision geometry of a (reduced) Pinocchio model from its URDF.

    Meshes become their convex hulls; with an SRDF, its ``disable_collisions`` pairs are
    removed from the self-collision pairs (all pairs of different links otherwise, except
    links on the same joint).

    :param model: the ``pinocchio.Model`` (its link frames name the geometry's parents).
    :param urdf_path: the URDF file.
    :param srdf_path: optional SRDF file.
    :returns: a :class:`RobotGeometry` (``model`` ``None`` with a ``note`` when the URDF
        has no ``<collision>`` elements or they cannot be loaded).
    """
    try:
        geom = pin.buildGeomFromUrdf(model, str(urdf_path), pin.GeometryType.COLLISION,
                                     package_dirs=_package_dirs(urdf_path))
    except (RuntimeError, ValueError, OSError) as exc:
        return RobotGeometry(None, f'its collision geometry could not be loaded from '
                             f'{urdf_path} ({exc})')
    if geom.ngeoms == 0:
        return RobotGeometry(None, f'{urdf_path} has no <collision> elements')
    for obj in geom.geometryObjects:
        shape = obj.geometry
        if isinstance(shape, coal.BVHModelBase):
            try:
                shape.buildConvexHull(False, 'Qt')
                obj.geometry = shape.convex
            except (RuntimeError, ValueError):  # pragma: no cover - degenerate mesh
                pass    # keep the mesh: slower, but exact
    geom.addAllCollisionPairs()
    # Geometries on the same joint move together: their contact never changes.
    for k in reversed(range(len(geom.collisionPairs))):
        pair = geom.collisionPairs[k]
        if geom.geometryObjects[pair.first].parentJoint == \
                geom.geometryObjects[pair.second].parentJoint:
            geom.removeCollisionPair(pair)
    used_srdf = None
    if srdf_path is not None:
        if not os.path.isfile(srdf_path):
            return RobotGeometry(None, f'the SRDF {srdf_path} does not exist')
        try:
            pin.removeCollisionPairs(model, geom, str(srdf_path))
        except (RuntimeError, ValueError) as exc:
            return RobotGeometry(None, f'the SRDF {srdf_path} cannot be read ({exc})')
        used_srdf = str(srdf_path)
    return RobotGeometry(geom, '', used_srdf)


def _shape_radius(shape):
    """Radius of a sphere about the shape's origin that holds it, m."""
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide))
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, (coal.Cylinder, coal.Capsule, coal.Cone)):
        extra = shape.radius if isinstance(shape, coal.Capsule) else 0.0
        return float(math.hypot(shape.radius, shape.halfLength + extra) + extra)
    shape.computeLocalAABB()
    corner = np.maximum(np.abs(shape.aabb_local.min_), np.abs(shape.aabb_local.max_))
    return float(np.linalg.norm(corner))


# ----------------------------------------------------------------- the scene


class CollisionScene:
    """A robot's collision geometry with obstacles, for one thread.

    :param robot: a :class:`~cp_ptp_planner.core.kinematics.RobotModel` with collision
        geometry (``robot.collision_geometry.model`` not ``None``).
    :param obstacles: :class:`Obstacle` list (names must be unique).
    :param padding: m, >= 0; obstacles are grown by it (not the robot's own links).
    :raises InvalidInputError: duplicate obstacle names, a negative padding, a robot without
        collision geometry.
    """

    def __init__(self, robot, obstacles=(), padding=0.0):
        geometry = robot.collision_geometry
        if geometry.model is None:
            raise InvalidInputError(
                f'robot {robot.name} has no collision geometry: {geometry.note}')
        padding = float(padding)
        if not (math.isfinite(padding) and padding >= 0.0):
            raise InvalidInputError(f'padding must be a finite number >= 0 m, got {padding}')
        obstacles = list(obstacles)
        names = [o.name for o in obstacles]
        for o in obstacles:
            if not isinstance(o, Obstacle):
                raise InvalidInputError(f'obstacles must be Obstacle objects, got {o!r}')
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise InvalidInputError(f'obstacle name(s) used more than once: {duplicates}')
        self.robot = robot
        self.obstacles = tuple(obstacles)
        self.padding = padding
        self.model = robot.model
        self.data = self.model.createData()
        geom = geometry.model.copy()
        self.n_robot = geom.ngeoms
        self.self_pairs = len(geom.collisionPairs)
        self.names = [self.model.frames[o.parentFrame].name for o in geom.geometryObjects]
        moving = [k for k, o in enumerate(geom.geometryObjects) if o.parentJoint != 0]
        oMb = robot.base_placement
        for obstacle in obstacles:
            obj = pin.GeometryObject(f'obstacle:{obstacle.name}', 0, 0,
                                     oMb * obstacle.pose, obstacle.geometry(padding))
            gid = geom.addGeometryObject(obj)
            self.names.append(obstacle.name)
            for k in moving:
                geom.addCollisionPair(pin.CollisionPair(k, gid))
        self.geometry_model = geom
        self.geometry_data = geom.createData()
        self._broadphase = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(
            self.model, geom, self.geometry_data)
        self._levers = self._lever_arms()
        self._pair_levers = self._relative_levers()

    # ----------------------------------------------------------------- set-up

    def _lever_arms(self):
        """Bound how far a point of each geometry can be from each joint's origin.

        :returns: ``(n_joints, n_robot_geometries)``, m; 1 for a prismatic joint, 0 for
            joints that do not move the geometry.
        """
        model, geom = self.model, self.geometry_model
        n = model.nq
        levers = np.zeros((n, self.n_robot))
        revolute = [model.joints[j].shortname().startswith('JointModelR')
                    for j in range(1, model.njoints)]
        for g in range(self.n_robot):
            obj = geom.geometryObjects[g]
            reach = float(np.linalg.norm(obj.placement.translation)) + \
                _shape_radius(obj.geometry)
            j = obj.parentJoint
            # Walk from the geometry's joint to the root, adding each joint's offset.
            while j > 0:
                levers[model.joints[j].idx_q, g] = reach if revolute[j - 1] else 1.0
                reach += float(np.linalg.norm(model.jointPlacements[j].translation))
                j = model.parents[j]
        return levers

    def _relative_levers(self):
        """Per checked pair, the lever arms of the joints that move one of its two shapes.

        A joint that moves both shapes of a pair (a common ancestor) moves them rigidly
        together: it never changes their distance. The distance of a pair ``(a, b)`` can
        therefore shrink by at most ``sum_j r_ja |dq_j|`` over the joints moving ``a`` but
        not ``b`` plus ``sum_j r_jb |dq_j|`` over those moving ``b`` but not ``a`` (an
        obstacle moves with no joint).

        :returns: ``(pairs, n_joints)``, m.
        """
        levers = self._levers
        n_geoms = levers.shape[1]
        rows = []
        for pair in self.geometry_model.collisionPairs:
            la = levers[:, pair.first]
            lb = levers[:, pair.second] if pair.second < n_geoms else np.zeros_like(la)
            ma, mb = la > 0.0, lb > 0.0
            rows.append(np.where(ma & ~mb, la, 0.0) + np.where(mb & ~ma, lb, 0.0))
        return np.array(rows).reshape(-1, levers.shape[0])

    def names_of(self, pair_index):
        """``(name_a, name_b)`` of a collision pair: link names, then obstacle names."""
        pair = self.geometry_model.collisionPairs[pair_index]
        return self.names[pair.first], self.names[pair.second]

    def is_obstacle_pair(self, pair_index):
        """Tell whether a collision pair is link against obstacle (not self-collision)."""
        return self.geometry_model.collisionPairs[pair_index].second >= self.n_robot

    # ----------------------------------------------------------------- one configuration

    def in_collision(self, q):
        """Tell whether ``q`` touches anything (broad phase first, then exact).

        :param q: ``(n,)`` configuration.
        :returns: ``True`` when some checked pair is in contact.
        """
        return bool(pin.computeCollisions(self.model, self.data, self._broadphase,
                                          np.asarray(q, dtype=float), True))

    def contacts(self, q):
        """Every checked pair in contact at ``q``, deepest first.

        :param q: ``(n,)`` configuration.
        :returns: list of ``(name_a, name_b, penetration m, is_obstacle)``.
        """
        model, data = self.model, self.data
        geom, gdata = self.geometry_model, self.geometry_data
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(model, data, geom, gdata)
        out = []
        for k in range(len(geom.collisionPairs)):
            if pin.computeCollision(geom, gdata, k):
                depth = max(-pin.computeDistance(geom, gdata, k).min_distance, 0.0)
                out.append((*self.names_of(k), depth, self.is_obstacle_pair(k)))
        out.sort(key=lambda c: -c[2])
        return out

    def collisions(self, q):
        """Colliding pairs at ``q`` as ``(name_a, name_b)`` tuples (empty when free).

        :param q: ``(n,)`` configuration.
        :returns: list of tuples, deepest contact first, each pair once (a link made of
            several shapes is named once).
        """
        out = []
        for a, b, _, _ in self.contacts(q):
            if (a, b) not in out:
                out.append((a, b))
        return out

    def distance(self, q, which='all'):
        """Smallest distance between checked pairs at ``q``, m (negative: penetration).

        :param q: ``(n,)`` configuration.
        :param which: ``'all'``, ``'self'`` (link pairs) or ``'obstacles'`` (link against
            obstacle, padding included).
        :returns: a float; ``inf`` when no such pair is checked.
        :raises InvalidInputError: unknown ``which``.
        """
        if which not in ('all', 'self', 'obstacles'):
            raise InvalidInputError(f"which must be 'all', 'self' or 'obstacles', got {which!r}")
        geom, gdata = self.geometry_model, self.geometry_data
        pin.computeDistances(self.model, self.data, geom, gdata, np.asarray(q, dtype=float))
        best = math.inf
        for k, result in enumerate(gdata.distanceResults):
            obstacle = self.is_obstacle_pair(k)
            if which == 'all' or (which == 'obstacles') == obstacle:
                best = min(best, float(result.min_distance))
        return best

    # ----------------------------------------------------------------- motions

    def check_times(self, times, q, qd, max_acceleration, max_step):
        """Pick the times to check between the samples.

        Enough that no robot point moves more than ``max_step`` from one checked
        configuration to the next.

        :param times: ``(N,)`` sample times.
        :param q: ``(N, n)`` positions (unused but for the shape).
        :param qd: ``(N, n)`` velocities at the samples.
        :param max_acceleration: ``(n,)`` joint acceleration limits.
        :param max_step: m, > 0.
        :returns: ``(M,)`` extra times (strictly between samples), sorted.
        """
        if times.size < 2:
            return np.zeros(0)
        dt = np.diff(times)
        speed = np.maximum(np.abs(qd[:-1]), np.abs(qd[1:])) + \
            np.asarray(max_acceleration) * dt[:, None] / 2.0
        travel = np.max((speed * dt[:, None]) @ self._levers, axis=1)
        pieces = np.maximum(np.ceil(travel / max_step - 1e-9), 1).astype(int)
        extra = []
        for k in np.flatnonzero(pieces > 1):
            m = pieces[k]
            extra.append(times[k] + dt[k] * np.arange(1, m) / m)
        return np.concatenate(extra) if extra else np.zeros(0)

    def pair_distances(self, q):
        """Distance of every checked pair at ``q``, m (padding included; negative: overlap).

        :param q: ``(n,)`` configuration.
        :returns: ``(pairs,)`` in the order of the geometry model's collision pairs.
        """
        pin.computeDistances(self.model, self.data, self.geometry_model, self.geometry_data,
                             np.asarray(q, dtype=float))
        return np.array([r.min_distance for r in self.geometry_data.distanceResults])

    def approach_bounds(self, times, qd, max_acceleration):
        """How much each checked pair's distance can shrink between consecutive samples.

        Joint ``j`` moves at most ``dt * (max(|qd_k|, |qd_k+1|) + a_max dt / 2)`` between
        two samples (the bound of :meth:`check_times`); a pair's distance shrinks by at
        most the lever arms of the joints that move one of its shapes but not the other
        times those amounts (:meth:`_relative_levers`).

        :returns: ``(N - 1, pairs)``, m.
        """
        dt = np.diff(times)
        speed = np.maximum(np.abs(qd[:-1]), np.abs(qd[1:])) + \
            np.asarray(max_acceleration) * dt[:, None] / 2.0
        return (speed * dt[:, None]) @ self._pair_levers.T

    def check_motion(self, kind, trajectory, times, q, qd, max_acceleration, max_step):
        """Check a planned motion at every sample and between them; raise on a contact.

        Where the robot is far from contact, a distance certificate covers many samples at
        once: at a sample ``i`` the distance ``d_p`` of every checked pair ``p`` is
        computed; while the bounds of :meth:`approach_bounds` summed from ``i`` to a later
        sample stay below ``d_p`` (minus :data:`CERTIFICATE_RESERVE`) for every pair, no
        pair can have come into contact at any configuration of the motion in between,
        samples and everything between them.
        The next certificate starts at the last sample covered. Where a certificate covers
        fewer than a few samples (near contact), the samples are checked one by one with
        the extra configurations of :meth:`check_times`, as without certificates; a
        contact is always found and reported by that check.

        :param kind: motion type for the message (``'lin'``, ``'ptp'``, ...).
        :param trajectory: the joint trajectory (``sample(t)``), for the extra times.
        :param times: ``(N,)`` sample times.
        :param q: ``(N, n)`` positions at ``times``.
        :param qd: ``(N, n)`` velocities at ``times``.
        :param max_acceleration: ``(n,)`` joint acceleration limits (for the bound).
        :param max_step: m, > 0.
        :returns: the number of configurations checked (distances and contact checks).
        :raises CollisionError: the first contact in time, with the pair, the time and the
            penetration.
        """
        n = times.size
        if n < 2 or self._pair_levers.shape[0] == 0:
            return self._check_samples(kind, trajectory, times, q, qd, max_acceleration,
                                       max_step)
        cum = np.concatenate((np.zeros((1, self._pair_levers.shape[0])),
                              np.cumsum(self.approach_bounds(times, qd, max_acceleration),
                                        axis=0)))
        checked, i = 0, 0
        while i < n - 1:
            d = self.pair_distances(q[i]) - CERTIFICATE_RESERVE
            checked += 1
            covered = 0
            if d.min() > 0.0:
                end = min(n, i + 1 + _CERTIFICATE_WINDOW)
                inside = np.all(cum[i + 1:end] - cum[i] < d, axis=1)
                covered = int(np.argmin(inside)) if not inside.all() else inside.size
            i += covered
            if covered < _SHORT_CERTIFICATE and i < n - 1:
                j = min(i + _PLAIN_RUN, n - 1)
                checked += self._check_samples(kind, trajectory, times[i:j + 1],
                                               q[i:j + 1], qd[i:j + 1], max_acceleration,
                                               max_step)
                i = j
        return checked

    def _check_samples(self, kind, trajectory, times, q, qd, max_acceleration, max_step):
        """Check each sample and the extra configurations between them (no certificate).

        :returns: the number of configurations checked.
        :raises CollisionError: at the first contact.
        """
        extra = self.check_times(times, q, qd, max_acceleration, max_step)
        if extra.size:
            q_extra = np.asarray(trajectory.sample(extra)[0], dtype=float).reshape(
                extra.size, -1)
            all_t = np.concatenate([times, extra])
            all_q = np.vstack([q, q_extra])
            order = np.argsort(all_t, kind='stable')
            all_t, all_q = all_t[order], all_q[order]
        else:
            all_t, all_q = times, q
        collide, model, data, bp = pin.computeCollisions, self.model, self.data, \
            self._broadphase
        for k in range(all_t.size):
            if collide(model, data, bp, all_q[k], True):
                self._raise(kind, all_t, all_q, k)
        return int(all_t.size)

    def _raise(self, kind, times, qs, k):
        """Raise for the first contact, at ``k``.

        The penetration reported is the deepest of that pair while the contact lasts (at
        most :data:`_DEPTH_SCAN` configurations on).
        """
        found = self.contacts(qs[k])
        if not found:  # pragma: no cover - the broad phase and the pairs agree
            found = [('?', '?', 0.0, False)]
        a, b, depth, obstacle = found[0]
        deepest = k
        for j in range(k + 1, min(k + 1 + _DEPTH_SCAN, times.size)):
            pairs = {(c[0], c[1]): c[2] for c in self.contacts(qs[j])}
            if (a, b) not in pairs:
                break
            if pairs[(a, b)] > depth:
                depth, deepest = pairs[(a, b)], j
        t, q = float(times[k]), qs[deepest]
        depth_mm = depth * 1000.0
        if obstacle:
            what = (f"link '{a}' would touch obstacle '{b}' (penetration {depth_mm:.1f} mm, "
                    f'its padding of {self.padding * 1000:g} mm included)')
            hint = ('move or remove the obstacle, choose another goal or path, or lower '
                    'collision.padding')
        else:
            what = (f"link '{a}' would touch link '{b}' (self-collision, penetration "
                    f'{depth_mm:.1f} mm)')
            hint = 'choose another goal or path (a PTP moves the joints differently)'
        if k == 0:
            message = (f'{kind}: the start configuration is already in collision: {what}; '
                       'move the obstacle away, or set collision.enabled false to move out')
        else:
            message = f'{kind}: at t = {t:.3g} s {what}; {hint}'
        raise CollisionError(message, pair=(a, b), time=t, penetration=depth, q=q.copy())

    # ----------------------------------------------------------------- certificates

    def certificate(self, q):
        """Compute a distance certificate at ``q``: every pair's distance less the reserve.

        While ``levers @ |q' - q| < margins`` for every checked pair, no pair can touch at
        ``q'`` nor anywhere on the straight joint-space segment from ``q`` to ``q'``: along
        it joint ``j`` moves by ``|q'_j - q_j|`` once, and a pair's distance shrinks by at
        most its lever arms times those amounts (:meth:`_relative_levers`). The
        :data:`CERTIFICATE_RESERVE` kept back is far above the tolerance of coal's
        distances.

        :param q: ``(n,)`` configuration.
        :returns: ``(q copy, margins (pairs,), levers (pairs, n))``, contiguous float
            arrays; or ``None`` when some pair is within the reserve (or overlapping) at
            ``q``: then nothing is proven, not even ``q`` free.
        """
        q = np.array(q, dtype=float)
        margins = self.pair_distances(q) - CERTIFICATE_RESERVE
        if margins.size and not margins.min() > 0.0:
            return None
        return q, margins, np.ascontiguousarray(self._pair_levers, dtype=float)
