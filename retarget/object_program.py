"""The object terms of the whole-clip program (``--smooth``, ``refine``), linearised at a motion.

The per-frame IK's object terms (:mod:`contrack.retarget.object_terms`) rest on MuJoCo's hand-hull
distances, which casadi cannot differentiate. The whole-clip program therefore uses them to first order
around the motion it starts from (the per-frame solution, penetration-free up to its tolerances):

* :func:`linearize` runs the collision pass once per frame of that motion and keeps, for every close pair
  of a hand primitive and an object hull, the witness point on the hand in its **link frame**, the normal
  out of the object and the signed distance ``d0``;
* in the program (:func:`object_residuals`) the witness point moves with the link (symbolic forward
  kinematics, :func:`contrack.retarget.casadi_fk.hand_links_function`) and the distance is
  ``d(q) = d0 + n . (w(q) - w0)``, exact for a moving point against the hull's supporting plane. The
  penetration residual is ``penetration_cost * min(d - clearance, 0)``, the ``"surface"`` contact residual
  ``contact_cost * max(d - tolerance, 0)`` on the annotated link's closest pair, and the ``"point"``
  contact residual ``contact_cost * max(s - tolerance, 0)`` with ``s`` the exact distance from the
  annotated point to the link's capsule (closest axis point by a clamped projection).

Pairs are those within the detection distance of the starting motion; the pipeline measures the result
again with the true distances and keeps it only when it is better (:mod:`contrack.retarget.pipeline`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np

from contrack.contacts.link_groups import link_body_names
from contrack.retarget.casadi_fk import hand_links_function
from contrack.retarget.config import RetargetConfig
from contrack.retarget.object_model import ObjectModel, ObjectPoses
from contrack.retarget.object_terms import ContactTargets, HandObjectDistances
from contrack.robot.spec import COLLISION_LINK_SUFFIXES, N_ARM_HAND


@dataclass(frozen=True)
class ObjectLinearization:
    """Object terms of a T-frame motion, to first order (see the module docstring).

    Pairs (K): frame ``t``, hand ``h``, collision link ``j`` (index into
    :data:`contrack.robot.spec.COLLISION_LINK_SUFFIXES`), witness ``local`` in the link frame and
    ``witness`` in world, unit ``normal`` out of the object, signed distance ``dist``.
    ``surface``: pair index of each annotated contact (``"surface"`` mode) that has a close pair.
    Point contacts (P): frame, hand, collision link and the world target point.
    """

    t: np.ndarray
    h: np.ndarray
    j: np.ndarray
    local: np.ndarray
    witness: np.ndarray
    normal: np.ndarray
    dist: np.ndarray
    surface: np.ndarray
    point_t: np.ndarray
    point_h: np.ndarray
    point_j: np.ndarray
    point_y: np.ndarray
    capsule_pos: np.ndarray  # (H, 12, 3) geom centre in its link frame
    capsule_axis: np.ndarray  # (H, 12, 3) geom z axis in its link frame
    capsule_size: np.ndarray  # (H, 12, 2) radius, half-length

    @property
    def num_pairs(self) -> int:
        return int(self.t.size)


def linearize(
    om: ObjectModel,
    qpos: np.ndarray,
    objects: ObjectPoses,
    contacts: ContactTargets | None,
    config: RetargetConfig,
) -> ObjectLinearization:
    """Collide every frame of ``qpos`` (T, H, 19) with the objects and keep the pairs and contacts."""
    model, ids = om.model, om.ids
    data = mujoco.MjData(model)
    distances = HandObjectDistances(om)
    q = np.asarray(qpos, np.float64)
    T, H = q.shape[:2]
    G = len(COLLISION_LINK_SUFFIXES)
    bodies = ids.collision_body.reshape(-1)
    geom_of_body = dict(zip(bodies.tolist(), ids.collision_geom.reshape(-1).tolist()))
    link_slot = np.array(
        [[list(bodies).index(model.body(b).id) for b in link_body_names(side)] for side in om.layout.sides]
    )  # (H, L) collision slot of each link group
    cols: dict[str, list] = {k: [] for k in ("t", "slot", "local", "witness", "normal", "dist", "obj")}
    surface: list = []
    point: dict[str, list] = {"t": [], "h": [], "j": [], "y": []}
    offset = 0
    for t in range(T):
        data.qpos[ids.qpos_adr.reshape(-1)] = q[t].reshape(-1)
        objects.apply(data, om.mocap_ids, t)
        mujoco.mj_kinematics(model, data)
        distances.update(data)
        body = bodies[distances.geom]
        rel = distances.witness - data.xpos[body]
        local = np.einsum("kji,kj->ki", data.xmat[body].reshape(-1, 3, 3), rel)
        for key, value in (
            ("t", np.full(distances.dist.size, t)),
            ("slot", distances.geom),
            ("local", local),
            ("witness", distances.witness),
            ("normal", distances.normal),
            ("dist", distances.dist),
            ("obj", distances.obj),
        ):
            cols[key].append(value)
        if contacts is not None:
            hh, oo, ll = np.nonzero(contacts.flags[t])
            for h, o, l in zip(hh, oo, ll):
                slot = link_slot[h, l]
                if config.contact_mode == "surface":
                    match = np.flatnonzero((distances.geom == slot) & (distances.obj == o))
                    if match.size:
                        surface.append(offset + int(match[np.argmin(distances.dist[match])]))
                else:
                    point["t"].append(t)
                    point["h"].append(h)
                    point["j"].append(slot % G)
                    point["y"].append(objects.rot[t, o] @ contacts.points[t, h, o, l] + objects.pos[t, o])
        offset += distances.dist.size
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    slot = cat["slot"].astype(int)
    geoms = np.array([[geom_of_body[b] for b in ids.collision_body[h]] for h in range(H)])
    quat = model.geom_quat[geoms].reshape(-1, 4)
    axis = np.zeros((quat.shape[0], 3))
    for i, qq in enumerate(quat):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, qq)
        axis[i] = mat.reshape(3, 3)[:, 2]
    return ObjectLinearization(
        t=cat["t"].astype(int),
        h=slot // G,
        j=slot % G,
        local=cat["local"].reshape(-1, 3),
        witness=cat["witness"].reshape(-1, 3),
        normal=cat["normal"].reshape(-1, 3),
        dist=cat["dist"],
        surface=np.asarray(surface, int),
        point_t=np.asarray(point["t"], int),
        point_h=np.asarray(point["h"], int),
        point_j=np.asarray(point["j"], int),
        point_y=np.asarray(point["y"], float).reshape(-1, 3),
        capsule_pos=model.geom_pos[geoms].copy(),
        capsule_axis=axis.reshape(H, G, 3),
        capsule_size=model.geom_size[geoms][..., :2].copy(),
    )


def _dm_row(values: np.ndarray) -> ca.DM:
    return ca.DM(np.asarray(values, np.float64).reshape(1, -1))


def object_residuals(
    lin: ObjectLinearization,
    Q: ca.MX,
    sides: Sequence[str],
    base_translation: np.ndarray,
    config: RetargetConfig,
) -> list[ca.MX]:
    """The penetration and contact residuals (m x cost) of the program over ``Q`` ((H * 19) x T)."""
    T = Q.shape[1]
    G = len(COLLISION_LINK_SUFFIXES)
    base = np.asarray(base_translation, np.float64).reshape(-1, 3)
    links = []
    for h, side in enumerate(sides):
        fn = hand_links_function(side, COLLISION_LINK_SUFFIXES, base[h]).map(T)  # type: ignore[arg-type]
        links.append(fn(Q[h * N_ARM_HAND : (h + 1) * N_ARM_HAND, :]))  # each (3, G T), column t G + j
    out: list[ca.MX] = []
    dist_parts, order = [], []
    for h in range(len(sides)):
        k = np.flatnonzero(lin.h == h)
        if k.size == 0:
            continue
        pos, rx, ry, rz = links[h]
        c = (lin.t[k] * G + lin.j[k]).tolist()
        loc = lin.local[k]
        w = (
            pos[:, c]
            + rx[:, c] * ca.repmat(_dm_row(loc[:, 0]), 3, 1)
            + ry[:, c] * ca.repmat(_dm_row(loc[:, 1]), 3, 1)
            + rz[:, c] * ca.repmat(_dm_row(loc[:, 2]), 3, 1)
        )
        moved = w - ca.DM(lin.witness[k].T)
        dist_parts.append(_dm_row(lin.dist[k]) + ca.sum1(ca.DM(lin.normal[k].T) * moved))
        order.append(k)
    if dist_parts:
        d = ca.horzcat(*dist_parts)  # pairs of hand 0, then hand 1
        position = np.empty(lin.num_pairs, int)
        position[np.concatenate(order)] = np.arange(lin.num_pairs)
        out.append(config.penetration_cost * ca.fmin(d - config.object_clearance, 0.0))
        if lin.surface.size:
            out.append(config.contact_cost * ca.fmax(d[position[lin.surface].tolist()] - config.contact_tolerance, 0.0))
    for h in range(len(sides)):
        k = np.flatnonzero(lin.point_h == h)
        if k.size == 0:
            continue
        pos, rx, ry, rz = links[h]
        j = lin.point_j[k]
        c = (lin.point_t[k] * G + j).tolist()
        gp, ga = lin.capsule_pos[h, j], lin.capsule_axis[h, j]
        radius, half = lin.capsule_size[h, j, 0], lin.capsule_size[h, j, 1]

        frames = (rx[:, c], ry[:, c], rz[:, c])
        centre, axis = pos[:, c] + _rotate(frames, gp), _rotate(frames, ga)
        y = ca.DM(lin.point_y[k].T)
        along = ca.fmin(ca.fmax(ca.sum1(axis * (y - centre)), -_dm_row(half)), _dm_row(half))
        gap = y - centre - axis * ca.repmat(along, 3, 1)
        s = ca.sqrt(ca.sum1(gap * gap) + 1e-12) - _dm_row(radius)
        out.append(config.contact_cost * ca.fmax(s - config.contact_tolerance, 0.0))
    return out


def _rotate(columns: tuple[ca.MX, ca.MX, ca.MX], v: np.ndarray) -> ca.MX:
    """Rotation columns (each (3, K)) applied to the K local vectors ``v`` (K, 3): (3, K)."""
    rx, ry, rz = columns
    return (
        rx * ca.repmat(_dm_row(v[:, 0]), 3, 1)
        + ry * ca.repmat(_dm_row(v[:, 1]), 3, 1)
        + rz * ca.repmat(_dm_row(v[:, 2]), 3, 1)
    )


__all__ = ["ObjectLinearization", "linearize", "object_residuals"]
