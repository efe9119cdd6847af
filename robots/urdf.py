"""Any robot from a URDF file: `from_urdf(path, ...) -> RobotModel`.

    robot = robots.from_urdf("arm.urdf", package_dirs=["~/ws/src"], frame="tool0")

The file is read (at most `MAX_URDF_BYTES`), checked as XML and as a URDF tree (links named and
unique, every joint of a known type between existing links, one root), and built by Pinocchio.
Joints listed in `locked_joints` are removed (`pinocchio.buildReducedModel`) at their neutral
value or at the value given for them. With `free_flyer=True` the root link is attached to the
world by a free-flyer joint (7 configuration, 6 velocity coordinates).

The robot is fully actuated on its joints: B maps one control to each velocity coordinate of the
URDF joints (the identity on a fixed base; a free-flyer base gets no control, B = [0; I]).
Control bounds are +-effort from the URDF `<limit>`, unbounded where a joint gives none. URDF
`<dynamics damping>` is not applied (as for the registry robots and Crocoddyl's free forward
dynamics): damping is zero.

Geometry: `<visual>` and `<collision>` meshes are looked up by Pinocchio in `package_dirs` (the
folders holding the packages of `package://` URIs) and then in the URDF's own folder (relative
file names). A mesh that cannot be found or read does not stop the load: the robot comes without
that geometry model, kinematics and dynamics work as before, and a `UserWarning` names the mesh
and the folders searched.

Name: URDF robots are not in the registry, so their `name` is
`"urdf:<robot name>@<fingerprint>"`, the `<robot name="...">` of the file and eight hex digits of
a SHA-256 of the model's joints (names and types, in order, after locking). A demonstration set
records this name; `DemoSet.check_robot` then refuses demos recorded on a robot whose joints
differ (another URDF, other locked joints, a free-flyer added), while moving the file or editing
link lengths, inertias or meshes keeps the name.
"""

from __future__ import annotations

import hashlib
import os
import warnings
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio

from robots._common import effort_bounds
from robots.base import RobotModel

MAX_URDF_BYTES = 64 * 2**20
"""Largest URDF file read (64 MiB): robot descriptions are kilobytes to a few megabytes; a bigger
file is a mistake (a mesh or a log given as the URDF) and is refused before it is read."""

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
"""Joint types of the URDF specification."""

NAME_PREFIX = "urdf:"
"""Prefix of the `name` of every robot loaded from a URDF (registry names have none)."""


class URDFError(ValueError):
    """A URDF file cannot be read or built, or an option does not fit it."""


