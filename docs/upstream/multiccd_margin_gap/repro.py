"""Multi-contact CCD reports capsule-vs-mesh contacts at the wrong distance (C MuJoCo 4.1.0).

Stand-alone: needs only ``mujoco``, ``numpy`` and ``scipy``. Run ``python repro.py`` next to ``repro.xml``
(``python repro.py --warp`` also runs MuJoCo Warp on its CPU device when ``mujoco_warp`` is installed).

The model is one capsule (radius 9 mm) penetrating a fixed 24-vertex convex mesh. For each setting the
script prints every contact MuJoCo reports for the pair (distance, whether it has constraint rows) next
to two references for the pair's signed distance: ``mj_geomDistance`` and an independent brute force
(a small convex program solved with scipy, no MuJoCo collision code).
Expected: the deepest contact is at the signed distance (with one contact, every contact is).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import minimize
from scipy.spatial import ConvexHull

HERE = Path(__file__).resolve().parent
SETTINGS = [  # (label, hull margin, hull gap, multiccd)
    ("margin=0     gap=0      multiccd on ", 0.0, 0.0, True),
    ("margin=0     gap=0      multiccd off", 0.0, 0.0, False),
    ("margin=0     gap=5 mm   multiccd on ", 0.0, 0.005, True),
    ("margin=0     gap=5 mm   multiccd off", 0.0, 0.005, False),
    ("margin=5 mm  gap=5 mm   multiccd on ", 0.005, 0.005, True),
    ("margin=5 mm  gap=5 mm   multiccd off", 0.005, 0.005, False),
]


def brute_force_distance(m: mujoco.MjModel, d: mujoco.MjData, hull: int, capsule: int) -> float:
    """Signed distance between a capsule and a convex mesh, without MuJoCo's collision code.

    The distance from the capsule's segment to the hull is a small convex program (a point of the segment,
    a convex combination of the hull's vertices), solved with scipy; the capsule's signed distance is that
    minus its radius. If the segment itself enters the hull, the depth is the largest signed face-plane
    distance of the segment's deepest point instead (exact inside a convex polytope).
    """
    mesh = m.geom_dataid[hull]
    verts = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    world = verts @ d.geom_xmat[hull].reshape(3, 3).T + d.geom_xpos[hull]
    radius, half = m.geom_size[capsule][:2]
    centre, axis = d.geom_xpos[capsule], d.geom_xmat[capsule].reshape(3, 3)[:, 2]
    planes = ConvexHull(world).equations  # (F, 4), outward unit normals
    s = np.linspace(-half, half, 20001)
    inside = ((centre + s[:, None] * axis) @ planes[:, :3].T + planes[:, 3]).max(axis=1)
    if inside.min() < 0.0:
        return float(inside.min() - radius)
    n = len(world)

    def gap(x: np.ndarray) -> float:
        return float(np.sum((centre + x[n] * axis - x[:n] @ world) ** 2))

    res = minimize(
        gap,
        np.append(np.full(n, 1.0 / n), 0.0),
        method="SLSQP",
        bounds=[(0.0, 1.0)] * n + [(-half, half)],
        constraints=[{"type": "eq", "fun": lambda x: np.sum(x[:n]) - 1.0}],
        options={"ftol": 1e-20, "maxiter": 1000},
    )
    return float(np.sqrt(res.fun) - radius)


def c_contacts(xml: str, margin: float, gap: float, multiccd: bool) -> tuple[list[tuple[float, bool]], float, float]:
    m = mujoco.MjModel.from_xml_string(xml)
    hull, capsule = m.geom("hull").id, m.geom("capsule").id
    m.geom_margin[hull], m.geom_gap[hull] = margin, gap
    if not multiccd:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    contacts = [(float(d.contact.dist[i]), bool(d.contact.efc_address[i] >= 0)) for i in range(d.ncon)]
    return contacts, mujoco.mj_geomDistance(m, d, hull, capsule, 1.0, None), brute_force_distance(m, d, hull, capsule)


def warp_contacts(xml: str, margin: float, gap: float, multiccd: bool) -> list[tuple[float, bool]]:
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR  # before mujoco_warp initialises warp: no banner, no kernel log
    import mujoco_warp as mjw

    m = mujoco.MjModel.from_xml_string(xml)
    hull = m.geom("hull").id
    m.geom_margin[hull], m.geom_gap[hull] = margin, gap
    if not multiccd:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with wp.ScopedDevice("cpu"):
        mw, dw = mjw.put_model(m), mjw.put_data(m, d)
        mjw.forward(mw, dw)
        n = int(dw.nacon.numpy()[0])
        rows = dw.contact.efc_address.numpy()[:n, 0]
        return [(float(x), bool(r >= 0)) for x, r in zip(dw.contact.dist.numpy()[:n], rows)]


def describe(contacts: list[tuple[float, bool]], truth: float) -> str:
    shown = ", ".join(f"{dist * 1e3:+.3f}{' (rows)' if rows else ''}" for dist, rows in contacts)
    deepest = min(dist for dist, _ in contacts) if contacts else float("nan")
    verdict = "ok" if abs(deepest - truth) < 1e-4 else f"WRONG by {(deepest - truth) * 1e3:+.3f} mm"
    return f"contacts [{shown}]  {verdict}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warp", action="store_true", help="also run MuJoCo Warp (CPU device)")
    args = parser.parse_args()
    xml = (HERE / "repro.xml").read_text()
    print(f"mujoco {mujoco.__version__}; capsule vs 24-vertex hull; distances in mm (rows: has constraint rows)")
    for label, margin, gap, multiccd in SETTINGS:
        contacts, geom_distance, brute = c_contacts(xml, margin, gap, multiccd)
        print(
            f"C     {label}  mj_geomDistance {geom_distance * 1e3:+.3f}  brute force {brute * 1e3:+.3f}  "
            f"{describe(contacts, brute)}"
        )
        if args.warp:
            print(f"Warp  {label}  {'':48s}{describe(warp_contacts(xml, margin, gap, multiccd), brute)}")


if __name__ == "__main__":
    main()
