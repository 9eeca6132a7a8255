"""A constant-velocity Kalman filter (filterpy) over UWB position fixes, with outlier gating.

State x = [x, vx, y, vy] (metres, m/s, world frame): two independent per-axis [position, velocity]
blocks, so F and Q are block diagonal. F, H, Q and R are built here explicitly (filterpy 2.0.0's
`kinematic_kf` builds a wrong H). Process noise is continuous white-noise acceleration of spectral
density ACCEL_PSD per axis, integrated over each predict's dt: two predicts of dt/2 equal one of dt.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

# Ground robots cruise at 0.2 m/s and ramp at ~1 m/s^2 for 0.2 s. Tuned on a stop-and-go trajectory with
# the default UWB at 10 Hz: 0.01 keeps the lag on starts and stops under 5 cm (~0.2 s) while the noise
# left is 0.065 m (2D RMSE, raw 0.16 m) and 0.08 m/s; 0.02 trades 1 cm less lag for noisier velocity.
ACCEL_PSD = 0.01  # m^2/s^3, per axis
GATE_PROBABILITY = 0.997  # of a true fix passing the gate
GATE_CHI2 = -2.0 * math.log(1.0 - GATE_PROBABILITY)  # chi-square, 2 dof, inverse CDF: 11.62
MAX_REJECTIONS = 5  # consecutive gated fixes before re-initialising on the fix (kidnap, divergence)
INIT_SPEED_SIGMA_MPS = 0.5  # velocity std on (re-)initialisation: more than twice the top speed
# R's floor: below ~1 cm a ramp's unmodelled 5 mm per 0.1 s step would trip the gate on true fixes.
MIN_SIGMA_M = 0.01

H = np.array([[1.0, 0.0, 0.0, 0.0],
              [0.0, 0.0, 1.0, 0.0]])


def transition(dt_s: float) -> np.ndarray:
    """F for a constant-velocity step of dt_s, state [x, vx, y, vy]."""
    f = np.eye(4)
    f[0, 1] = f[2, 3] = dt_s
    return f


def process_noise(dt_s: float, accel_psd: float = ACCEL_PSD) -> np.ndarray:
    """Q for a step of dt_s: white-noise acceleration of spectral density accel_psd, per axis."""
    block = accel_psd * np.array([[dt_s**3 / 3.0, dt_s**2 / 2.0],
                                  [dt_s**2 / 2.0, dt_s]])
    q = np.zeros((4, 4))
    q[:2, :2] = q[2:, 2:] = block
    return q


class UwbFilter:
    """Filtered position and velocity of one robot from its UWB fixes (see the module docstring)."""

    def __init__(self, sigma_m: float = 0.10, accel_psd: float = ACCEL_PSD,
                 gate_chi2: float = GATE_CHI2, max_rejections: int = MAX_REJECTIONS) -> None:
        """A filter for fixes of std `sigma_m` per axis; it starts on the first fix."""
        self.sigma_m = max(float(sigma_m), MIN_SIGMA_M)
        self.accel_psd = float(accel_psd)
        self.gate_chi2 = float(gate_chi2)
        self.max_rejections = int(max_rejections)
        self.kf = KalmanFilter(dim_x=4, dim_z=2)
        self.kf.H = H.copy()
        self.kf.R = self.sigma_m**2 * np.eye(2)
        self.initialised = False
        self.consecutive_rejections = 0
        self.rejected = 0
        self.reinitialisations = 0
        self.last_mahalanobis2 = 0.0

    def _initialise(self, fix_x: float, fix_y: float) -> None:
        self.kf.x = np.array([[fix_x], [0.0], [fix_y], [0.0]])
        self.kf.P = np.diag([self.sigma_m**2, INIT_SPEED_SIGMA_MPS**2,
                             self.sigma_m**2, INIT_SPEED_SIGMA_MPS**2])
        self.initialised = True
        self.consecutive_rejections = 0

    def predict(self, dt_s: float) -> None:
        """Advance the state dt_s seconds (a dropout is a predict without an update)."""
        if dt_s < 0.0:
            raise ValueError(f"cannot predict backwards in time (dt_s = {dt_s!r})")
        if not self.initialised or dt_s == 0.0:
            return
        self.kf.predict(F=transition(dt_s), Q=process_noise(dt_s, self.accel_psd))

    def update(self, fix_x: float, fix_y: float) -> bool:
        """Fuse a fix; False when the gate rejects it as an outlier (re-initialises after a run)."""
        if not self.initialised:
            self._initialise(fix_x, fix_y)
            return True
        z = np.array([[fix_x], [fix_y]])
        innovation = z - H @ self.kf.x
        s = H @ self.kf.P @ H.T + self.kf.R
        self.last_mahalanobis2 = float((innovation.T @ np.linalg.solve(s, innovation))[0, 0])
        if self.last_mahalanobis2 > self.gate_chi2:
            self.rejected += 1
            self.consecutive_rejections += 1
            if self.consecutive_rejections >= self.max_rejections:
                # So many fixes in a row are not outliers: the robot moved unseen or the filter diverged.
                self._initialise(fix_x, fix_y)
                self.reinitialisations += 1
            return False
        self.kf.update(z)
        self.consecutive_rejections = 0
        return True

    @property
    def position(self) -> tuple[float, float]:
        """Estimated (x, y), metres."""
        return float(self.kf.x[0, 0]), float(self.kf.x[2, 0])

    @property
    def velocity(self) -> tuple[float, float]:
        """Estimated (vx, vy), m/s."""
        return float(self.kf.x[1, 0]), float(self.kf.x[3, 0])

    def velocity_along(self, yaw_rad: float) -> tuple[float, float]:
        """The estimated velocity's part along the heading `yaw_rad`, m/s: a differential drive moves
        only along it, and the filter's velocity across it (0.05 to 0.14 m/s at the default UWB) is noise."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        vx, vy = self.velocity
        along = vx * c + vy * s
        return along * c, along * s

    @property
    def position_sigma_m(self) -> float:
        """The largest standard deviation of the position estimate, m."""
        return largest_sigma(self.kf.P[0, 0], self.kf.P[0, 2], self.kf.P[2, 2])

    @property
    def position_covariance(self) -> np.ndarray:
        """2x2 covariance of (x, y), m^2 (a copy)."""
        return self.kf.P[np.ix_([0, 2], [0, 2])].copy()

    def estimate(self, yaw_rad: float, stamp_local_s: float) -> dict:
        """The /robots/<id>/estimate message (wetbed.Estimate) for this state, its velocity along `yaw_rad`."""
        if not self.initialised:
            raise RuntimeError("no estimate before the first UWB fix")
        (x, y), (vx, vy) = self.position, self.velocity_along(yaw_rad)
        return {
            "stamp_local_s": float(stamp_local_s),
            "x_m": x, "y_m": y, "vx_mps": vx, "vy_mps": vy,
            "yaw_rad": float(yaw_rad),
            "cov_xy": self.position_covariance.tolist(),
        }


def largest_sigma(var_x: float, cov_xy: float, var_y: float) -> float:
    """The largest standard deviation of a 2x2 covariance [[var_x, cov_xy], [cov_xy, var_y]]."""
    # The larger eigenvalue in closed form: numpy's eigvalsh costs ~20 us, paid per neighbour per tick.
    mean, half = 0.5 * (var_x + var_y), 0.5 * (var_x - var_y)
    return math.sqrt(max(mean + math.hypot(half, cov_xy), 0.0))
