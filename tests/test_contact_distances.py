"""Contact distances, forces and 5 mm sensing of the clip scene are the true geometry (``docs/contact_physics.md``).

Every hand-link vs object-hull contact MuJoCo reports must sit at the true signed distance of the two geoms
(within 1e-4 m), exert force only when the surfaces touch (a contact farther than 0 has no constraint rows,
a penetrating one has them), and every link within 5 mm of an object must be sensed, none farther.

The truth is ``mj_geomDistance`` with a 1 m cut-off: one GJK / EPA query per geom pair, outside the
multi-contact code path whose distances are wrong in C MuJoCo 4.1 (the reproduction is in
``docs/upstream/multiccd_margin_gap``). It is itself checked against exact geometry for spheres and
capsules (point-to-polytope distances computed here with numpy).

Scenes: a capsule, a box and a sphere against a seeded convex hull at distances from inside to beyond 5 mm,
built with the scene's own contact settings; the release scenes of DexterHand Cuboid_01 (frame 0 held, the
state where C MuJoCo's multi-contact put a penetrating thumb capsule 4.3 mm away) and GRAB cubemedium
(held at frames where the reference has contacts). Under the settings before this test existed (object
``margin = gap = 5 mm``, multi-contact CCD on) every contact check of this file fails; the two checks
of the truth itself pass under any setting.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import release_clip
from scipy.optimize import minimize_scalar
from scipy.spatial import ConvexHull

from contrack.contacts.link_groups import link_body_names
from contrack.robot.mjcf import ROBOT_CONAFFINITY, ROBOT_CONTYPE
from contrack.robot.scene import object_contact_kwargs, set_physics_options
from contrack.sim.config import EnvConfig, SceneConfig, SimConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.physics import FULLPHYSICS
from contrack.sim.scene import object_contact_distances, scene_physics_options

TOL = 1e-4  # m
SENSING = SceneConfig().sensing_distance
DISTMAX = 1.0  # m: mj_geomDistance cut-off, far above any distance here
TARGETS = (-0.002, -0.0002, 0.0, 0.001, 0.003, 0.0049, 0.0055, 0.008)  # inside, touching, 0-5 mm, beyond 5 mm
POSES_PER_TARGET = 12
PROBES = {
    "capsule": (mujoco.mjtGeom.mjGEOM_CAPSULE, [0.009, 0.016, 0.0]),
    "box": (mujoco.mjtGeom.mjGEOM_BOX, [0.008, 0.013, 0.015]),
    "sphere": (mujoco.mjtGeom.mjGEOM_SPHERE, [0.01, 0.0, 0.0]),
}


# ---------------------------------------------------------------------------------------------- helpers
def _hull_points() -> np.ndarray:
    """24 seeded points on an ellipsoid (4 x 3 x 5 cm): an irregular convex hull like the clips' objects."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=(24, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True) * np.array([0.04, 0.03, 0.05])


def _synthetic_model(probe: str, cfg: SceneConfig) -> mujoco.MjModel:
    """A fixed hull with the scene's object contact settings and a free probe with the hand geoms' bits."""
    spec = mujoco.MjSpec()
    set_physics_options(spec, scene_physics_options(cfg, SimConfig()))
    spec.option.gravity = [0.0, 0.0, 0.0]
    mesh = spec.add_mesh(name="hull")
    mesh.uservert = _hull_points().reshape(-1)
    spec.worldbody.add_body(name="object").add_geom(
        name="hull",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname="hull",
        **object_contact_kwargs(),
        **object_contact_distances(cfg),
    )
    body = spec.worldbody.add_body(name="probe", pos=[0.0, 0.0, 0.3])
    body.add_freejoint()
    gtype, size = PROBES[probe]
    body.add_geom(name="probe", type=gtype, size=size, contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)
    return spec.compile()


def _place(m: mujoco.MjModel, d: mujoco.MjData, target: float, rng: np.random.Generator) -> float:
    """Random probe orientation and direction; bisect the distance along the direction to ``target``."""
    q = rng.normal(size=4)
    d.qpos[3:7] = q / np.linalg.norm(q)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    lo, hi = 0.0, 0.2
    for _ in range(60):
        d.qpos[:3] = 0.5 * (lo + hi) * u
        mujoco.mj_kinematics(m, d)
        if mujoco.mj_geomDistance(m, d, 0, 1, DISTMAX, None) > target:
            hi = 0.5 * (lo + hi)
        else:
            lo = 0.5 * (lo + hi)
    d.qpos[:3] = hi * u
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    return mujoco.mj_geomDistance(m, d, 0, 1, DISTMAX, None)


def _polytope_sdf(points: np.ndarray, x: np.ndarray) -> float:
    """Exact signed distance from ``x`` to the convex hull of ``points`` (negative inside)."""
    hull = ConvexHull(points)
    planes = hull.equations @ np.append(x, 1.0)  # unit normals: signed plane distances
    if planes.max() <= 0.0:
        return float(planes.max())
    a, b, c = (points[hull.simplices[:, k]] for k in range(3))
    return float(_point_triangle_distance(x, a, b, c).min())


