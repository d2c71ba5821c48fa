"""The object terms of the per-frame IK: hand primitives kept out of the object hulls, link groups pulled to
their contact points.

One MuJoCo collision pass per IK iteration (:class:`HandObjectDistances`) finds every pair of a hand
collision primitive and an object hull closer than the detection distance, with its signed distance ``d``
(multi-contact CCD off: one contact per pair, at the true distance), the witness point on the hand and the
normal. The rate of ``d`` is ``n . v(witness)``, so each pair gives a row ``J_d = n^T J_p`` of the
linearised distance ``d + J_d dq``. Three consumers read these rows:

* :class:`ObjectClearanceLimit` (a hard ``mink`` limit): a pair farther than the clearance ``d_min`` may
  close at most ``gain (d - d_min)`` in one step (mink's collision-avoidance rule), a pair at or below it
  may not get deeper. ``dq = 0`` always satisfies it, so it never makes the QP infeasible, whatever the
  joint and velocity limits demand.
* :class:`PenetrationTask` (a soft task): a pair below ``d_min`` is pushed out, residual ``d - d_min``,
  with a cost much larger than the tracking costs. Together with the limit: a hand that the moving object
  has swallowed is pushed out as fast as the velocity limits allow, and a hand outside stays outside.
* :class:`ContactTask`: where the contact annotation says link group ``l`` of hand ``h`` touches object
  ``o`` at the object-frame point ``y`` (on the surface), the distance ``s`` from ``y`` to the link's
  capsule surface is pulled below ``contact_tolerance``, residual ``max(s - tol, 0)``, Jacobian
  ``-n^T J_c`` (``c`` the closest point of the capsule axis, ``n`` from ``c`` to ``y``). Inside the dead
  band the term is zero: a link already touching the annotated point is left where it is.

mink's own :class:`mink.CollisionAvoidanceLimit` computes the same rows with one ``mj_geomDistance`` call
per pair, but it only forbids getting deeper; it never pushes a penetrating hand out, which the moving
objects of a clip require.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np
from mink.limits import Constraint

from contrack.retarget.object_model import ObjectModel


@dataclass(frozen=True)
class ContactTargets:
    """Where the robot link groups should touch the objects.

    Attributes:
        flags: (T, H, O, L) bool, link group ``l`` of hand ``h`` touches object ``o``.
        points: (T, H, O, L, 3) the contact point in the object frame (on the surface; any value where the
            flag is off).
    """

    flags: np.ndarray
    points: np.ndarray


class HandObjectDistances:
    """Signed distances and distance Jacobians of every close hand-primitive / object-hull pair.

    Args:
        om: the robot + objects model (hull ``margin`` = the detection distance).
    """

    def __init__(self, om: ObjectModel):
        self.model = om.model
        nv = self.model.nv
        robot = om.ids.collision_geom.reshape(-1)
        self.is_robot = np.zeros(self.model.ngeom, bool)
        self.is_robot[robot] = True
        self.slot = np.full(self.model.ngeom, -1)  # robot geom -> its index in collision_geom (H * 12)
        self.slot[robot] = np.arange(robot.size)
        self.object_of = np.full(self.model.ngeom, -1)  # hull geom -> its object
        for o, geoms in enumerate(om.hull_geoms):
            self.object_of[geoms] = o
        self.dist = np.zeros(0)
        self.rows = np.zeros((0, nv))
        self.geom = np.zeros(0, int)  # robot geom slot of each pair
        self.obj = np.zeros(0, int)  # object of each pair
        self.witness = np.zeros((0, 3))  # the hand's surface point of each pair (world)
        self.normal = np.zeros((0, 3))  # unit normal out of the object toward the hand (world)
        self._jac = np.zeros((3, nv))

    def update(self, data: mujoco.MjData) -> None:
        """Collide the current state (``data`` after ``mj_kinematics``) and rebuild the rows."""
        model = self.model
        mujoco.mj_collision(model, data)
        n = data.ncon
        if n == 0:
            self.dist, self.rows = np.zeros(0), np.zeros((0, model.nv))
            self.geom, self.obj = np.zeros(0, int), np.zeros(0, int)
            self.witness, self.normal = np.zeros((0, 3)), np.zeros((0, 3))
            return
        con = data.contact
        geoms = np.asarray(con.geom[:n])
        first = self.is_robot[geoms[:, 0]]
        keep = first ^ self.is_robot[geoms[:, 1]]  # exactly one side is the hand
        idx = np.flatnonzero(keep)
        dist = np.asarray(con.dist[:n])[idx]
        normal = np.asarray(con.frame[:n])[idx, :3]  # from geom 0 to geom 1
        pos = np.asarray(con.pos[:n])[idx]
        robot_first = first[idx]
        # the normal out of the object toward the hand, and the hand's witness point (its surface point)
        out = np.where(robot_first[:, None], -normal, normal)
        witness = pos - np.where(robot_first, 0.5, -0.5)[:, None] * dist[:, None] * normal
        robot_geom = np.where(robot_first, geoms[idx, 0], geoms[idx, 1])
        hull_geom = np.where(robot_first, geoms[idx, 1], geoms[idx, 0])
        rows = np.empty((idx.size, model.nv))
        for k, (g, p) in enumerate(zip(robot_geom, witness)):
            mujoco.mj_jac(model, data, self._jac, None, p, int(model.geom_bodyid[g]))
            rows[k] = out[k] @ self._jac
        self.dist, self.rows, self.geom, self.obj = dist, rows, self.slot[robot_geom], self.object_of[hull_geom]
        self.witness, self.normal = witness, out

    def deepest(self, num_slots: int) -> np.ndarray:
        """(num_slots,) the smallest signed distance per robot primitive (inf where none is close)."""
        out = np.full(num_slots, np.inf)
        np.minimum.at(out, self.geom, self.dist)
        return out


class ObjectClearanceLimit(mink.Limit):
    """Hard limit: close pairs approach the clearance at most geometrically and never get deeper."""

    def __init__(self, distances: HandObjectDistances, clearance: float, gain: float):
        self.distances = distances
        self.clearance = float(clearance)
        self.gain = float(gain)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> Constraint:
        del configuration, dt  # the rows were computed for this configuration by HandObjectDistances.update
        d = self.distances
        if d.dist.size == 0:
            return Constraint()
        h = np.where(d.dist > self.clearance, self.gain * (d.dist - self.clearance), 0.0)
        return Constraint(G=-d.rows, h=h)


class PenetrationTask(mink.Task):
    """Soft task: every pair closer than the clearance is pushed out, residual ``d - clearance``."""

    def __init__(self, distances: HandObjectDistances, clearance: float, cost: float):
        super().__init__(cost=np.zeros(0), gain=1.0, lm_damping=0.0)
        self.distances = distances
        self.clearance = float(clearance)
        self.weight = float(cost)

    def _active(self) -> np.ndarray:
        return np.flatnonzero(self.distances.dist < self.clearance)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return self.distances.dist[self._active()] - self.clearance

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        return self.distances.rows[self._active()]

    def compute_qp_residual(self, configuration: mink.Configuration) -> tuple[np.ndarray, np.ndarray, float]:
        active = self._active()
        error = self.distances.dist[active] - self.clearance
        return self.weight * self.distances.rows[active], -self.weight * error, 0.0

    def value(self) -> float:
        """The task's part of the objective, ``sum (cost e)^2``."""
        e = np.minimum(self.distances.dist - self.clearance, 0.0)
        return float(self.weight**2 * (e @ e))


