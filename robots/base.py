"""The robot description shared by every module of `robots`.

A `RobotModel` bundles a Pinocchio model with what a controller needs and a URDF does not say:
the default frame, a reference configuration, the control-to-force map and control bounds.
The generalized force applied to the multibody model is

    tau = actuation @ u - damping * v,

with `u` the (nu,) control, `v` the (nv,) Pinocchio velocity and `damping` elementwise. For a
free-flyer joint `v` is the body's spatial velocity in its local frame (linear then angular) and
the matching rows of `tau` are the body wrench in the local frame (force then torque).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class RobotModel:
    """A Pinocchio model with its default frame, reference posture, actuation and bounds.

    Arrays are stored as read-only float64 copies, so the object is immutable apart from the
    Pinocchio models it holds (treat those as read-only too; build a variant with
    `dataclasses.replace`).

    Raises:
        ValueError: In construction, when an array has the wrong shape, a lower control bound
            exceeds its upper bound, or `frame` is not a frame of `model`.
    """

    name: str
    """Registry name, as given to `robots.load`."""
    model: pinocchio.Model
    """The multibody model (kinematics, inertias, gravity)."""
    frame: str
    """Default frame: the end effector of an arm, the body frame of a flying base."""
    q0: Array
    """Reference configuration, shape (nq,)."""
    actuation: Array
    """Constant control-to-generalized-force matrix B, shape (nv, nu)."""
    damping: Array
    """Viscous damping coefficients per velocity coordinate, shape (nv,)."""
    u_lower: Array
    """Control lower bounds, shape (nu,)."""
    u_upper: Array
    """Control upper bounds, shape (nu,)."""
    description: str
    """One-line description."""
    visual_model: pinocchio.GeometryModel | None = None
    """Visual geometry for viewers, if any."""
    collision_model: pinocchio.GeometryModel | None = None
    """Collision geometry, if any."""

    def __post_init__(self) -> None:
        nq, nv = self.model.nq, self.model.nv
        actuation = _frozen_array(self.actuation)
        if actuation.ndim != 2 or actuation.shape[0] != nv:
            raise ValueError(
                f"actuation has shape {actuation.shape}; expected (nv, nu) = ({nv}, nu)"
            )
        nu = actuation.shape[1]
        object.__setattr__(self, "actuation", actuation)
        for field, expected, label in (
            ("q0", (nq,), "(nq,)"),
            ("damping", (nv,), "(nv,)"),
            ("u_lower", (nu,), "(nu,)"),
            ("u_upper", (nu,), "(nu,)"),
        ):
            value = _frozen_array(getattr(self, field))
            if value.shape != expected:
                raise ValueError(f"{field} has shape {value.shape}; expected {label} = {expected}")
            object.__setattr__(self, field, value)
        if np.any(self.u_lower > self.u_upper):
            raise ValueError(
                f"u_lower must not exceed u_upper; got u_lower = {self.u_lower} and "
                f"u_upper = {self.u_upper}"
            )
        self.frame_id()

    @property
    def nq(self) -> int:
        """Size of the configuration vector q."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Size of the velocity vector v (the tangent space of q)."""
        return self.model.nv

    @property
    def nu(self) -> int:
        """Number of controls."""
        return self.actuation.shape[1]

    def frame_id(self, name: str | None = None) -> int:
        """Looks up the index of a frame of the model.

        Args:
            name: Frame name; the default frame `self.frame` when None.

        Returns:
            The frame index in `model.frames`.

        Raises:
            ValueError: If the model has no frame of that name; the message lists the frames.
        """
        name = self.frame if name is None else name
        if not self.model.existFrame(name):
            known = ", ".join(frame.name for frame in self.model.frames)
            raise ValueError(f"robot {self.name!r} has no frame {name!r}; its frames are: {known}")
        return self.model.getFrameId(name)


def _frozen_array(value: npt.ArrayLike) -> Array:
    """Returns a read-only float64 copy of `value`."""
    array = np.array(value, dtype=np.float64, copy=True)
    array.setflags(write=False)
    return array