def _point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from ``p`` to each triangle (a, b, c): the plane foot if inside, else the nearest edge point."""
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = np.einsum("ij,ij->i", p - a, n)
    foot = p - h[:, None] * n
    inside = np.ones(len(a), bool)
    edge = np.full(len(a), np.inf)
    for s, e in ((a, b), (b, c), (c, a)):
        side = np.einsum("ij,ij->i", np.cross(e - s, foot - s), n) >= 0.0
        inside &= side
        t = np.clip(np.einsum("ij,ij->i", p - s, e - s) / np.einsum("ij,ij->i", e - s, e - s), 0.0, 1.0)
        edge = np.minimum(edge, np.linalg.norm(s + t[:, None] * (e - s) - p, axis=1))
    return np.where(inside, np.abs(h), edge)


def _hull_in_world(m: mujoco.MjModel, d: mujoco.MjData, geom: int) -> np.ndarray:
    mesh = m.geom_dataid[geom]
    verts = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    return verts @ d.geom_xmat[geom].reshape(3, 3).T + d.geom_xpos[geom]


def _exact_distance(m: mujoco.MjModel, d: mujoco.MjData, probe: str) -> float:
    """Sphere: sdf(centre) - r. Capsule: min over its segment of sdf - r (sdf is convex along a segment)."""
    pts = _hull_in_world(m, d, 0)
    c, r = d.geom_xpos[1], m.geom_size[1][0]
    if probe == "sphere":
        return _polytope_sdf(pts, c) - r
    axis = d.geom_xmat[1].reshape(3, 3)[:, 2] * m.geom_size[1][1]
    res = minimize_scalar(
        lambda s: _polytope_sdf(pts, c + s * axis), bounds=(-1.0, 1.0), method="bounded", options={"xatol": 1e-10}
    )
    return float(min(res.fun, _polytope_sdf(pts, c - axis), _polytope_sdf(pts, c + axis))) - r


def _check_pair_contacts(m, d, g1: int, g2: int, true: float, where: str) -> int:
    """Every contact of the pair at ``true`` distance; constraint rows iff penetrating. Returns their count."""
    idx = [i for i in range(d.ncon) if {int(d.contact.geom1[i]), int(d.contact.geom2[i])} == {g1, g2}]
    for i in idx:
        dist, efc = float(d.contact.dist[i]), int(d.contact.efc_address[i])
        assert abs(dist - true) <= TOL, f"{where}: contact at {dist * 1e3:+.3f} mm, true {true * 1e3:+.3f} mm"
        if true > TOL:
            assert efc < 0, f"{where}: a contact {true * 1e3:+.3f} mm apart has constraint rows (force)"
        if true < -TOL:
            assert efc >= 0, f"{where}: a contact {true * 1e3:+.3f} mm deep has no constraint rows"
    return len(idx)


# ---------------------------------------------------------------------------------------------- synthetic
@pytest.mark.parametrize("probe", ["capsule", "sphere"])
def test_truth_matches_exact_geometry(probe):
    m = _synthetic_model(probe, SceneConfig())
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for target in TARGETS:
        for _ in range(4):
            true = _place(m, d, target, rng)
            assert abs(true - target) < 1e-6
            assert abs(true - _exact_distance(m, d, probe)) < 1e-6


@pytest.mark.parametrize("probe", list(PROBES))
def test_synthetic_contacts_are_true_distances_forces_and_sensing(probe):
    m = _synthetic_model(probe, SceneConfig())
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for target in TARGETS:
        for k in range(POSES_PER_TARGET):
            true = _place(m, d, target, rng)
            where = f"{probe} at {target * 1e3:+.1f} mm (pose {k})"
            n = _check_pair_contacts(m, d, 0, 1, true, where)
            if true < SENSING - TOL:
                assert n >= 1, f"{where}: within {SENSING * 1e3:.0f} mm but not reported"
            if true > SENSING + TOL:
                assert n == 0, f"{where}: beyond {SENSING * 1e3:.0f} mm but reported"


# ---------------------------------------------------------------------------------------------- release scenes
def _link_geoms(env: TrackingEnv) -> dict[tuple[int, int], list[int]]:
    """(hand, link group) -> the collision geoms of that link group's body."""
    m, out = env.model, {}
    for h, side in enumerate(env.scene.layout.sides):
        for l, name in enumerate(link_body_names(side)):
            body = m.body(name).id
            out[h, l] = list(range(m.body_geomadr[body], m.body_geomadr[body] + m.body_geomnum[body]))
    return out


