"""
Collisions of the arm along a joint path, before any motion: itself, the table, keep-out boxes.

Geometry: the collision geometry of the arm's URDF, default example-robot-data's
``panda.urdf`` (the same file, joints and locked, closed fingers as
:class:`~sclerp_mpc_ros.core.kinematics.ArmKinematics`): for the Panda one convex mesh per
link ``panda_link0..7`` and ``panda_hand`` (used as their convex hulls, which they are), four
boxes per finger. In the base frame (the root link, ``panda_link0``) two obstacles:

* the table, the solid ``z <= table_height`` (a 20 m x 20 m x 1 m box with its top face at
  ``z = table_height``), paired with every link but the base link and the link of the first
  joint (``panda_link0`` and ``panda_link1``), which stand on it;
* each keep-out box ``(x_min, y_min, z_min, x_max, y_max, z_max)``, paired with every link.

Self-collision pairs: every pair of geometries on different joints, less the pairs the arm's
SRDF (``../srdf/<name>.srdf`` beside ``<name>.urdf``: example-robot-data's ``panda.srdf``,
MoveIt's setup) disables as adjacent or never in
contact. A configuration collides when the shapes of an active pair intersect (coal's GJK on
the convex shapes: distance <= 0); ``pin.computeCollisions`` tests every pair.
"""
from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from sclerp_mpc_ros.core.feasibility import InfeasiblePathError, JointPath
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_NAMES
from sclerp_mpc_ros.core.kinematics import panda_urdf_path
from sclerp_mpc_ros.core.screw_path import GeometricPath

TABLE = 'table'
"""Name of the table's geometry."""
TABLE_SIZE = (20.0, 20.0, 1.0)
"""Size [m] of the table box (x, y, thickness): the half-space under the table, for the arm."""


def srdf_path(urdf_path: Path | None = None) -> Path:
    """Return the SRDF ``../srdf/<name>.srdf`` of a URDF ``<description>/urdf/<name>.urdf``."""
    urdf = Path(urdf_path) if urdf_path is not None else panda_urdf_path()
    path = urdf.parents[1] / 'srdf' / f'{urdf.stem}.srdf'
    if not path.is_file():
        raise FileNotFoundError(f'the SRDF {path} (disabled collision pairs) is missing')
    return path


def _on_the_table(model: pin.Model) -> frozenset[str]:
    """Links mounted on the table, never paired with it: the base link and the first joint's."""
    return frozenset(frame.name for frame in model.frames
                     if frame.type == pin.FrameType.BODY and frame.parentJoint in (0, 1))


def box_placement(box: Sequence[float]) -> tuple[pin.SE3, np.ndarray]:
    """Centre placement (base frame) and size [m] of ``(x_min, y_min, z_min, x_max, ...)``."""
    box = np.asarray(box, dtype=float)
    return pin.SE3(np.eye(3), 0.5 * (box[:3] + box[3:])), box[3:] - box[:3]