def from_urdf(
    path: str | os.PathLike,
    *,
    package_dirs: Sequence[str | os.PathLike] = (),
    frame: str | None = None,
    q0: npt.ArrayLike | None = None,
    locked_joints: Sequence[str] | Mapping[str, float | Sequence[float]] = (),
    free_flyer: bool = False,
) -> RobotModel:
    """Builds a robot from a URDF file (module docstring).

    Args:
        path: The `.urdf` file.
        package_dirs: Folders searched for meshes (those holding the packages of `package://`
            URIs); the URDF's own folder is searched last.
        frame: Default frame (end effector); by default the last frame of the model (the tip
            of the last chain of the file, "tool0" for the UR5), or the root link with
            `free_flyer`.
        q0: Reference configuration of the returned model (nq,); by default the neutral
            configuration moved into the joint limits.
        locked_joints: Joints to remove: names (locked at their neutral value, moved into their
            limits) or a mapping name -> value (a number for a one-coordinate joint, else a
            list of its configuration coordinates).
        free_flyer: Attach the root link to the world by a free-flyer joint.

    Returns:
        The robot (`name` as in the module docstring, description naming the file).

    Raises:
        FileNotFoundError: If there is no such file.
        URDFError: If the file is too large, not XML, not a valid URDF tree, or Pinocchio cannot
            build it; if a locked joint is not a joint of the model or its value has the wrong
            size; if `q0` has the wrong size.
        ValueError: If `frame` is not a frame of the model (the message lists the frames).
    """
    path = Path(path).expanduser()
    text = _read(path)
    robot_name, root_link = _check_tree(text, path)
    root = pinocchio.JointModelFreeFlyer() if free_flyer else None
    try:
        full = (
            pinocchio.buildModelFromXML(text, root)
            if root is not None
            else pinocchio.buildModelFromXML(text)
        )
    except (ValueError, RuntimeError) as error:
        raise URDFError(f"{path}: Pinocchio cannot build a model from it ({error})") from None
    if isinstance(package_dirs, str | os.PathLike):
        package_dirs = [package_dirs]
    search = [str(Path(d).expanduser()) for d in package_dirs] + [str(path.parent)]
    geometries, missing = [], []
    for kind in ("VISUAL", "COLLISION"):
        try:
            geometries.append(
                pinocchio.buildGeomFromUrdfString(
                    full, text, getattr(pinocchio.GeometryType, kind), package_dirs=search
                )
            )
        except (ValueError, RuntimeError) as error:  # a mesh not found or not readable
            geometries.append(None)
            missing.append(f"no {kind.lower()} model: {str(error).rstrip('.')}")
    if missing:
        warnings.warn(
            f"{path}: {'; '.join(missing)} (searched {', '.join(search)}); kinematics and "
            "dynamics are not affected",
            stacklevel=2,
        )
    model, geometries, q_locked = _lock(full, geometries, locked_joints, path)
    if q0 is None:
        q0 = _inside_limits(model, pinocchio.neutral(model))
    else:
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.shape != (model.nq,):
            raise URDFError(
                f"q0 has shape {q0.shape}; expected (nq,) = ({model.nq},) for the joints "
                f"{', '.join(model.names[1:])}"
            )
    if frame is None:
        frame = root_link if free_flyer else model.frames[-1].name
    nv, base = model.nv, 6 if free_flyer else 0
    actuation = np.eye(nv)[:, base:]
    u_lower, u_upper = (bound[base:] for bound in effort_bounds(model, np.inf))
    locked = f", locked {', '.join(q_locked)}" if q_locked else ""
    return RobotModel(
        name=f"{NAME_PREFIX}{robot_name}@{fingerprint(model)}",
        model=model,
        frame=frame,
        q0=q0,
        actuation=actuation,
        damping=np.zeros(nv),
        u_lower=u_lower,
        u_upper=u_upper,
        description=f"{robot_name} from {path.name}{' on a free-flyer' if free_flyer else ''}"
        f"{locked} (URDF)",
        visual_model=geometries[0],
        collision_model=geometries[1],
    )


def fingerprint(model: pinocchio.Model) -> str:
    """Eight hex digits of a SHA-256 of the joints of a model (names and types, in order).

    Args:
        model: The Pinocchio model.

    Returns:
        The fingerprint, e.g. `"3fa2c1d0"`.
    """
    joints = [
        f"{name}:{joint.shortname()}"
        for name, joint in zip(model.names[1:], model.joints[1:], strict=True)
    ]
    return hashlib.sha256("\n".join(joints).encode()).hexdigest()[:8]


def _read(path: Path) -> str:
    if not path.is_file():
        what = "is a folder, not a URDF file" if path.is_dir() else "does not exist"
        raise FileNotFoundError(f"URDF file {str(path)!r} {what}")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise URDFError(
            f"{path}: {size} bytes; a URDF file is at most {MAX_URDF_BYTES} bytes (is it a URDF?)"
        )
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise URDFError(
            f"{path}: not a URDF file: not UTF-8 text ({error.reason} at byte {error.start})"
        ) from None