def _check_scene_state(env: TrackingEnv, d: mujoco.MjData, where: str) -> tuple[int, int]:
    """Contacts and sensing of one state (after ``mj_forward``); returns (contacts checked, links sensed)."""
    m = env.model
    pos, quat = env.layout.object_poses(_state_of(m, d)[None])
    flags, _ = env.contacts.read(d.sensordata[None].copy(), pos, quat)
    checked = sensed = 0
    for (h, l), geoms in _link_geoms(env).items():
        for o, obj in enumerate(env.scene.objects):
            nearest = np.inf
            for g in geoms:
                for hull in obj.geom_ids:
                    true = mujoco.mj_geomDistance(m, d, g, int(hull), DISTMAX, None)
                    nearest = min(nearest, true)
                    checked += _check_pair_contacts(m, d, g, int(hull), true, f"{where} {m.geom(g).name}")
            if abs(nearest - SENSING) > TOL:
                name = env.scene.link_names[l]
                assert bool(flags[0, o, h, l]) == (nearest < SENSING), (
                    f"{where}: hand {h} {name} vs object {o} at {nearest * 1e3:.3f} mm, "
                    f"sensed={bool(flags[0, o, h, l])}"
                )
            sensed += bool(flags[0, o, h, l])
    return checked, sensed


def _state_of(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(m, FULLPHYSICS))
    mujoco.mj_getState(m, d, state, FULLPHYSICS)
    return state


def _hold(env: TrackingEnv, frame: int, steps: int, where: str) -> tuple[int, int]:
    """Reference state of ``frame``, servos on its joint targets, ``steps`` physics steps: check every state."""
    m = env.model
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, env.reference_states()[frame], FULLPHYSICS)
    d.ctrl[env.scene.ids.actuator_id.reshape(-1)] = env.reference.qpos[frame].reshape(-1)
    checked = sensed = 0
    for step in range(steps + 1):
        mujoco.mj_forward(m, d)
        c, s = _check_scene_state(env, d, f"{where} frame {frame} step {step}")
        checked, sensed = checked + c, sensed + s
        mujoco.mj_step(m, d)
    return checked, sensed


@pytest.fixture()
def scene_env(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path / "cache"))
    made = []

    def make(part: str) -> TrackingEnv:
        env = TrackingEnv(release_clip(part), EnvConfig(num_envs=1, sim=SimConfig(nthread=1)))
        made.append(env)
        return env

    yield make
    for env in made:
        env.close()


def test_cuboid_frame0_hold_has_true_contacts(scene_env):
    env = scene_env("Cuboid_01")
    checked, sensed = _hold(env, 0, 12, "Cuboid_01")  # C multi-contact CCD split from the truth at step 7
    assert checked >= 50 and sensed >= 40  # the left hand grasps the cuboid: many links are in contact


def test_grab_held_contact_frames_have_true_contacts(scene_env):
    env = scene_env("cubemedium")
    per_frame = env.reference.contact.reshape(env.num_frames, -1).sum(axis=1)
    frames = np.argsort(-per_frame, kind="stable")[:3]  # the frames with the most reference contacts
    checked = sensed = 0
    for f in sorted(int(x) for x in frames):
        c, s = _hold(env, f, 4, "cubemedium")
        checked, sensed = checked + c, sensed + s
    assert checked >= 20 and sensed >= 10


# ---------------------------------------------------------------------------------------------- MuJoCo Warp
@pytest.mark.parametrize("probe", ["capsule", "box"])
def test_mujoco_warp_contacts_match_the_truth(probe):
    """The same settings in MuJoCo Warp (the ``gpu`` extra; its CPU device here): true distances, no force apart."""
    mjw = pytest.importorskip("mujoco_warp")
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR
    m = _synthetic_model(probe, SceneConfig())
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    qpos = []
    for target in TARGETS:
        for _ in range(2):
            _place(m, d, target, rng)
            qpos.append(d.qpos.astype(np.float32).astype(np.float64))  # exactly what the float32 worlds hold
    qpos = np.array(qpos)
    with wp.ScopedDevice("cpu"):
        mw = mjw.put_model(m)
        dw = mjw.put_data(m, d, nworld=len(qpos))
        wp.copy(dw.qpos, wp.array(qpos.astype(np.float32), dtype=float))
        mjw.forward(mw, dw)
        n = int(dw.nacon.numpy()[0])
        world, dist = dw.contact.worldid.numpy()[:n], dw.contact.dist.numpy()[:n]
        rows = dw.contact.efc_address.numpy()[:n, 0]
    for w, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        true = mujoco.mj_geomDistance(m, d, 0, 1, DISTMAX, None)
        mine = world == w
        where = f"warp {probe} world {w} at {true * 1e3:+.3f} mm"
        assert (mine.sum() >= 1) == (true < SENSING), where  # no pose sits within 1e-4 m of 5 mm
        assert np.all(np.abs(dist[mine] - true) <= TOL), f"{where}: contacts at {dist[mine] * 1e3}"
        if true > TOL:
            assert np.all(rows[mine] < 0), f"{where}: constraint rows while apart"
        if true < -TOL:
            assert np.all(rows[mine] >= 0), f"{where}: no constraint rows while penetrating"