class ArmCollision:
    """
    The arm's collision model: self-collision, a table and keep-out boxes.

    Parameters
    ----------
    urdf_path
        The URDF (default example-robot-data's ``panda.urdf``); ``package://`` meshes are
        resolved from the ``share`` directory four levels above it (as example-robot-data's);
        the SRDF is beside it (:func:`srdf_path`).
    joint_names
        The seven arm joints (the others, the fingers, are locked closed).
    table_height
        Top of the table, ``z`` [m] in ``panda_link0`` (0: the plane the arm is mounted on).
    keep_out_boxes
        Boxes ``(x_min, y_min, z_min, x_max, y_max, z_max)`` [m] no link may enter.

    """

    def __init__(self, urdf_path: Path | None = None, table_height: float = 0.0,
                 keep_out_boxes: Sequence[Sequence[float]] = (),
                 joint_names: Sequence[str] = PANDA_JOINT_NAMES) -> None:
        joint_names = tuple(joint_names)
        urdf = Path(urdf_path) if urdf_path is not None else panda_urdf_path()
        full = pin.buildModelFromUrdf(str(urdf))
        # package://example-robot-data/robots/... from share/example-robot-data/robots/...
        share = urdf.parents[4] if len(urdf.parents) > 4 else urdf.parent
        geometry = pin.buildGeomFromUrdf(full, str(urdf), pin.GeometryType.COLLISION,
                                         package_dirs=[str(share)])
        for item in geometry.geometryObjects:
            if isinstance(item.geometry, coal.BVHModelBase):   # a mesh: its convex hull
                item.geometry.buildConvexRepresentation(False)
                item.geometry = item.geometry.convex
        lock = [full.getJointId(name) for name in full.names[1:]
                if name not in joint_names]   # the fingers, closed as in kinematics
        model, geometry = pin.buildReducedModel(full, geometry, lock, pin.neutral(full))
        if tuple(model.names[1:]) != joint_names:
            raise ValueError(f'unexpected joints {list(model.names[1:])} in {urdf}')
        geometry.addAllCollisionPairs()
        pin.removeCollisionPairs(model, geometry, str(srdf_path(urdf)))
        links = list(range(len(geometry.geometryObjects)))
        self._link_names = [model.frames[item.parentFrame].name
                            for item in geometry.geometryObjects]
        table_top = pin.SE3(np.eye(3), np.array([0.0, 0.0, table_height - 0.5 * TABLE_SIZE[2]]))
        obstacles = [(TABLE, table_top, np.array(TABLE_SIZE), _on_the_table(model))]
        for k, box in enumerate(keep_out_boxes):
            obstacles.append((f'keep-out box {k}', *box_placement(box), frozenset()))
        for name, placement, size, exempt in obstacles:
            index = geometry.addGeometryObject(
                pin.GeometryObject(name, 0, 0, placement, coal.Box(*size)))
            self._link_names.append(name)
            for link in links:
                if self._link_names[link] not in exempt:
                    geometry.addCollisionPair(pin.CollisionPair(link, index))
        self._model = model
        self._geometry = geometry
        self._pairs = tuple((self._link_names[p.first], self._link_names[p.second])
                            for p in geometry.collisionPairs)
        self.table_height = float(table_height)
        self.keep_out_boxes = tuple(tuple(float(v) for v in box) for box in keep_out_boxes)

    @property
    def model(self) -> pin.Model:
        """Return the reduced Pinocchio model of the seven arm joints."""
        return self._model

    @property
    def geometry(self) -> pin.GeometryModel:
        """Return the geometry model: the links' shapes, then the obstacles, and the pairs."""
        return self._geometry

    @property
    def pairs(self) -> tuple[tuple[str, str], ...]:
        """Return the checked pairs, as link (or obstacle) names, in Pinocchio's order."""
        return self._pairs

    def _data(self) -> tuple[pin.Data, pin.GeometryData]:
        """Fresh data (a check may run on any thread: nothing mutable is shared)."""
        return self._model.createData(), pin.GeometryData(self._geometry)

    def colliding_pairs(self, q) -> list[tuple[str, str]]:
        """Return every pair of links or obstacles whose shapes intersect at ``q`` (7,) [rad]."""
        data, geometry_data = self._data()
        pin.computeCollisions(self._model, data, self._geometry, geometry_data,
                              np.asarray(q, dtype=float), False)
        return [pair for pair, result in zip(self.pairs, geometry_data.collisionResults)
                if result.isCollision()]

    def distances(self, q) -> np.ndarray:
        """Return the distance [m] of each pair of :attr:`pairs` at ``q`` (<= 0: in contact)."""
        data, geometry_data = self._data()
        pin.computeDistances(self._model, data, self._geometry, geometry_data,
                             np.asarray(q, dtype=float))
        return np.array([result.min_distance for result in geometry_data.distanceResults])

    def first_collision(self, q_path) -> tuple[int, tuple[str, str]] | None:
        """
        Return ``(sample, pair)`` of the first colliding sample of ``q_path`` (n, 7), or None.

        Every sample is tested (``pin.computeCollisions``, stopping at the first colliding
        pair of a sample): about 20 us a sample.
        """
        data, geometry_data = self._data()
        model, geometry = self._model, self._geometry
        for j, q in enumerate(np.asarray(q_path, dtype=float)):
            if pin.computeCollisions(model, data, geometry, geometry_data, q, True):
                k = next(k for k, result in enumerate(geometry_data.collisionResults)
                         if result.isCollision())
                return j, self.pairs[k]
        return None

    def check_joint_path(self, path: GeometricPath, joints: JointPath) -> None:
        """
        Raise :class:`InfeasiblePathError` at the first sample of ``joints`` in collision.

        The message names the keypoint, the path sample and ``s``, and the pair: two links
        (self-collision), a link and the table (with its height), or a link and a keep-out box.
        """
        found = self.first_collision(joints.q)
        if found is None:
            return
        j, (first, second) = found
        segment = path.segment_of(float(joints.s[j]))
        where = (f'keypoint {segment.keypoint} ({"long" if segment.long_way else "short"} '
                 f'screw, path sample {j} of {len(joints.s)}, s = {joints.s[j]:.3f} s)')
        if second == TABLE:
            what = f'{first} would hit the table (z <= {self.table_height:.3f} m)'
        elif second.startswith('keep-out box'):
            box = self.keep_out_boxes[int(second.rsplit(' ', 1)[1])]
            what = f'{first} would enter {second} {list(box)}'
        else:
            what = f'{first} and {second} would collide (self-collision)'
        raise InfeasiblePathError(f'{where}: {what}', segment.keypoint, j, None,
                                  pair=(first, second))


@lru_cache(maxsize=8)
def collision_model(urdf_path: Path | None, joint_names: tuple[str, ...], table_height: float,
                    keep_out_boxes: tuple[tuple[float, ...], ...]) -> ArmCollision:
    """Return the (cached) :class:`ArmCollision` of these arguments: built once per cell."""
    return ArmCollision(urdf_path, table_height, keep_out_boxes, joint_names)
