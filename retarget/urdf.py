"""A kinematic URDF of our xArm7 + XHAND1 scene, generated from :mod:`contrack.robot.model_data`.

URDF-based tools (placo, Pinocchio) need a file; the project ships none (docs/robot.md#sources: the release URDFs
are read, never copied). :func:`scene_urdf` writes the same tree as :func:`contrack.robot.scene.build_robot_spec`
(one arm per hand at ``base_translation``, hand on the flange with the release mount, fingertip frames),
with our model's names (side-prefixed arm joints, ``{side}_hand_*`` hand links, ``{side}_hand_*_tip``
tip frames) and the joint position and velocity limits of :mod:`contrack.robot.spec`. Inertials are the
model's, so dynamics tools get sensible masses; there is no geometry.

:func:`cached_scene_urdf` writes it once per configuration into a cache folder (``$CONTRACK_CACHE`` or
``~/.cache/contrack``, falling back to the system temporary folder) and returns the path.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from contrack.core.atomic import write_text_atomic
from contrack.robot import model_data as md
from contrack.robot.scene import sides_of
from contrack.robot.spec import FINGERS, MOUNT_RPY, MOUNT_XYZ, N_ARM, TIP_LINKS, Side, joint_limits, model_joint_names

WORLD_LINK = "world"


def _vec(v: Sequence[float] | np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in v)


def _link(name: str, inertial: md.InertialData | None = None) -> str:
    if inertial is None:
        return f"  <link name={quoteattr(name)}/>"
    ixx, iyy, izz, ixy, ixz, iyz = inertial.inertia
    return (
        f"  <link name={quoteattr(name)}>\n"
        f'    <inertial><origin xyz="{_vec(inertial.com)}" rpy="0 0 0"/><mass value="{inertial.mass!r}"/>'
        f'<inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/></inertial>\n'
        f"  </link>"
    )


def _fixed(
    name: str, parent: str, child: str, xyz: Sequence[float] | np.ndarray, rpy: Sequence[float] = (0, 0, 0)
) -> str:
    return (
        f'  <joint name={quoteattr(name)} type="fixed"><parent link={quoteattr(parent)}/>'
        f'<child link={quoteattr(child)}/><origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/></joint>'
    )


def _revolute(
    name: str, parent: str, child: str, jd: md.JointData, lower: float, upper: float, effort: float, velocity: float
) -> str:
    return (
        f'  <joint name={quoteattr(name)} type="revolute"><parent link={quoteattr(parent)}/>'
        f'<child link={quoteattr(child)}/><origin xyz="{_vec(jd.xyz)}" rpy="{_vec(jd.rpy)}"/>'
        f'<axis xyz="{_vec(jd.axis)}"/><limit lower="{float(lower)!r}" upper="{float(upper)!r}" '
        f'effort="{float(effort)!r}" velocity="{float(velocity)!r}"/></joint>'
    )


def tip_frame_name(side: Side, finger: str) -> str:
    """URDF link name of a fingertip frame (the release's name, e.g. ``right_hand_mid_tip``)."""
    return TIP_LINKS[finger].format(side=side)


def arm_hand_urdf_elements(side: Side, base: Sequence[float] | np.ndarray, parent: str = WORLD_LINK) -> list[str]:
    """URDF ``<link>``/``<joint>`` elements of one arm + hand whose base sits at ``base`` in ``parent``."""
    lim = joint_limits(side)
    names = model_joint_names(side)
    out = [
        _link(f"{side}_{md.ARM_BASE_LINK}", md.ARM_INERTIALS[md.ARM_BASE_LINK]),
        _fixed(f"{side}_base_joint", parent, f"{side}_{md.ARM_BASE_LINK}", base),
    ]
    for i, jd in enumerate(md.ARM_JOINTS):
        out.append(_link(f"{side}_{jd.child}", md.ARM_INERTIALS[jd.child]))
        out.append(
            _revolute(
                names[i],
                f"{side}_{jd.parent}",
                f"{side}_{jd.child}",
                jd,
                lim.lower[i],
                lim.upper[i],
                lim.effort[i],
                lim.velocity[i],
            )
        )
    palm = f"{side}_{md.PALM}"
    out.append(_link(palm, md.HAND_INERTIALS[side][md.PALM]))
    out.append(_fixed(f"{side}_hand_mount_joint", f"{side}_link7", palm, MOUNT_XYZ, MOUNT_RPY[side]))
    for k, jd in enumerate(md.HAND_JOINTS[side]):
        i = N_ARM + k
        out.append(_link(f"{side}_{jd.child}", md.HAND_INERTIALS[side][jd.child]))
        out.append(
            _revolute(
                names[i],
                f"{side}_{jd.parent}",
                f"{side}_{jd.child}",
                jd,
                lim.lower[i],
                lim.upper[i],
                lim.effort[i],
                lim.velocity[i],
            )
        )
    for finger in FINGERS:
        tip = tip_frame_name(side, finger)
        out.append(_link(tip))
        out.append(_fixed(f"{tip}_joint", f"{side}_{md.TIP_PARENTS[finger]}", tip, md.TIP_OFFSETS[side][finger]))
    return out


def scene_urdf(is_rhand: Sequence[int] | np.ndarray, base_translation: np.ndarray, name: str = "contrack_scene") -> str:
    """URDF text of the robot scene: a ``world`` root link and one arm + hand per hand, file order."""
    sides = sides_of(is_rhand)
    base = np.asarray(base_translation, dtype=np.float64).reshape(-1, 3)
    if len(base) != len(sides):
        raise ValueError(f"base_translation has {len(base)} rows for {len(sides)} hands")
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>", _link(WORLD_LINK)]
    for side, pos in zip(sides, base):
        lines += arm_hand_urdf_elements(side, pos)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def cache_dir() -> Path:
    """Folder for generated files: ``$CONTRACK_CACHE``, else ``~/.cache/contrack``, else the temp folder."""
    env = os.environ.get("CONTRACK_CACHE")
    candidates = [Path(env)] if env else []
    candidates += [Path.home() / ".cache" / "contrack", Path(tempfile.gettempdir()) / "contrack"]
    for folder in candidates:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if os.access(folder, os.W_OK):
                return folder
        except OSError:
            continue
    raise OSError("no writable cache folder for generated robot files")


def cached_scene_urdf(is_rhand: Sequence[int] | np.ndarray, base_translation: np.ndarray) -> Path:
    """Write :func:`scene_urdf` into :func:`cache_dir` (once per distinct text) and return its path."""
    text = scene_urdf(is_rhand, base_translation)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = cache_dir() / "urdf" / f"contrack_scene_{digest}.urdf"
    if not path.is_file() or path.read_text() != text:
        write_text_atomic(path, text)
    return path