CONTACT_MODES: tuple[str, ...] = ("point", "surface")


class ContactTask(mink.Task):
    """Soft task: pull each annotated link group's capsule to within ``tolerance`` of its contact.

    Args:
        model: the robot + objects model.
        geoms: (H, L) capsule geom id of each link group.
        cost: weight per metre.
        tolerance: dead band (m): no pull while the capsule surface is this close.
        mode: ``"point"``: toward the annotated object-frame point (human data: the human touched there);
            ``"surface"``: toward the nearest surface of the annotated object, when the link is within the
            detection distance of it (``refine``: keep a contact the given motion nearly has, without
            moving the link to where the human's finger was).
        distances: the hand-hull distances (needed for ``"surface"``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        geoms: np.ndarray,
        cost: float,
        tolerance: float,
        mode: str = "point",
        distances: HandObjectDistances | None = None,
    ):
        super().__init__(cost=np.zeros(0), gain=1.0, lm_damping=0.0)
        if mode not in CONTACT_MODES:
            raise ValueError(f"contact mode must be one of {CONTACT_MODES} (got {mode!r})")
        if mode == "surface" and distances is None:
            raise ValueError("the surface contact mode needs the hand-object distances")
        self.model = model
        self.geoms = np.asarray(geoms, int)
        self.weight = float(cost)
        self.tolerance = float(tolerance)
        self.mode = mode
        self.distances = distances
        self.num_collision = 0 if distances is None else int(distances.slot.max()) + 1
        # slot (index into the flattened (H, 12) collision geoms) of each link group's capsule
        self.slots = np.zeros(0, int) if distances is None else distances.slot[self.geoms]
        if not np.all(model.geom_type[self.geoms.reshape(-1)] == mujoco.mjtGeom.mjGEOM_CAPSULE):
            raise ValueError("contact link groups must be capsules")
        self.radius = model.geom_size[self.geoms, 0]  # (H, L)
        self.half = model.geom_size[self.geoms, 1]
        self.active_h = np.zeros(0, int)
        self.active_l = np.zeros(0, int)
        self.targets = np.zeros((0, 3))  # world points of the active contacts
        self._jac = np.zeros((3, model.nv))
        self._err = np.zeros(0)
        self._rows = np.zeros((0, model.nv))

    def set_targets(
        self, hand: np.ndarray, link: np.ndarray, points: np.ndarray, obj: np.ndarray | None = None
    ) -> None:
        """This frame's contacts: hand, link (and object) indices (K,) and world points (K, 3)."""
        self.active_h, self.active_l = np.asarray(hand, int), np.asarray(link, int)
        self.active_o = np.zeros(len(self.active_h), int) if obj is None else np.asarray(obj, int)
        self.targets = np.asarray(points, float).reshape(-1, 3)

    def surface_distance(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K,) distance from each target to its capsule's surface, (K, 3) closest axis points, (K, 3) unit
        directions from them to the targets."""
        g = self.geoms[self.active_h, self.active_l]
        centre = data.geom_xpos[g]
        axis = data.geom_xmat[g].reshape(-1, 3, 3)[:, :, 2]
        half = self.half[self.active_h, self.active_l]
        along = np.clip(np.einsum("ki,ki->k", self.targets - centre, axis), -half, half)
        closest = centre + along[:, None] * axis
        gap = self.targets - closest
        norm = np.linalg.norm(gap, axis=1)
        direction = gap / np.maximum(norm, 1e-12)[:, None]
        return norm - self.radius[self.active_h, self.active_l], closest, direction

    def update(self, data: mujoco.MjData) -> None:
        """Residuals and rows of the contacts outside the dead band, for the current state."""
        if self.targets.size == 0:
            self._err, self._rows = np.zeros(0), np.zeros((0, self.model.nv))
            return
        if self.mode == "surface":
            self._update_surface()
            return
        s, closest, direction = self.surface_distance(data)
        active = np.flatnonzero(s > self.tolerance)
        rows = np.empty((active.size, self.model.nv))
        g = self.geoms[self.active_h, self.active_l]
        for k, i in enumerate(active):
            mujoco.mj_jac(self.model, data, self._jac, None, closest[i], int(self.model.geom_bodyid[g[i]]))
            rows[k] = -direction[i] @ self._jac
        self._err, self._rows = s[active] - self.tolerance, rows

    def _update_surface(self) -> None:
        d = self.distances
        assert d is not None
        want = self.slots[self.active_h, self.active_l]  # (K,) collision slot of each annotated link
        # the closest pair of each annotated (slot, object); none when the link is beyond detection
        key = d.geom * 64 + d.obj
        order = np.lexsort((d.dist, key))
        first = np.ones(order.size, bool)
        first[1:] = key[order][1:] != key[order][:-1]
        best = order[first]
        lookup = dict(zip(key[best].tolist(), best.tolist()))
        pairs = [lookup.get(int(k)) for k in want * 64 + self.active_o]
        rows = [p for p in pairs if p is not None and d.dist[p] > self.tolerance]
        self._err = d.dist[rows] - self.tolerance if rows else np.zeros(0)
        self._rows = d.rows[rows] if rows else np.zeros((0, self.model.nv))

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return self._err

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        return self._rows

    def compute_qp_residual(self, configuration: mink.Configuration) -> tuple[np.ndarray, np.ndarray, float]:
        return self.weight * self._rows, -self.weight * self._err, 0.0

    def value(self) -> float:
        return float(self.weight**2 * (self._err @ self._err))


__all__ = ["ContactTargets", "ContactTask", "HandObjectDistances", "ObjectClearanceLimit", "PenetrationTask"]
