"""Uneven ground: a smooth random height field and the cart's 3-D attitude on it (truth side).

The ground is h(x, y) = Σ_k a_k cos(kx_k x + ky_k y + ψ_k) (m, in W), K plane waves of random direction
and phase whose wavelengths are drawn in the octave band [λ/√2, λ√2] around ``terrain_wavelength_m``
λ, each of amplitude A/√K: the field's RMS height is A/√2, that of one sinusoid of amplitude
A = ``terrain_amplitude_m``. The wall and B do not move: B's z stays its height above the ground's
datum z = 0.

The cart stands on three point contacts: the driven wheels' feet at (0, ±b/2, 0) in K and a caster's at
(``caster_x``, 0, 0). Its attitude follows from their heights: K = (x, y, z) with z the mean of the
wheels' heights, R_WK = R_z(φ) R_y(pitch) R_x(roll), pitch positive nose down, roll positive left side
up (``attitude``). The planar pose (x, y, φ) stays the plant's state; (z, pitch, roll) are a function of
it. Flat ground is ``None``, not a terrain of amplitude 0: nothing changes on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ncsm.geometry import cart_to_world, pairwise
from ncsm.jit import kernel

Array = NDArray[np.float64]

N_WAVES = 16  # plane waves in a drawn field: enough that no direction dominates, cheap to sum per step
_MAX_PASSES = 30  # fixed-point passes placing the contacts on the ground (the error shrinks by ≈ the slope per pass)
_SETTLED = 1e-13  # m and rad: a pass that moves the attitude less than this ends the iteration


@kernel
def height(waves: Array, x: float, y: float) -> tuple[float, float, float]:
    """h(x, y) (m) and its gradient (∂h/∂x, ∂h/∂y) of the field with ``waves`` rows (kx, ky, ψ, a)."""
    h = hx = hy = 0.0
    for k in range(waves.shape[0]):
        kx, ky, psi, a = waves[k, 0], waves[k, 1], waves[k, 2], waves[k, 3]
        arg = kx * x + ky * y + psi
        c, s = math.cos(arg), math.sin(arg)
        h += a * c
        hx -= a * kx * s
        hy -= a * ky * s
    return h, hx, hy


@kernel
def height_grid(waves: Array, xs: Array, ys: Array) -> Array:
    """h (len(ys), len(xs)) in m at the points (xs[j], ys[i]) of a grid (MuJoCo's height field is sampled from it)."""
    out = np.empty((ys.shape[0], xs.shape[0]))
    for i in range(ys.shape[0]):
        for j in range(xs.shape[0]):
            out[i, j] = height(waves, xs[j], ys[i])[0]
    return out


@kernel
def ground_load(waves: Array, track: float, x: float, y: float, phi: float) -> tuple[float, float, float]:
    """The height z_g (m) the cart's weight stands at, the mean of the ground under the wheels' feet at
    (x, y) ± (b/2)(−sin φ, cos φ), and its derivatives along the heading (∂z_g/∂s, 1) and in yaw (∂z_g/∂φ,
    m/rad): the potential energy m g z_g the built-in plant's slope forces derive from."""
    c, s = math.cos(phi), math.sin(phi)
    half = 0.5 * track
    hL, hxL, hyL = height(waves, x - half * s, y + half * c)
    hR, hxR, hyR = height(waves, x + half * s, y - half * c)
    dz_ds = 0.5 * ((hxL + hxR) * c + (hyL + hyR) * s)
    dz_dphi = -0.5 * half * ((hxL - hxR) * c + (hyL - hyR) * s)
    return 0.5 * (hL + hR), dz_ds, dz_dphi


@kernel
def attitude(waves: Array, caster_x: float, track: float, x: float, y: float, phi: float) -> tuple[float, float,
                                                                                                     float]:
    """(z, pitch, roll) of K (m, rad, rad) for the planar pose (x, y, φ) with all three contacts on the ground:
    z = (h_L + h_R)/2, sin(roll) = (h_L − h_R)/(b cos pitch), sin(pitch) = (z − h_C)/x_c, iterated with the
    contacts' horizontal positions as the tilt moves them, until a pass changes nothing (slopes of 0.2: ≈ 12
    passes; 0.05: 5)."""
    c, s = math.cos(phi), math.sin(phi)
    half = 0.5 * track
    z = pitch = roll = 0.0
    for _ in range(_MAX_PASSES):
        before = (z, pitch, roll)
        sp, cp, sr, cr = math.sin(pitch), math.cos(pitch), math.sin(roll), math.cos(roll)
        # Contacts in a frame yawed by φ (R_y R_x of the body points), then rotated into W.
        lx, ly = half * sr * sp, half * cr  # left wheel; the right one is its mirror (−lx, −ly)
        hL = height(waves, x + c * lx - s * ly, y + s * lx + c * ly)[0]
        hR = height(waves, x - c * lx + s * ly, y - s * lx - c * ly)[0]
        hC = height(waves, x + c * caster_x * cp, y + s * caster_x * cp)[0]
        z = 0.5 * (hL + hR)
        pitch = math.asin((z - hC) / caster_x)
        roll = math.asin((hL - hR) / (track * math.cos(pitch)))
        if abs(z - before[0]) + abs(pitch - before[1]) + abs(roll - before[2]) < _SETTLED:
            break
    return z, pitch, roll


@kernel
def body_rotation(phi: float, pitch: float, roll: float) -> Array:
    """R_WK (3, 3) = R_z(φ) R_y(pitch) R_x(roll): columns are K's axes in W."""
    cf, sf = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = cf * cp, cf * sp * sr - sf * cr, cf * sp * cr + sf * sr
    R[1, 0], R[1, 1], R[1, 2] = sf * cp, sf * sp * sr + cf * cr, sf * sp * cr - cf * sr
    R[2, 0], R[2, 1], R[2, 2] = -sp, cp * sr, cp * cr
    return R


@kernel
def _to_world(waves: Array, caster_x: float, track: float, pose: Array, p_K: Array) -> Array:
    out = np.empty((pose.shape[0], 3))
    for n in range(pose.shape[0]):
        z, pitch, roll = attitude(waves, caster_x, track, pose[n, 0], pose[n, 1], pose[n, 2])
        R = body_rotation(pose[n, 2], pitch, roll)
        for i in range(3):
            out[n, i] = R[i, 0] * p_K[n, 0] + R[i, 1] * p_K[n, 1] + R[i, 2] * p_K[n, 2]
        out[n, 0] += pose[n, 0]
        out[n, 1] += pose[n, 1]
        out[n, 2] += z
    return out


@kernel
def _to_body(waves: Array, caster_x: float, track: float, pose: Array, p_W: Array, d_W: Array) -> Array:
    """A point p_W (3,) and a direction d_W (3,) of W in the tilted K of the planar pose (x, y, φ): rows (2, 3)."""
    z, pitch, roll = attitude(waves, caster_x, track, pose[0], pose[1], pose[2])
    R = body_rotation(pose[2], pitch, roll)
    d = np.array([p_W[0] - pose[0], p_W[1] - pose[1], p_W[2] - z])
    out = np.empty((2, 3))
    for i in range(3):
        out[0, i] = R[0, i] * d[0] + R[1, i] * d[1] + R[2, i] * d[2]
        out[1, i] = R[0, i] * d_W[0] + R[1, i] * d_W[1] + R[2, i] * d_W[2]
    return out


@dataclass(frozen=True)
class Terrain:
    """A height field (``waves``: (K, 4) rows kx, ky (rad/m), phase ψ (rad), amplitude a (m)) and the
    cart's contact geometry on it: the track b and the caster's x in K (m, behind the axle: < 0)."""

    waves: Array
    track: float
    caster_x: float

    def __post_init__(self) -> None:
        w = np.ascontiguousarray(self.waves, dtype=float)
        if w.ndim != 2 or w.shape[1] != 4:
            raise ValueError(f"waves must be (K, 4) rows kx, ky, phase, amplitude, got shape {w.shape}")
        if not self.caster_x < 0.0 or not self.track > 0.0:
            raise ValueError(f"caster_x must be < 0 and track > 0, got {self.caster_x}, {self.track}")
        w.setflags(write=False)
        object.__setattr__(self, "waves", w)

    @classmethod
    def draw(cls, amplitude_m: float, wavelength_m: float, track: float, caster_x: float,
             rng: np.random.Generator) -> Terrain:
        """A field of ``N_WAVES`` waves: directions and phases uniform, wavelengths log-uniform in
        [λ/√2, λ√2], each amplitude A/√K (RMS height A/√2)."""
        direction = rng.uniform(0.0, 2.0 * math.pi, N_WAVES)
        wavelength = wavelength_m * np.exp(rng.uniform(-0.5, 0.5, N_WAVES) * math.log(2.0))
        phase = rng.uniform(0.0, 2.0 * math.pi, N_WAVES)
        k = 2.0 * math.pi / wavelength
        waves = np.stack([k * np.cos(direction), k * np.sin(direction), phase,
                          np.full(N_WAVES, amplitude_m / math.sqrt(N_WAVES))], axis=1)
        return cls(waves, track, caster_x)

    def height(self, x: float, y: float) -> float:
        """h(x, y) (m)."""
        return height(self.waves, float(x), float(y))[0]

    def ground_load(self, pose: Array) -> tuple[float, float, float]:
        """(z_g, ∂z_g/∂s, ∂z_g/∂φ) at the planar pose (``ground_load``)."""
        return ground_load(self.waves, self.track, float(pose[0]), float(pose[1]), float(pose[2]))

    def attitude(self, pose: Array) -> tuple[float, float, float]:
        """(z, pitch, roll) (m, rad, rad) of K at the planar pose (x, y, φ) (``attitude``)."""
        return attitude(self.waves, self.caster_x, self.track, float(pose[0]), float(pose[1]), float(pose[2]))

    def to_world(self, pose: Array, p_K: Array) -> Array:
        """Points p_K (..., 3) in the tilted K of the planar poses (..., 3) to W (as ``cart_to_world``)."""
        return pairwise(lambda P, Q: _to_world(self.waves, self.caster_x, self.track, P, Q), pose, p_K)

    def to_body(self, pose: Array, p_W: Array, d_W: Array) -> tuple[Array, Array]:
        """A point p_W (3,) and a direction d_W (3,) of W in the tilted K of one planar pose (3,)."""
        out = _to_body(self.waves, self.caster_x, self.track, np.asarray(pose, dtype=float),
                       np.asarray(p_W, dtype=float), np.asarray(d_W, dtype=float))
        return out[0], out[1]

    def contacts_K(self) -> Array:
        """(3, 3) the contacts in K: left wheel, right wheel, caster."""
        b = 0.5 * self.track
        return np.array([[0.0, b, 0.0], [0.0, -b, 0.0], [self.caster_x, 0.0, 0.0]])


def body_to_world(terrain: Terrain | None, pose: Array, p_K: Array) -> Array:
    """Points p_K (..., 3) of K to W for planar poses (..., 3): tilted on ``terrain``, level when it is None."""
    return cart_to_world(pose, p_K) if terrain is None else terrain.to_world(pose, p_K)
