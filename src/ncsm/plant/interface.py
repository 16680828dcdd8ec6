"""The surface every plant offers the simulation loop (builtin, MuJoCo, a real robot).

The plant is the truth: commands go in (wheel-rate set points and an arm
reference), the true state comes out. Controllers and estimators never hold a
plant; the simulation loop reads it and hands sensors what they may see.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.jit import kernel
from ncsm.trajectory import Quintic, WheelPlan

if TYPE_CHECKING:
    from ncsm.plant.terrain import Terrain

Array = NDArray[np.float64]

# Layout of ``Plant.observe()``: the state the simulation loop reads at each event, in one array.
OBS_POSE = slice(0, 3)  # x, y, φ of K in W (m, m, rad)
OBS_WHEEL_ANGLES = slice(3, 5)  # θ1, θ2 (rad)
OBS_WHEEL_RATES = slice(5, 7)  # θ̇1, θ̇2 (rad/s)
OBS_THETA3 = 7  # rad
OBS_THETA3_RATE = 8  # rad/s
OBS_VOLTAGES = slice(9, 12)  # left, right, arm (V)
OBS_SIZE = 12

# Layout of a row of ``Plant.advance``'s ``ticks``: the time, the observation, the reference followed.
TICK_T = 0  # s
TICK_OBS = 1  # OBS_SIZE entries (OBS_* layout)
TICK_REF = TICK_OBS + OBS_SIZE  # θ3_r (rad)
TICK_RATE_REF = TICK_REF + 1  # θ̇3_r (rad/s)
TICK_WHEEL_RATES = TICK_RATE_REF + 1  # 2 entries: the wheel-rate set points from this tick on, left, right (rad/s)
TICK_SIZE = TICK_WHEEL_RATES + 2

DIVERGED_M = 1e6  # m: a cart this far out (or a non-finite state) means the integration has blown up


@kernel
def sane(x: float, y: float, phi: float, theta3: float) -> bool:
    """Whether a plant state is finite and within DIVERGED_M of the origin (NaN fails every comparison)."""
    return abs(x) + abs(y) < DIVERGED_M and abs(phi) + abs(theta3) < DIVERGED_M


@kernel
def encoder_reading(angle: float, resolution: float) -> float:
    """What a joint encoder of ``resolution`` (rad per count; 0: exact) reads for the true angle (rad): the
    nearest whole count (ties to even)."""
    return resolution * np.rint(angle / resolution) if resolution > 0.0 else angle


def encoder_readings(angles: ArrayLike, resolution: float) -> Array:
    """``encoder_reading`` of each joint angle (rad) of an array, same shape."""
    a = np.asarray(angles, dtype=float)
    return np.array([encoder_reading(float(x), resolution) for x in a.ravel()]).reshape(a.shape)


@dataclass(frozen=True)
class EnergyLedger:
    """Energy bookkeeping since the start (J), a frozen snapshot.

    electrical_work: ∫ Σ V i dt delivered by the drives to the motors;
    resistive_loss: ∫ Σ R i² dt; friction_loss: ∫ Σ c θ̇² dt at the wheels;
    stop_loss: energy absorbed by the arm's hard stops;
    kinetic: cart, wheels, rotors and arm now; magnetic: ½ L Σ i² now;
    potential: the arm's gravitational energy gained since the start.
    """

    electrical_work: float
    resistive_loss: float
    friction_loss: float
    stop_loss: float
    kinetic: float
    magnetic: float
    potential: float
    slip_loss: float = 0.0  # work of the ground's friction on sliding wheels (built-in plant with slip)

    @property
    def stored(self) -> float:
        """Kinetic + magnetic + potential energy (J)."""
        return self.kinetic + self.magnetic + self.potential

    @property
    def dissipated(self) -> float:
        """Resistive + friction + stop + slip losses (J)."""
        return self.resistive_loss + self.friction_loss + self.stop_loss + self.slip_loss

    @property
    def balance_error(self) -> float:
        """Electrical work − (stored + dissipated) (J); zero for a conservative bookkeeping."""
        return self.electrical_work - self.stored - self.dissipated


@dataclass(frozen=True)
class WallContact:
    """The arm's contact with the wall over a run, as a plant with a contact model saw it (MuJoCo's): the
    largest normal force (N), the deepest the arm's axis went past the surface (mm; negative: it stopped
    short) and when it first touched (s)."""

    force_N: float
    depth_mm: float
    first_s: float


@runtime_checkable
class Plant(Protocol):
    """A plant advanced in fixed steps of ``dt``; state accessors return copies.

    ``advance`` runs many steps in one call between the simulation's events (the
    built-in plant in one compiled kernel); ``step`` is one of them.

    Wheel 1 is the left wheel, wheel 2 the right; the pose (x, y, φ) is the cart
    frame K in the world W (m, m, rad); θ3 the arm angle (rad, 0 horizontal).
    """

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        ...

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        ...

    @property
    def pose(self) -> Array:
        """(3,) x, y, φ of K in W (m, m, rad)."""
        ...

    @property
    def wheel_angles(self) -> Array:
        """(2,) θ1 left, θ2 right (rad)."""
        ...

    @property
    def wheel_rates(self) -> Array:
        """(2,) θ̇1, θ̇2 (rad/s)."""
        ...

    @property
    def theta3(self) -> float:
        """Arm angle (rad)."""
        ...

    @property
    def theta3_rate(self) -> float:
        """Arm rate (rad/s)."""
        ...

    @property
    def currents(self) -> Array:
        """(3,) motor currents left, right, arm (A)."""
        ...

    @property
    def voltages(self) -> Array:
        """(3,) voltages applied during the current step: left, right, arm (V)."""
        ...

    @property
    def energy(self) -> EnergyLedger:
        """Energy bookkeeping since the start."""
        ...

    @property
    def tip(self) -> Array:
        """(3,) the arm's true tip A in W (m), by the plant's own kinematics."""
        ...

    @property
    def terrain(self) -> Terrain | None:
        """The uneven ground the cart stands on (``ncsm.plant.terrain``), None when flat."""
        ...

    @property
    def wall_contact(self) -> WallContact | None:
        """The arm's contact with the wall so far, by a plant that models the wall as an obstacle (MuJoCo);
        None if it never touched or the plant's wall is only the safety check's plane (built-in)."""
        ...

    @property
    def tip_depth_mm(self) -> float | None:
        """The deepest the true tip went behind the target's surface plane so far (mm, 0 if it never did), by the
        plant's own kinematics at every step; None when ``ncsm.safety`` finds it from the recorded ticks."""
        ...

    @property
    def planar(self) -> bool:
        """Whether K is the level frame of ``pose`` (x, y, φ), so that a world point's K coordinates follow from
        the pose alone; False when the cart pitches and rolls (uneven ground, MuJoCo's contacts)."""
        ...

    def to_body(self, p_W: Array, d_W: Array) -> tuple[Array, Array]:
        """A point p_W (3,) and a direction d_W (3,) of W in K now, by the plant's true 3-D pose of the cart."""
        ...

    def observe(self) -> Array:
        """(OBS_SIZE,) pose, wheel angles and rates, θ3 and its rate, voltages (layout OBS_*), a fresh array."""
        ...

    def advance(self, n: int, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float,
                t_ref: float, plan: Quintic | None = None, every: int = 0, ticks: Array | None = None,
                wheels: WheelPlan | None = None, encoder_resolution: float = 0.0) -> bool:
        """Advance n steps of dt with held wheel-rate set points (2,) rad/s and the arm reference
        θ3_r(t) = theta3_ref + theta3_rate_ref·(t − t_ref) (rad, rad/s, s), sampled by the drives at servo
        instants.

        With ``every`` > 0, at every step k after the first with k % every == 0 (a control tick inside the
        window) the reference is first re-anchored to ``plan`` at that instant (if given), the wheel-rate set
        points become ``wheels.rates`` of the wheel encoders' readings there (if given; ``encoder_reading``
        at ``encoder_resolution``), and the next row of ``ticks`` (if given; TICK_SIZE columns, TICK_*
        layout) receives the time, the observation there, the reference (θ3_r, θ̇3_r) and the wheel-rate set
        points. That is a controller holding its command (``ncsm.control.interface.Command``), run without
        leaving the plant. Returns False once the state is no longer ``sane`` (the physics blew up).
        """
        ...

    def step(self, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float) -> None:
        """Advance one dt with wheel-rate set points (2,) rad/s and arm reference θ3_r (rad), θ̇3_r (rad/s)."""
        ...

