"""Offscreen video of a simulated rollout beside its reference: the robot and objects as simulated,
each object's reference pose drawn as a translucent green ghost.

Headless: MuJoCo's offscreen renderer on EGL (Mesa, software) by default, or OSMesa; the backend is
chosen through ``MUJOCO_GL`` before MuJoCo creates its first context (:func:`ensure_headless_gl`).
Frames are encoded by OpenCV (``mp4v``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from contrack.core.atomic import atomic_path
from contrack.core.errors import UserError

GHOST_RGBA = np.array([0.2, 0.9, 0.3, 0.35], dtype=np.float32)


def ensure_headless_gl() -> str:
    """Select a headless GL backend for MuJoCo (EGL unless the user set ``MUJOCO_GL``)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif os.environ["MUJOCO_GL"] == "egl":
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    return os.environ["MUJOCO_GL"]


@dataclass(frozen=True)
class RenderConfig:
    width: int = 640
    height: int = 480
    fps: float = 30.0
    """Video frame rate; simulation frames are subsampled to it."""
    distance: float = 1.3
    azimuth: float = 150.0
    elevation: float = -30.0


def _object_meshes(model, body_id: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(mesh id, geom pos, geom quat) of each mesh geom of an object body, in the body frame."""
    import mujoco

    out = []
    for g in range(model.body_geomadr[body_id], model.body_geomadr[body_id] + model.body_geomnum[body_id]):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            out.append((int(model.geom_dataid[g]), model.geom_pos[g].copy(), model.geom_quat[g].copy()))
    return out


def render_rollout(
    model,
    states: np.ndarray,
    rate_hz: float,
    object_bodies: list[int],
    ref_pos: np.ndarray,
    ref_quat_wxyz: np.ndarray,
    out: str | Path,
    cfg: RenderConfig = RenderConfig(),
    palm_bodies: tuple[int, ...] = (),
) -> dict:
    """Render ``states`` (K, nstate, MuJoCo full-physics layout) at ``rate_hz`` to an mp4 at ``out``.

    Args:
        object_bodies: body id of each object; its reference pose is ``ref_pos[k, o]``, ``ref_quat_wxyz[k, o]``.

    Returns:
        ``{"frames": n, "fps": ..., "width": ..., "height": ..., "path": ...}``.
    """
    ensure_headless_gl()
    import cv2
    import mujoco

    if len(states) == 0:
        raise UserError("render: the rollout has no frames")
    import copy

    model = copy.copy(model)  # brighter lights for video only; the simulation model is left as it is
    model.vis.headlight.ambient[:] = 0.45
    model.vis.headlight.diffuse[:] = 0.6
    step = max(1, int(round(rate_hz / cfg.fps)))
    picks = np.arange(0, len(states), step)
    fps = rate_hz / step
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    meshes = [_object_meshes(model, b) for b in object_bodies]
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = cfg.distance, cfg.azimuth, cfg.elevation
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1  # show every group, the hands' collision primitives included
    try:
        renderer = mujoco.Renderer(model, cfg.height, cfg.width)
    except Exception as exc:  # no usable GL context
        raise UserError(
            f"render: cannot create an offscreen GL context with MUJOCO_GL={os.environ.get('MUJOCO_GL')} ({exc}) "
            "(expected EGL or OSMesa: install libegl1 + libgl1-mesa-dri, or libosmesa6 and set MUJOCO_GL=osmesa)"
        ) from exc
    out = Path(out)
    with atomic_path(out, suffix=".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps, (cfg.width, cfg.height))
        if not writer.isOpened():
            raise UserError(f"render: OpenCV cannot open an mp4 writer for {out}")
        try:
            mujoco.mj_setState(model, data, states[0], spec)
            mujoco.mj_forward(model, data)
            # look between the objects and the hands at the first frame
            points = [data.xpos[b] for b in object_bodies] + [data.xpos[b] for b in palm_bodies]
            cam.lookat[:] = np.mean(points, axis=0) if points else [0.3, 0.0, 0.2]
            for k in picks:
                mujoco.mj_setState(model, data, states[k], spec)
                mujoco.mj_kinematics(model, data)
                renderer.update_scene(data, camera=cam, scene_option=option)
                _add_ghosts(renderer.scene, model, meshes, ref_pos[k], ref_quat_wxyz[k])
                writer.write(cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
            renderer.close()
    return {"frames": int(len(picks)), "fps": float(fps), "width": cfg.width, "height": cfg.height, "path": str(out)}


def _add_ghosts(scene, model, meshes, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
    """Append a translucent copy of each object's mesh geoms at its reference pose to ``scene``."""
    import mujoco

    body_mat = np.zeros(9)
    geom_mat = np.zeros(9)
    for o, geoms in enumerate(meshes):
        mujoco.mju_quat2Mat(body_mat, quat_wxyz[o])
        rb = body_mat.reshape(3, 3)
        for mesh_id, gpos, gquat in geoms:
            if scene.ngeom >= scene.maxgeom:
                return
            mujoco.mju_quat2Mat(geom_mat, gquat)
            world_pos = pos[o] + rb @ gpos
            world_mat = rb @ geom_mat.reshape(3, 3)
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom, mujoco.mjtGeom.mjGEOM_MESH, np.zeros(3), world_pos, world_mat.reshape(-1), GHOST_RGBA
            )
            geom.dataid = 2 * mesh_id  # MuJoCo's renderer indexes mesh data at 2 * id (regular mesh)
            geom.category = mujoco.mjtCatBit.mjCAT_DECOR
            scene.ngeom += 1


def video_frame_count(path: str | Path) -> tuple[int, float]:
    """(frames, mean intensity of the middle frame) of a video, read back with OpenCV."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.set(cv2.CAP_PROP_POS_FRAMES, max(0, n // 2))
        ok, frame = cap.read()
        return n, float(frame.mean()) if ok else 0.0
    finally:
        cap.release()