def _check_tree(text: str, path: Path) -> tuple[str, str]:
    """Checks the XML and the URDF tree; returns the robot's name and its root link."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise URDFError(f"{path}: not valid XML ({error})") from None
    if root.tag != "robot":
        raise URDFError(f"{path}: the root element is <{root.tag}>; a URDF has <robot>")
    links = [link.get("name") for link in root.findall("link")]
    if not links:
        raise URDFError(f"{path}: no <link>; a URDF robot has at least one link")
    for i, name in enumerate(links):
        if not name:
            raise URDFError(f"{path}: <link> number {i + 1} has no name")
        if links.index(name) != i:
            raise URDFError(f"{path}: two links are named {name!r}")
    children = set()
    for i, joint in enumerate(root.findall("joint")):
        name = joint.get("name") or f"number {i + 1}"
        kind = joint.get("type")
        if kind not in JOINT_TYPES:
            expected = ", ".join(JOINT_TYPES)
            raise URDFError(f"{path}: joint {name!r} has type {kind!r}; expected one of {expected}")
        for end in ("parent", "child"):
            element = joint.find(end)
            link = None if element is None else element.get("link")
            if link not in links:
                found = "none" if link is None else repr(link)
                raise URDFError(
                    f"{path}: joint {name!r}: {end} link {found} is not a <link> of the file"
                )
        child = joint.find("child").get("link")
        if child in children:
            raise URDFError(f"{path}: link {child!r} is the child of two joints")
        children.add(child)
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        found = ", ".join(roots) or "none, a cycle"
        raise URDFError(
            f"{path}: the links form {len(roots)} trees (roots: {found}); a URDF robot is one tree"
        )
    return root.get("name") or path.stem, roots[0]


def _lock(
    full: pinocchio.Model,
    geometries: list[pinocchio.GeometryModel | None],
    locked_joints: Sequence[str] | Mapping[str, float | Sequence[float]],
    path: Path,
) -> tuple[pinocchio.Model, list[pinocchio.GeometryModel | None], list[str]]:
    """The model (and geometry) without the locked joints, and their names."""
    if isinstance(locked_joints, str):
        locked_joints = [locked_joints]
    values = dict(locked_joints) if isinstance(locked_joints, Mapping) else {}
    names = list(locked_joints)
    if not names:
        return full, geometries, []
    q = _inside_limits(full, pinocchio.neutral(full))
    ids = []
    for name in names:
        if not isinstance(name, str) or not full.existJointName(name):
            raise URDFError(
                f"{path}: locked joint {name!r} is not a joint of the model; its joints are "
                f"{', '.join(full.names[1:])}"
            )
        joint_id = full.getJointId(name)
        ids.append(joint_id)
        if name in values:
            joint = full.joints[joint_id]
            value = np.atleast_1d(np.asarray(values[name], dtype=np.float64))
            if value.shape != (joint.nq,):
                raise URDFError(
                    f"locked joint {name!r}: value {values[name]!r} has {value.size} "
                    f"coordinates; expected {joint.nq}"
                )
            q[joint.idx_q : joint.idx_q + joint.nq] = value
    present = [g for g in geometries if g is not None]
    if present:
        model, reduced = pinocchio.buildReducedModel(full, present, ids, q)
        reduced = iter(reduced)
        geometries = [None if g is None else next(reduced) for g in geometries]
    else:
        model = pinocchio.buildReducedModel(full, ids, q)
    return model, geometries, names


def _inside_limits(model: pinocchio.Model, q: np.ndarray) -> np.ndarray:
    """`q` with every coordinate of a one-dimensional joint clipped into its finite limits."""
    q = np.array(q, dtype=np.float64)
    for joint in model.joints[1:]:
        if joint.nq != 1 or joint.nv != 1:
            continue
        i = joint.idx_q
        lower, upper = model.lowerPositionLimit[i], model.upperPositionLimit[i]
        if np.isfinite(lower) and np.isfinite(upper) and lower <= upper and abs(upper) < 1e300:
            q[i] = min(max(q[i], lower), upper)
    return q
