"""What coreach knows about one arm: its joints, limits, hand and where its kinematics come from.

An :class:`ArmModel` is plain data (no simulator is imported with this module), for any number of
joints. Its kinematic tree comes from one of two sources:

* :class:`KukaChain`: the parameters of the built-in KUKA spherical-shoulder arms (LBR iiwa 14,
  LWR 4+), from which :mod:`coreach.robots.mjcf` writes the MJCF;
* :class:`ArmDescription`: a robot description file (MJCF or URDF) that MuJoCo compiles, plus the
  names that pick the arm out of it (base body, end-effector frame, joints). Built with
  :func:`coreach.robots.description.load_arm`, which checks every name against the file.

Forward kinematics and Jacobians (:meth:`ArmModel.fk`, :meth:`ArmModel.jacobian`) are computed by
MuJoCo on the arm alone (:class:`coreach.robots.kinematics.ArmKinematics`), imported on first
use: the simulator-free core only ever receives the resulting arrays or the callable.

Frames:

* ``base``: the arm's mounting frame (z up for an upright arm).
* ``flange``: the frame the hand is mounted on (the ``ee`` frame named in the description).
* ``ee``: the grasp point, ``tool_offset`` [m] from the flange in the flange frame, with the
  flange orientation; its z axis is the approach direction. This is the point the planner steers.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.exceptions import ConfigurationError

if TYPE_CHECKING:
    from coreach.robots.kinematics import ArmKinematics

__all__ = [
    "ArmDescription",
    "ArmModel",
    "KukaChain",
    "lbr_iiwa_14_r820",
    "lwr_4_plus",
    "LBR_IIWA_14_R820",
    "LWR_4_PLUS",
    "ARM_MODELS",
    "arm_model_by_name",
    "builtin_model_names",
]

Array = NDArray[np.float64]

#: Grasp point of coreach's simple two-finger hand beyond the flange [m].
HAND_TOOL_OFFSET = (0.0, 0.0, 0.10)


def _as_tuple(name: str, values: ArrayLike, length: int | None) -> tuple[float, ...]:
    """Convert ``values`` to a tuple of finite floats (``length`` of them if given)."""
    if isinstance(values, (list, tuple)) and any(isinstance(v, (bool, str)) for v in values):
        raise ConfigurationError(name, values, f"a list of {length or 'some'} numbers")
    try:
        arr = np.asarray(values, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(name, values, f"{length or 'some'} real numbers") from exc
    if (length is not None and arr.shape != (length,)) or not np.isfinite(arr).all():
        raise ConfigurationError(name, values, f"{length or 'some'} finite real numbers")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class KukaChain:
    """Parameters of a 7-DOF KUKA spherical-shoulder / spherical-wrist arm (built-ins only).

    The seven axes, in each joint's own frame, alternate z, y, z, -y, z, y, z; in the zero pose
    the arm points straight up and the links translate along their local z axis only.

    Attributes:
        d1: Base mounting plane to joint 2 (shoulder) axis [m].
        d3: Joint 2 to joint 4 (elbow) [m].
        d5: Joint 4 to joint 6 (wrist) [m].
        d7: Joint 6 to the flange face [m].
        link_masses: Masses of the seven moving links (7,) [kg].
        link_radius: Radius of the capsules used as collision geometry [m].
        hand_mass: Mass of the hand mounted on the flange [kg].
    """

    d1: float
    d3: float
    d5: float
    d7: float
    link_masses: tuple[float, ...] = (4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3)
    link_radius: float = 0.06
    hand_mass: float = 0.6

    def __post_init__(self) -> None:
        for key in ("d1", "d3", "d5", "d7", "link_radius", "hand_mass"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
                raise ConfigurationError(key, value, "a finite number > 0")
            object.__setattr__(self, key, float(value))
        masses = _as_tuple("link_masses", self.link_masses, 7)
        if min(masses) <= 0.0:
            raise ConfigurationError("link_masses", masses, "7 masses > 0 [kg]")
        object.__setattr__(self, "link_masses", masses)

    @property
    def joint_offsets(self) -> Array:
        """Translations (8, 3) [m]: row i (< 7) from frame i-1 (or the base) to joint frame i,
        row 7 from joint frame 7 to the flange. Joints 1/3/5/7 turn about their own link, so
        they sit at the link middles (for the collision geometry only)."""
        offsets = np.zeros((8, 3))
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
        return offsets

    def digest_text(self) -> str:
        return repr((self.d1, self.d3, self.d5, self.d7))


@dataclass(frozen=True)
class ArmDescription:
    """A robot description file and the names that select the arm in it.

    Attributes:
        path: The MJCF (``.xml``) or URDF (``.urdf``) file, absolute.
        joints: Names of the arm's joints in the file, base to end effector.
        ee: Name of the flange (or grasp) frame: a site or a body.
        ee_kind: ``"site"`` or ``"body"``.
        base_body: Body the arm is mounted by (the root of the chain); None: the file's world.
        hand: Mount coreach's two-finger hand on the ``ee`` frame.
        file_digest: SHA-256 of the file's bytes (hex).
        torque_limits: Joint torque limits (n,) [N m] read from the file, or None.
    """

    path: Path
    joints: tuple[str, ...]
    ee: str
    ee_kind: str = "site"
    base_body: str | None = None
    hand: bool = True
    file_digest: str = ""
    torque_limits: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.ee_kind not in ("site", "body"):
            raise ConfigurationError("ee_kind", self.ee_kind, "'site' or 'body'")
        if not self.joints:
            raise ConfigurationError("joints", self.joints, "at least one joint name")
        object.__setattr__(self, "joints", tuple(str(j) for j in self.joints))

    def digest_text(self) -> str:
        return repr((self.file_digest, self.joints, self.ee, self.ee_kind, self.base_body, self.hand))


@dataclass(frozen=True)
class ArmModel:
    """One arm: limits, home, tool and the source of its kinematics, for any number of joints.

    Attributes:
        name: Model identifier, e.g. ``"lbr_iiwa_14_r820"`` or the description's file stem.
        q_min: Lower joint limits (n,) [rad].
        q_max: Upper joint limits (n,) [rad].
        qd_max: Joint speed limits (n,) [rad/s], symmetric.
        q_home: A ready configuration (n,) [rad] within the limits.
        tool_offset: Grasp point in the flange frame (3,) [m].
        kuka: The built-in KUKA chain, or None.
        description: The description file, or None (exactly one of ``kuka`` and ``description``).
        stiffness: Default joint servo stiffness (n,) [N m/rad], or None (the cell's fallback).
        damping: Default joint servo damping (n,) [N m s/rad], or None.
        torque_limits: Joint torque limits (n,) [N m], or None (unclamped servo).
        joint_names: Joint names (n,) as in the description; ``joint1`` .. ``jointn`` for KUKAs.
        label: Human-readable name.
    """

    name: str
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    qd_max: tuple[float, ...]
    q_home: tuple[float, ...] | None = None
    tool_offset: tuple[float, ...] = HAND_TOOL_OFFSET
    kuka: KukaChain | None = None
    description: ArmDescription | None = None
    stiffness: tuple[float, ...] | None = None
    damping: tuple[float, ...] | None = None
    torque_limits: tuple[float, ...] | None = None
    joint_names: tuple[str, ...] = ()
    label: str = ""
    _kinematics: list[Any] = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigurationError("name", self.name, "a non-empty string")
        if (self.kuka is None) == (self.description is None):
            raise ConfigurationError(
                "kuka/description", (self.kuka, self.description), "exactly one source of kinematics"
            )
        lo = _as_tuple("q_min", self.q_min, None)
        n = len(lo)
        if n < 1:
            raise ConfigurationError("q_min", self.q_min, "at least one joint limit")
        hi = _as_tuple("q_max", self.q_max, n)
        object.__setattr__(self, "q_min", lo)
        object.__setattr__(self, "q_max", hi)
        object.__setattr__(self, "qd_max", _as_tuple("qd_max", self.qd_max, n))
        object.__setattr__(self, "tool_offset", _as_tuple("tool_offset", self.tool_offset, 3))
        if np.any(np.array(lo) >= np.array(hi)):
            raise ConfigurationError("q_min", lo, f"every entry below q_max {hi}")
        if min(self.qd_max) <= 0.0:
            raise ConfigurationError("qd_max", self.qd_max, f"{n} joint speed limits > 0 [rad/s]")
        home = tuple(0.5 * (a + b) for a, b in zip(lo, hi)) if self.q_home is None else self.q_home
        home = _as_tuple("q_home", home, n)
        if not self.within_limits(np.array(home)):
            raise ConfigurationError("q_home", home, "a configuration within [q_min, q_max]")
        object.__setattr__(self, "q_home", home)
        for key in ("stiffness", "damping", "torque_limits"):
            value = getattr(self, key)
            if value is not None:
                value = _as_tuple(key, value, n)
                if min(value) <= 0.0:
                    raise ConfigurationError(key, value, f"{n} numbers > 0")
                object.__setattr__(self, key, value)
        names = self.joint_names or tuple(f"joint{k + 1}" for k in range(n))
        if len(names) != n or len(set(names)) != n:
            raise ConfigurationError("joint_names", names, f"{n} distinct joint names")
        object.__setattr__(self, "joint_names", tuple(str(s) for s in names))
        if self.kuka is not None and n != 7:
            raise ConfigurationError("q_min", lo, "7 joint limits for a KUKA chain")
        if self.description is not None and self.description.joints != self.joint_names:
            raise ConfigurationError(
                "joint_names", names, f"the description's joints {self.description.joints}"
            )

    # ------------------------------------------------------------------ arrays
    @property
    def n_joints(self) -> int:
        """Number of joints the arm is commanded by."""
        return len(self.q_min)

    @property
    def lower(self) -> Array:
        """Lower joint limits (n,) [rad]."""
        return np.array(self.q_min)

    @property
    def upper(self) -> Array:
        """Upper joint limits (n,) [rad]."""
        return np.array(self.q_max)

    @property
    def speed_limits(self) -> Array:
        """Joint speed limits (n,) [rad/s]."""
        return np.array(self.qd_max)

    @property
    def home(self) -> Array:
        """Home configuration (n,) [rad]."""
        return np.array(self.q_home)

    @property
    def p_ee_in_flange(self) -> Array:
        """Grasp point of the hand in the flange frame (3,) [m]."""
        return np.array(self.tool_offset)

    @property
    def has_hand(self) -> bool:
        """Whether coreach's two-finger hand is mounted (always for the KUKAs)."""
        return self.description is None or self.description.hand

    @property
    def digest(self) -> str:
        """SHA-256 (hex) of everything the reachable workspace depends on: the kinematic source
        (file bytes and names, or the chain parameters), the tool and the joint limits."""
        source = self.kuka.digest_text() if self.kuka is not None else self.description.digest_text()  # type: ignore[union-attr]
        text = repr((source, self.tool_offset, self.q_min, self.q_max))
        return hashlib.sha256(text.encode()).hexdigest()

    # ------------------------------------------------------------------ kinematics
    @property
    def kinematics(self) -> ArmKinematics:
        """MuJoCo kinematics of this arm alone (built on first use, then kept)."""
        if not self._kinematics:
            from coreach.robots.kinematics import ArmKinematics

            self._kinematics.append(ArmKinematics(self))
        return self._kinematics[0]  # type: ignore[no-any-return]

    def fk(self, q: ArrayLike) -> tuple[Array, Array]:
        """Forward kinematics of the grasp point, base frame (computed by MuJoCo).

        Args:
            q: Joint angles (n,) or a batch (N, n) [rad].

        Returns:
            ``(p_ee_in_base (..., 3) [m], R_ee_in_base (..., 3, 3))``.
        """
        return self.kinematics.fk(q)

    def fk_flange(self, q: ArrayLike) -> tuple[Array, Array]:
        """Forward kinematics of the flange frame: ``(p (..., 3) [m], R (..., 3, 3))``."""
        p_ee, R = self.fk(q)
        return p_ee - R @ self.p_ee_in_flange, R

    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian (..., 6, n) of the grasp point, base frame: rows 0-2 map qd
        [rad/s] to the linear velocity [m/s], rows 3-5 to the angular velocity [rad/s]."""
        return self.kinematics.jacobian(q)

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: ArrayLike, *, tol: float = 0.0) -> NDArray[np.bool_]:
        """True where every joint of ``q`` (..., n) lies in [q_min - tol, q_max + tol]."""
        q = np.asarray(q, dtype=np.float64)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    def clip(self, q: ArrayLike) -> Array:
        """``q`` (..., n) clipped to the joint limits [rad]."""
        return np.clip(np.asarray(q, dtype=np.float64), self.lower, self.upper)

    def sample_configurations(
        self, n: int, rng: np.random.Generator, *, margin: float = 0.0
    ) -> Array:
        """Draw ``n`` configurations uniformly inside the limits shrunk by ``margin`` [rad]:
        (n, n_joints) [rad]."""
        lo, hi = self.lower + margin, self.upper - margin
        return lo + (hi - lo) * rng.random((int(n), self.n_joints))

    def validate_q(self, field_name: str, q: ArrayLike) -> Array:
        """Check shape (n,) and finiteness of ``q``; return it as float64 (boundary helper)."""
        return as_array(field_name, q, (self.n_joints,))


def _deg(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


def lbr_iiwa_14_r820(tool_offset: ArrayLike = HAND_TOOL_OFFSET) -> ArmModel:
    """KUKA LBR iiwa 14 R820 (datasheet offsets, limits and speeds; ~30 kg arm).

    Args:
        tool_offset: Grasp point in the flange frame [m]; the default is the project's simple
            parallel hand (fingertip centre 10 cm beyond the flange).
    """
    limits = _deg((170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0))
    return ArmModel(
        name="lbr_iiwa_14_r820",
        q_min=tuple(-v for v in limits),
        q_max=limits,
        qd_max=_deg((85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)),
        q_home=(0.0, 0.10, 0.0, -1.85, 0.0, -0.38, 0.0),
        tool_offset=tuple(np.asarray(tool_offset, dtype=float).ravel()),
        kuka=KukaChain(
            d1=0.360,
            d3=0.420,
            d5=0.400,
            d7=0.126,
            link_masses=(4.0, 4.0, 3.5, 3.5, 3.0, 2.1, 0.5),
            link_radius=0.07,
            hand_mass=0.6,
        ),
        stiffness=(3000.0, 3000.0, 1500.0, 1500.0, 600.0, 300.0, 150.0),
        damping=(120.0, 120.0, 60.0, 60.0, 20.0, 10.0, 5.0),
        torque_limits=(320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0),
        label="KUKA LBR iiwa 14 R820",
    )


def lwr_4_plus(tool_offset: ArrayLike = HAND_TOOL_OFFSET) -> ArmModel:
    """KUKA LWR 4+ (datasheet offsets, limits and speeds; ~16 kg arm).

    Args:
        tool_offset: Grasp point in the flange frame [m] (see :func:`lbr_iiwa_14_r820`).
    """
    limits = _deg((170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0))
    return ArmModel(
        name="lwr_4_plus",
        q_min=tuple(-v for v in limits),
        q_max=limits,
        qd_max=_deg((110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0)),
        q_home=(0.0, 0.10, 0.0, -1.85, 0.0, -0.38, 0.0),
        tool_offset=tuple(np.asarray(tool_offset, dtype=float).ravel()),
        kuka=KukaChain(
            d1=0.310,
            d3=0.400,
            d5=0.390,
            d7=0.078,
            link_masses=(2.7, 2.7, 2.7, 2.7, 1.7, 1.6, 0.3),
            link_radius=0.06,
            hand_mass=0.6,
        ),
        stiffness=(2500.0, 2500.0, 1200.0, 1200.0, 500.0, 250.0, 120.0),
        damping=(90.0, 90.0, 45.0, 45.0, 15.0, 8.0, 4.0),
        torque_limits=(176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0),
        label="KUKA LWR 4+",
    )


LBR_IIWA_14_R820: ArmModel = lbr_iiwa_14_r820()
LWR_4_PLUS: ArmModel = lwr_4_plus()

#: The generated KUKA models, by ``ArmModel.name``.
ARM_MODELS: dict[str, ArmModel] = {m.name: m for m in (LBR_IIWA_14_R820, LWR_4_PLUS)}

#: Built-ins shipped as description files in ``robots/assets`` (loaded on first use).
_DESCRIBED_BUILTINS = ("franka_panda", "ur5e")


def builtin_model_names() -> tuple[str, ...]:
    """Every name ``model = ...`` accepts in a cell TOML."""
    return tuple(sorted((*ARM_MODELS, *_DESCRIBED_BUILTINS)))


def arm_model_by_name(name: str) -> ArmModel:
    """Return the built-in model called ``name`` (see :func:`builtin_model_names`)."""
    if name in ARM_MODELS:
        return ARM_MODELS[name]
    if name in _DESCRIBED_BUILTINS:
        from coreach.robots.description import builtin_description_model

        return builtin_description_model(name)
    raise ConfigurationError("model", name, f"one of {list(builtin_model_names())}")


