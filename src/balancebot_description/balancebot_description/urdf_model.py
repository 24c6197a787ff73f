"""The balancebot URDF: where it is installed, its text, and its joints' transforms (no ROS).

:func:`urdf_path` finds ``share/balancebot_description/urdf/balancebot.urdf`` of the install
(ament index), else the source tree's ``urdf/``. :func:`parse_joints` reads the joints with the
standard library's XML parser (no URDF library needed at run time) and
:func:`joint_transform` gives the parent -> child transform of a joint at a joint position:
``origin`` (xyz, then roll-pitch-yaw about fixed x, y, z) followed, for revolute and continuous
joints, by the rotation ``position`` (rad) about ``axis``. Quaternions are ``(x, y, z, w)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

from balancebot_node_helpers.share import share_path

PACKAGE = 'balancebot_description'
URDF_NAME = 'balancebot.urdf'
MOVING = ('revolute', 'continuous')

Quaternion = tuple[float, float, float, float]
Vector = tuple[float, float, float]


class UrdfError(ValueError):
    """The URDF is missing or malformed (the message names the file, joint or attribute)."""


def share_dir() -> Path:
    """``share/balancebot_description`` of the install, else the package's source folder."""
    return share_path(PACKAGE, f'urdf/{URDF_NAME}', Path.is_file).parents[1]


def urdf_path() -> Path:
    """Path of the installed (else source) ``balancebot.urdf``."""
    return share_dir() / 'urdf' / URDF_NAME


def read_urdf(path: str | Path | None = None) -> str:
    """The URDF text of ``path`` (None or '': :func:`urdf_path`)."""
    target = Path(path) if path else urdf_path()
    try:
        return target.read_text(encoding='utf-8')
    except OSError as exc:
        msg = f'cannot read URDF {target}: {exc}'
        raise UrdfError(msg) from None


@dataclass(frozen=True)
class Joint:
    """One URDF joint: name, type, parent and child links, origin and axis."""

    name: str
    type: str
    parent: str
    child: str
    xyz: Vector = (0.0, 0.0, 0.0)
    rpy: Vector = (0.0, 0.0, 0.0)
    axis: Vector = (1.0, 0.0, 0.0)


def _vector(element: ElementTree.Element | None, attr: str, default: Vector,
            where: str) -> Vector:
    if element is None or element.get(attr) is None:
        return default
    parts = str(element.get(attr)).split()
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        msg = f'URDF {where}: {attr}="{element.get(attr)}" is not three finite numbers'
        raise UrdfError(msg)
    return values  # type: ignore[return-value]


def parse_joints(text: str) -> list[Joint]:
    """Every joint of the URDF ``text``, in file order."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        msg = f'URDF is not well-formed XML: {exc}'
        raise UrdfError(msg) from None
    joints = []
    for j in root.iter('joint'):
        name = j.get('name') or ''
        parent, child = j.find('parent'), j.find('child')
        if not name or parent is None or child is None:
            msg = f'URDF joint {name!r} lacks a name, parent or child'
            raise UrdfError(msg)
        origin = j.find('origin')
        joints.append(Joint(name, j.get('type') or 'fixed', parent.get('link') or '',
                            child.get('link') or '',
                            _vector(origin, 'xyz', (0.0, 0.0, 0.0), f'joint {name}'),
                            _vector(origin, 'rpy', (0.0, 0.0, 0.0), f'joint {name}'),
                            _vector(j.find('axis'), 'xyz', (1.0, 0.0, 0.0), f'joint {name}')))
    return joints


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Hamilton product ``a * b`` (rotate by b, then by a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> Quaternion:
    """URDF roll-pitch-yaw (about fixed x, then y, then z) -> quaternion."""
    qx = (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2))
    qy = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    qz = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    return quaternion_multiply(qz, quaternion_multiply(qy, qx))


def axis_angle_quaternion(axis: Vector, angle: float) -> Quaternion:
    """Rotation by ``angle`` (rad) about ``axis`` (normalized here)."""
    norm = math.sqrt(sum(v * v for v in axis))
    if norm == 0.0:
        msg = 'joint axis is the zero vector'
        raise UrdfError(msg)
    s = math.sin(angle / 2) / norm
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def joint_transform(joint: Joint, position: float = 0.0) -> tuple[Vector, Quaternion]:
    """Parent -> child ``(translation, rotation)`` of ``joint`` at ``position`` (module doc)."""
    rotation = rpy_quaternion(*joint.rpy)
    if joint.type in MOVING:
        rotation = quaternion_multiply(rotation, axis_angle_quaternion(joint.axis, position))
    elif joint.type != 'fixed':
        msg = f'URDF joint {joint.name}: type {joint.type!r} is not supported here'
        raise UrdfError(msg)
    return joint.xyz, rotation
