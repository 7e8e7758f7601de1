"""Kinematic description of a 7-DOF KUKA arm, in pure numpy (no simulator).

The chain is the KUKA spherical-shoulder / spherical-wrist layout: seven revolute joints whose
axes, expressed in each joint's own frame, alternate z, y, z, -y, z, y, z; in the zero
configuration every joint frame has the base orientation and the arm points straight up (+z of
the base). The links only translate along their local z axis, by the DH offsets d1 (base to
shoulder, joint 2), d3 (shoulder to elbow, joint 4), d5 (elbow to wrist, joint 6) and d7 (wrist to
flange). Joints 1, 3, 5 and 7 rotate about the link's own axis, so where they sit along it does not
change the kinematics; they are placed at the link middles for the collision geometry.

Frames (names as used in variables):

* ``base``: the arm's mounting frame, z up along the first axis, x the arm's "front".
* ``flange``: at distance d1 + d3 + d5 + d7 from the base in the zero pose, same orientation as the
  base in the zero pose; its z axis points out of the flange (the approach direction).
* ``ee``: the hand's grasp point, ``tool_offset`` [m] from the flange origin, expressed in the
  flange frame, with the flange orientation. This is the point the planner steers.

The package's former numpy chain, kept unchanged as a test oracle only: the arms' kinematics
now come from their compiled MuJoCo models (``coreach.robots.kinematics``), and
tests/test_robots_arm_model.py checks them against this independent closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.exceptions import ConfigurationError

__all__ = [
    "N_JOINTS",
    "JOINT_AXES",
    "ArmModel",
    "lbr_iiwa_14_r820",
    "lwr_4_plus",
    "LBR_IIWA_14_R820",
    "LWR_4_PLUS",
    "ARM_MODELS",
    "arm_model_by_name",
]

Array = NDArray[np.float64]

N_JOINTS = 7

#: Joint axes in each joint's own frame (the same as the base frame in the zero configuration).
JOINT_AXES: Array = np.array(
    [
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ]
)
JOINT_AXES.setflags(write=False)

# Joint i rotates about z (False) or about +-y (True), with this sign.
_AXIS_IS_Y = np.array([False, True, False, True, False, True, False])
_AXIS_SIGN = np.array([1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0])


def _as_tuple(name: str, values: ArrayLike, length: int) -> tuple[float, ...]:
    """Convert ``values`` to a tuple of ``length`` finite floats or raise ConfigurationError."""
    try:
        arr = np.asarray(values, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(name, values, f"{length} real numbers") from exc
    if arr.shape != (length,) or not np.isfinite(arr).all():
        raise ConfigurationError(name, values, f"{length} finite real numbers")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class ArmModel:
    """A 7-DOF KUKA arm: link offsets, limits, tool and the coarse mass/geometry for simulation.

    Attributes:
        name: Model identifier used in configuration files, e.g. ``"lbr_iiwa_14_r820"``.
        d1: Base mounting plane to joint 2 (shoulder) axis [m].
        d3: Joint 2 to joint 4 (elbow) [m].
        d5: Joint 4 to joint 6 (wrist) [m].
        d7: Joint 6 to the flange face [m].
        q_min: Lower joint limits (7,) [rad].
        q_max: Upper joint limits (7,) [rad].
        qd_max: Joint speed limits (7,) [rad/s], symmetric.
        tool_offset: Grasp point of the hand in the flange frame (3,) [m].
        link_masses: Masses of the seven moving links (7,) [kg] (link i moves with joint i).
        link_radius: Radius of the capsules used as collision geometry [m].
        hand_mass: Mass of the hand mounted on the flange [kg].
        q_home: A bent, ready configuration (7,) [rad]: hand in front of the base, approach
            direction (flange z) along the base +x.
        label: Human-readable name.
    """

    name: str
    d1: float
    d3: float
    d5: float
    d7: float
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    qd_max: tuple[float, ...]
    tool_offset: tuple[float, ...] = (0.0, 0.0, 0.10)
    link_masses: tuple[float, ...] = (4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3)
    link_radius: float = 0.06
    hand_mass: float = 0.6
    q_home: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    label: str = ""
    _joint_offsets: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigurationError("name", self.name, "a non-empty string")
        for key in ("d1", "d3", "d5", "d7", "link_radius", "hand_mass"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
                raise ConfigurationError(key, value, "a finite number > 0")
            object.__setattr__(self, key, float(value))
        for key, length in (
            ("q_min", N_JOINTS),
            ("q_max", N_JOINTS),
            ("qd_max", N_JOINTS),
            ("tool_offset", 3),
            ("link_masses", N_JOINTS),
            ("q_home", N_JOINTS),
        ):
            object.__setattr__(self, key, _as_tuple(key, getattr(self, key), length))
        lo, hi = np.array(self.q_min), np.array(self.q_max)
        if np.any(lo >= hi):
            raise ConfigurationError("q_min", self.q_min, f"every entry below q_max {self.q_max}")
        if np.any(np.array(self.qd_max) <= 0.0):
            raise ConfigurationError("qd_max", self.qd_max, "7 joint speed limits > 0 [rad/s]")
        if np.any(np.array(self.link_masses) <= 0.0):
            raise ConfigurationError("link_masses", self.link_masses, "7 masses > 0 [kg]")
        home = np.array(self.q_home)
        if np.any(home < lo) or np.any(home > hi):
            raise ConfigurationError("q_home", self.q_home, "a configuration within [q_min, q_max]")
        offsets = np.zeros((N_JOINTS + 1, 3))
        # Translation from frame i-1 (base for i = 0) to joint frame i, and last row: joint 7 to
        # flange. Joints 1/3/5/7 sit mid-link; see the module docstring.
        offsets[:, 2] = [
            0.0,
            self.d1,
            0.5 * self.d3,
            0.5 * self.d3,
            0.5 * self.d5,
            0.5 * self.d5,
            0.5 * self.d7,
            0.5 * self.d7,
        ]
        offsets.setflags(write=False)
        object.__setattr__(self, "_joint_offsets", offsets)

    # ------------------------------------------------------------------ arrays
    @property
    def lower(self) -> Array:
        """Lower joint limits (7,) [rad]."""
        return np.array(self.q_min)

    @property
    def upper(self) -> Array:
        """Upper joint limits (7,) [rad]."""
        return np.array(self.q_max)

    @property
    def speed_limits(self) -> Array:
        """Joint speed limits (7,) [rad/s]."""
        return np.array(self.qd_max)

    @property
    def home(self) -> Array:
        """Home configuration (7,) [rad]."""
        return np.array(self.q_home)

    @property
    def p_ee_in_flange(self) -> Array:
        """Grasp point of the hand in the flange frame (3,) [m]."""
        return np.array(self.tool_offset)

    @property
    def joint_offsets(self) -> Array:
        """Translations (8, 3) [m]: row i (< 7) from frame i-1 (or the base) to joint frame i,
        expressed in frame i-1; row 7 from joint frame 7 to the flange."""
        return self._joint_offsets

    @property
    def reach(self) -> float:
        """Distance from the shoulder (joint 2) to the grasp point when stretched [m]."""
        return self.d3 + self.d5 + self.d7 + float(np.linalg.norm(self.tool_offset))

    # ------------------------------------------------------------------ kinematics
    def _chain(self, q: ArrayLike, store: bool) -> tuple[Array, Array, Array | None, Array | None]:
        """Walk the chain; return the ee position and rotation, and optionally every frame."""
        q = np.asarray(q, dtype=np.float64)
        batch = q.shape[:-1]
        c, s = np.cos(q), np.sin(q)
        p_all = np.empty(batch + (N_JOINTS, 3)) if store else None
        R_all = np.empty(batch + (N_JOINTS, 3, 3)) if store else None
        # Columns of the running rotation (x, y, z axes of the current frame in the base frame);
        # right-multiplying by an elementary rotation only mixes two columns, which is far
        # cheaper than batched 3x3 matrix products.
        ex = np.zeros(batch + (3,))
        ey = np.zeros(batch + (3,))
        ez = np.zeros(batch + (3,))
        ex[..., 0] = 1.0
        ey[..., 1] = 1.0
        ez[..., 2] = 1.0
        p = np.zeros(batch + (3,))
        offsets = self._joint_offsets
        for i in range(N_JOINTS):
            if offsets[i, 2] != 0.0:
                p = p + ez * offsets[i, 2]
            ci = c[..., i, None]
            si = s[..., i, None] * _AXIS_SIGN[i]
            if _AXIS_IS_Y[i]:
                ex, ez = ci * ex - si * ez, si * ex + ci * ez
            else:
                ex, ey = ci * ex + si * ey, ci * ey - si * ex
            if store:
                p_all[..., i, :] = p
                R_all[..., i, :, 0] = ex
                R_all[..., i, :, 1] = ey
                R_all[..., i, :, 2] = ez
        t = self.tool_offset
        p_ee = p + ez * (offsets[N_JOINTS, 2] + t[2])
        if t[0] != 0.0:
            p_ee = p_ee + ex * t[0]
        if t[1] != 0.0:
            p_ee = p_ee + ey * t[1]
        R_ee = np.stack([ex, ey, ez], axis=-1)
        return p_ee, R_ee, p_all, R_all

    def joint_frames(self, q: ArrayLike) -> tuple[Array, Array]:
        """Poses of the seven joint frames (after their rotation) and of the ee frame.

        Args:
            q: Joint angles (..., 7) [rad].

        Returns:
            ``(p, R)``: positions (..., 8, 3) [m] and rotations (..., 8, 3, 3) in the base frame;
            index i < 7 is joint frame i (rotated by q_i, origin on joint axis i), index 7 the
            ee frame.
        """
        p_ee, R_ee, p_all, R_all = self._chain(q, True)
        p = np.concatenate([p_all, p_ee[..., None, :]], axis=-2)
        R = np.concatenate([R_all, R_ee[..., None, :, :]], axis=-3)
        return p, R

    def fk(self, q: ArrayLike) -> tuple[Array, Array]:
        """Forward kinematics of the grasp point (ee frame).

        Args:
            q: Joint angles (7,) or a batch (N, 7) [rad]. Not validated (hot path).

        Returns:
            ``(p_ee_in_base, R_ee_in_base)``: (..., 3) [m] and (..., 3, 3).
        """
        p_ee, R_ee, _, _ = self._chain(q, False)
        return p_ee, R_ee

    def fk_flange(self, q: ArrayLike) -> tuple[Array, Array]:
        """Forward kinematics of the flange frame: ``(p (..., 3) [m], R (..., 3, 3))``."""
        p_ee, R = self.fk(q)
        return p_ee - R @ self.p_ee_in_flange, R

    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian of the ee frame in the base frame (base-aligned, at the ee point).

        Rows 0-2 map qd [rad/s] to the ee linear velocity [m/s], rows 3-5 to its angular
        velocity [rad/s], both expressed in the base frame.

        Args:
            q: Joint angles (7,) or a batch (N, 7) [rad].

        Returns:
            (..., 6, 7).
        """
        p, R = self.joint_frames(q)
        axes_in_base = np.einsum("...jab,jb->...ja", R[..., :N_JOINTS, :, :], JOINT_AXES)
        lever = p[..., N_JOINTS : N_JOINTS + 1, :] - p[..., :N_JOINTS, :]
        jv = np.cross(axes_in_base, lever)
        return np.concatenate([np.swapaxes(jv, -1, -2), np.swapaxes(axes_in_base, -1, -2)], -2)

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: ArrayLike, *, tol: float = 0.0) -> NDArray[np.bool_]:
        """True where every joint of ``q`` (..., 7) lies in [q_min - tol, q_max + tol]."""
        q = np.asarray(q, dtype=np.float64)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    def clip(self, q: ArrayLike) -> Array:
        """``q`` (..., 7) clipped to the joint limits [rad]."""
        return np.clip(np.asarray(q, dtype=np.float64), self.lower, self.upper)

    def sample_configurations(
        self, n: int, rng: np.random.Generator, *, margin: float = 0.0
    ) -> Array:
        """Draw ``n`` configurations uniformly inside the limits shrunk by ``margin`` [rad].

        Returns:
            (n, 7) [rad].
        """
        lo, hi = self.lower + margin, self.upper - margin
        return lo + (hi - lo) * rng.random((int(n), N_JOINTS))

    def validate_q(self, field_name: str, q: ArrayLike) -> Array:
        """Check shape (7,) and finiteness of ``q``; return it as float64 (boundary helper)."""
        return as_array(field_name, q, (N_JOINTS,))


