"""Physics of a still SINS-R1 block, written from the ICD (§1) and method.md §2 alone.

Conventions (stated once, used everywhere in this package):

* Local-level frame ``n`` is ENU: axis 1 east, 2 north, 3 up. Gravity ``g_n = [0, 0, -g]``, so the
  specific force of a still block is ``f_n = [0, 0, +g]``; Earth rate ``w_ie_n = W_ie [0, cos L, sin L]``.
* ``C_bn`` is the DCM body -> ENU (``x_n = C_bn @ x_b``).
* Attitude as aerospace Euler angles (roll, pitch, yaw, radians) in the usual NED 3-2-1 sense:
  yaw = heading of the body X axis clockwise from true north, pitch = elevation of body X above
  the horizon, roll = rotation about body X (right wing down positive). So a block at
  roll = pitch = yaw = 0 has X north, Y east, Z down. ``C_bNED = R3(yaw)' R2(pitch)' R1(roll)'``
  and ``C_bn = T @ C_bNED`` with ``T`` the NED -> ENU permutation.
* Gravity: WGS-84 normal gravity (Somigliana) with the second-order height correction.
* Drift: what the host's lab-compensated output reads in excess of the truth, per second
  (``drift_f_b`` m/s², ``drift_g_b`` rad/s). The correction that cancels it, and that a pre-launch
  session should find, is ``-drift``.

The lab set is kept simple (unit scale factors, zero misalignment and F, biases ``b_lab``,
``bg_lab``): with it method.md eq. 1/2 reads ``DV = dv + b_lab dt``, so the raw increment is
``dv = (f_b + drift_f_b - b_lab) dt + noise`` (likewise for the gyros).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

W_IE = 7.292115e-5  # rad/s, WGS-84 Earth rotation rate
A_WGS84 = 6378137.0  # m
F_WGS84 = 1.0 / 298.257223563
GM_WGS84 = 3.986004418e14  # m³/s²
G_EQUATOR = 9.7803253359  # m/s²
K_SOMIGLIANA = 0.00193185265241
E2_WGS84 = 0.00669437999013

DV_LSB = 1e-6  # m/s per count (ICD §1)
DTH_LSB = 1e-9  # rad per count

NOISE_BLOCK = 4096  # samples of noise drawn at a time

NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def normal_gravity(lat_rad: float, height_m: float) -> float:
    """WGS-84 normal gravity, m/s², at geodetic latitude ``lat_rad`` and ellipsoidal height ``height_m``."""
    s2 = np.sin(lat_rad) ** 2
    g0 = G_EQUATOR * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2_WGS84 * s2)
    b = A_WGS84 * (1.0 - F_WGS84)
    m = W_IE**2 * A_WGS84**2 * b / GM_WGS84
    h = height_m
    return float(g0 * (1.0 - 2.0 / A_WGS84 * (1.0 + F_WGS84 + m - 2.0 * F_WGS84 * s2) * h + 3.0 * h**2 / A_WGS84**2))


def _r1(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _r2(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _r3(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def C_bn_from_euler(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """DCM body -> ENU from NED 3-2-1 Euler angles (radians; see the module docstring)."""
    C_NEDb = _r1(roll) @ _r2(pitch) @ _r3(yaw)  # NED -> body
    return NED_TO_ENU @ C_NEDb.T


class StillBlockPhysics:
    """Raw increments of a still block, quantized with carry (ICD §1).

    Args:
        C_bn: DCM body -> ENU.
        lat_rad, height_m: the site.
        drift_f_b, drift_g_b: drift of the lab set, m/s² and rad/s (see module docstring).
        b_lab, bg_lab: the lab set's biases, m/s² and rad/s.
        vrw, arw: white noise, velocity random walk m/s/√s and angle random walk rad/√s.
        rng: seeded numpy Generator.
    """

    def __init__(
        self,
        C_bn: ArrayLike,
        lat_rad: float,
        height_m: float,
        drift_f_b: ArrayLike,
        drift_g_b: ArrayLike,
        b_lab: ArrayLike,
        bg_lab: ArrayLike,
        vrw: float,
        arw: float,
        rng: np.random.Generator,
    ) -> None:
        self.C_bn = np.asarray(C_bn, dtype=float)
        self.g = normal_gravity(lat_rad, height_m)
        f_n = np.array([0.0, 0.0, self.g])
        w_ie_n = W_IE * np.array([0.0, np.cos(lat_rad), np.sin(lat_rad)])
        self.f_b = self.C_bn.T @ f_n  # true specific force, body, m/s²
        self.w_ib_b = self.C_bn.T @ w_ie_n  # true angular rate, body, rad/s
        self.drift_f_b = np.asarray(drift_f_b, dtype=float)
        self.drift_g_b = np.asarray(drift_g_b, dtype=float)
        self.b_lab = np.asarray(b_lab, dtype=float)
        self.bg_lab = np.asarray(bg_lab, dtype=float)
        self.vrw = float(vrw)
        self.arw = float(arw)
        self.rng = rng
        self.turn_on_f = np.zeros(3)  # extra raw bias after a restart (new turn-on bias), m/s²
        self.turn_on_g = np.zeros(3)  # rad/s
        self._noise = np.zeros((0, 6))  # unit normal draws not used yet (drawn in fixed blocks)
        self.reset_carry()

    def reset_carry(self) -> None:
        """Power-up: the accumulators start empty."""
        self._carry_dv = np.zeros(3)
        self._carry_dth = np.zeros(3)

    @staticmethod
    def _quantize(exact_counts: NDArray[np.float64], carry: NDArray[np.float64]):
        """Whole counts of ``exact_counts`` (n, 3) with the remainder carried; returns (counts, carry)."""
        total = carry + np.cumsum(exact_counts, axis=0)
        emitted = np.floor(total)
        counts = np.diff(np.vstack([np.zeros((1, 3)), emitted]), axis=0)
        return counts.astype(np.int64), total[-1] - emitted[-1]

    def _unit_noise(self, n: int) -> NDArray[np.float64]:
        """The next ``n`` rows of unit normal draws (6 per sample). Drawn in fixed blocks, so
        sample k gets the same noise whatever the batch sizes the link asks for."""
        while len(self._noise) < n:
            self._noise = np.vstack([self._noise, self.rng.standard_normal((NOISE_BLOCK, 6))])
        out, self._noise = self._noise[:n], self._noise[n:]
        return out

    def next(self, n: int, dt: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The next ``n`` samples of length ``dt`` s: (dv counts (n, 3), dth counts (n, 3))."""
        raw_f = self.f_b + self.drift_f_b - self.b_lab + self.turn_on_f
        raw_w = self.w_ib_b + self.drift_g_b - self.bg_lab + self.turn_on_g
        z = self._unit_noise(n)
        dv = raw_f * dt + self.vrw * np.sqrt(dt) * z[:, :3]
        dth = raw_w * dt + self.arw * np.sqrt(dt) * z[:, 3:]
        c_dv, self._carry_dv = self._quantize(dv / DV_LSB, self._carry_dv)
        c_dth, self._carry_dth = self._quantize(dth / DTH_LSB, self._carry_dth)
        return c_dv, c_dth
