"""The one module that converts between NED and MuJoCo's frames.

MuJoCo world: ENU, x East, y North, z up. MuJoCo body: x forward, y port, z up (FLU).
NED world: x North, y East, z down. NED body: x forward, y starboard, z down (FRD).

Each hull is attached with a frame rotated +90 degrees about z, so its local x points North, and
its planar joints are a slide along local x (North), a slide along local -y (East) and a hinge
about local -z (down). The joint coordinates are therefore exactly (x_ned, y_ned, psi) and their
velocities (x_dot_ned, y_dot_ned, r): a positive hinge angle is a clockwise turn seen from above.
"""

from __future__ import annotations

import numpy as np

#: Orientation of each vehicle's attachment frame in MuJoCo's world (w, x, y, z).
ATTACH_QUAT = (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))
#: Joint axes in the attachment frame giving (x_ned, y_ned, psi).
JOINT_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, -1.0, 0.0), "psi": (0.0, 0.0, -1.0)}


#: NED <-> MuJoCo world (ENU): the horizontal axes swap and the vertical flips (its own inverse).
_SWAP_HORIZONTAL = [1, 0, 2]
_FLIP_VERTICAL = np.array([1.0, 1.0, -1.0])
#: MuJoCo body (FLU) <-> NED body (FRD): y and z flip (its own inverse).
_FLIP_Y_Z = np.array([1.0, -1.0, -1.0])


def world_to_ned(p_world: np.ndarray) -> np.ndarray:
    """MuJoCo world (ENU) position(s) to NED.

    Args:
        p_world: (..., 3) x East, y North, z up [m].

    Returns:
        (..., 3) x North, y East, z down [m].
    """
    return np.asarray(p_world, dtype=float)[..., _SWAP_HORIZONTAL] * _FLIP_VERTICAL


def ned_to_world(p_ned: np.ndarray) -> np.ndarray:
    """NED position(s) to MuJoCo world (ENU) coordinates: the same swap and flip, which is its
    own inverse.

    Args:
        p_ned: (..., 3) x North, y East, z down [m].

    Returns:
        (..., 3) x East, y North, z up [m].
    """
    return world_to_ned(p_ned)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """A body-frame vector from MuJoCo's FLU body frame to the NED body frame (FRD).

    Args:
        v_flu: (..., 3) forward, left, up.

    Returns:
        (..., 3) forward, right (starboard), down.
    """
    return np.asarray(v_flu, dtype=float) * _FLIP_Y_Z


def heading_from_world_xmat(xmat: np.ndarray) -> np.ndarray:
    """Heading psi (from North, clockwise) of bodies from their MuJoCo world rotation matrices.

    Args:
        xmat: (..., 9) row-major rotation matrices (MuJoCo's ``data.xmat``).

    Returns:
        (...,) psi [rad] in (-pi, pi].
    """
    m = np.asarray(xmat, dtype=float).reshape(*np.shape(xmat)[:-1], 3, 3)
    forward_world = m[..., :, 0]  # body x axis in ENU
    return np.arctan2(forward_world[..., 0], forward_world[..., 1])


def body_to_ned_velocity(psi: np.ndarray, nu_body: np.ndarray) -> np.ndarray:
    """Ground velocity in NED from the body velocity: (x_dot, y_dot) = R(psi) (u, v), r.

    Args:
        psi: (N,) heading [rad].
        nu_body: (N, 3) u, v [m/s], r [rad/s].

    Returns:
        (N, 3) x_dot, y_dot [m/s], r [rad/s].
    """
    c, s = np.cos(psi), np.sin(psi)
    u, v = nu_body[:, 0], nu_body[:, 1]
    out = np.empty((len(u), 3))  # filled column by column (cheaper than np.stack for a few rows)
    out[:, 0] = c * u - s * v
    out[:, 1] = s * u + c * v
    out[:, 2] = nu_body[:, 2]
    return out


def ned_to_body_velocity(psi: np.ndarray, vel_ned: np.ndarray) -> np.ndarray:
    """Body velocity from the NED ground velocity: (u, v) = R(psi)^T (x_dot, y_dot), r.

    Args:
        psi: (N,) heading [rad].
        vel_ned: (N, 3) x_dot, y_dot [m/s], r [rad/s].

    Returns:
        (N, 3) u, v [m/s], r [rad/s].
    """
    c, s = np.cos(psi), np.sin(psi)
    xd, yd = vel_ned[:, 0], vel_ned[:, 1]
    out = np.empty((len(xd), 3))  # filled column by column (cheaper than np.stack for a few rows)
    out[:, 0] = c * xd + s * yd
    out[:, 1] = -s * xd + c * yd
    out[:, 2] = vel_ned[:, 2]
    return out