def _deg(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


def lbr_iiwa_14_r820(tool_offset: ArrayLike = (0.0, 0.0, 0.10)) -> ArmModel:
    """KUKA LBR iiwa 14 R820 (datasheet offsets, limits and speeds; ~30 kg arm).

    Args:
        tool_offset: Grasp point in the flange frame [m]; the default is the project's simple
            parallel hand (fingertip centre 10 cm beyond the flange).
    """
    limits = _deg((170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0))
    return ArmModel(
        name="lbr_iiwa_14_r820",
        d1=0.360,
        d3=0.420,
        d5=0.400,
        d7=0.126,
        q_min=tuple(-v for v in limits),
        q_max=limits,
        qd_max=_deg((85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)),
        tool_offset=tuple(np.asarray(tool_offset, dtype=float).ravel()),
        link_masses=(4.0, 4.0, 3.5, 3.5, 3.0, 2.1, 0.5),
        link_radius=0.07,
        hand_mass=0.6,
        q_home=(0.0, 0.10, 0.0, -1.85, 0.0, -0.38, 0.0),
        label="KUKA LBR iiwa 14 R820",
    )


def lwr_4_plus(tool_offset: ArrayLike = (0.0, 0.0, 0.10)) -> ArmModel:
    """KUKA LWR 4+ (datasheet offsets, limits and speeds; ~16 kg arm).

    Args:
        tool_offset: Grasp point in the flange frame [m] (see :func:`lbr_iiwa_14_r820`).
    """
    limits = _deg((170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0))
    return ArmModel(
        name="lwr_4_plus",
        d1=0.310,
        d3=0.400,
        d5=0.390,
        d7=0.078,
        q_min=tuple(-v for v in limits),
        q_max=limits,
        qd_max=_deg((110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0)),
        tool_offset=tuple(np.asarray(tool_offset, dtype=float).ravel()),
        link_masses=(2.7, 2.7, 2.7, 2.7, 1.7, 1.6, 0.3),
        link_radius=0.06,
        hand_mass=0.6,
        q_home=(0.0, 0.10, 0.0, -1.85, 0.0, -0.38, 0.0),
        label="KUKA LWR 4+",
    )


LBR_IIWA_14_R820: ArmModel = lbr_iiwa_14_r820()
LWR_4_PLUS: ArmModel = lwr_4_plus()

#: Models known to the cell configuration, by ``ArmModel.name``.
ARM_MODELS: dict[str, ArmModel] = {m.name: m for m in (LBR_IIWA_14_R820, LWR_4_PLUS)}


def arm_model_by_name(name: str) -> ArmModel:
    """Return the built-in model called ``name`` (see :data:`ARM_MODELS`)."""
    try:
        return ARM_MODELS[name]
    except KeyError:
        raise ConfigurationError("model", name, f"one of {sorted(ARM_MODELS)}") from None
