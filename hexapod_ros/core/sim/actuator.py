"""Six electric actuators (motor + ball screw) with their servo loop, encoders and hard stops.

Plant, per leg i (SI units, state in *real* leg length, joint centre to joint centre):

    m_eff * x'' = F_motor - F_load - c * v - F_c * tanh(v / v_c)
    m_eff = m_moving + J_rotor * (2 pi / lead)^2            (reflected rotor inertia)
    F_motor = clip(F_cmd, -F_max, F_max)                     (current limit of the drive)

F_load is the axial force the leg must carry (the platform's weight through the statics, given
by the caller). Integration: semi-implicit Euler on `substeps` steps per servo period, force held
(zero-order hold, as a digital drive does). Hard stops: a leg reaching a physical end stops dead
(inelastic impact), and the bank reports it.

Controller (the drive's cascade, at the servo rate, in the controller's own length units as the
encoder reports them):

    v_ref = v_ff + Kp * (x_d - x_meas)                       (position loop, P)
    F_cmd = m_hat * a_ff + c_hat * v_ff + Kv * (v_ref - v_meas) + Ki * integral(v_ref - v_meas)

with v_meas the backward difference of the encoder, v_ref clipped to the velocity limit and
conditional-integration anti-windup while the force saturates. Encoders: quantised to
`encoder_resolution`, plus white noise of `encoder_noise` (1 sigma).

One period runs in a compiled kernel (core.kernels.actuator_step, about a microsecond); `step_reference`
is its numpy twin, which the tests hold it against.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hexapod_ros.core.errors import ConfigurationError, RequestError
from hexapod_ros.core.model.as_built import ActuatorErrors
from hexapod_ros.core.types import FloatArray

if TYPE_CHECKING:
    from hexapod_ros.core import kernels
else:
    from hexapod_ros.core.compiled import kernels  # numba loads at the first kernel call


@dataclass(frozen=True)
class ActuatorParams:
    """Electric actuator and drive parameters, SI. Defaults: a MOOG-class electric leg carrying a
    2.5 t platform (rotor 1.2e-3 kg m^2, 10 mm lead, 15 kN peak, 0.5 m/s)."""

    moving_mass: float = 350.0  # kg per leg: rod, nut and the leg's share of the platform
    rotor_inertia: float = 1.2e-3  # kg m^2
    screw_lead: float = 0.010  # m per revolution
    max_force: float = 15_000.0  # N, drive current limit through the screw
    max_velocity: float = 0.5  # m/s, drive velocity limit
    viscous_friction: float = 1_500.0  # N s/m
    coulomb_friction: float = 300.0  # N
    coulomb_velocity: float = 1e-3  # m/s, smoothing of the Coulomb term
    encoder_resolution: float = 0.5e-6  # m per count
    encoder_noise: float = 0.2e-6  # m, 1 sigma
    position_gain: float = 150.0  # 1/s (Kp)
    velocity_bandwidth: float = 80.0  # Hz: Kv = m_hat * 2 pi * bandwidth
    integral_corner: float = 8.0  # Hz: Ki = Kv * 2 pi * corner
    substeps: int = 2

    def __post_init__(self) -> None:
        positive = ("moving_mass", "rotor_inertia", "screw_lead", "max_force", "max_velocity", "encoder_resolution",
                    "position_gain", "velocity_bandwidth", "coulomb_velocity")
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigurationError(f"actuator.{name} must be a finite positive number, got {v!r}")
        for name in ("viscous_friction", "coulomb_friction", "encoder_noise", "integral_corner"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigurationError(f"actuator.{name} must be finite and >= 0, got {v!r}")
        if int(self.substeps) < 1:
            raise ConfigurationError(f"actuator.substeps must be >= 1, got {self.substeps!r}")

    @property
    def effective_mass(self) -> float:
        """Moving mass plus reflected rotor inertia, kg."""
        return float(self.moving_mass + self.rotor_inertia * (2.0 * np.pi / self.screw_lead) ** 2)

    @property
    def velocity_gain(self) -> float:
        return float(self.effective_mass * 2.0 * np.pi * self.velocity_bandwidth)

    @property
    def integral_gain(self) -> float:
        return float(self.velocity_gain * 2.0 * np.pi * self.integral_corner)


class ActuatorBank:
    """Six actuators, their drives and encoders. State in real lengths (m) and velocities (m/s).

    `hard_stop_min/max` (6,) are the physical ends of travel in real length.
    """

    def __init__(self, params: ActuatorParams, errors: ActuatorErrors, hard_stop_min: FloatArray,
                 hard_stop_max: FloatArray, initial_real: FloatArray, servo_period: float,
                 rng: np.random.Generator | None = None, lost_motion: FloatArray | None = None,
                 settling: FloatArray | None = None) -> None:
        """lost_motion (6,) m; settling (3, 6): omega (rad/s), zeta, friction acceleration (m/s^2) per leg
        (core.model.as_built.Settling.kernel_rows); None: no lost motion, rigid rods."""
        if not (np.isfinite(servo_period) and 0 < servo_period <= 0.01):
            raise ConfigurationError(f"servo_period must be in (0, 0.01] s, got {servo_period!r}")
        self.p = params
        self.errors = errors
        self.dt = float(servo_period)
        self.stop_min = np.asarray(hard_stop_min, dtype=np.float64).copy()
        self.stop_max = np.asarray(hard_stop_max, dtype=np.float64).copy()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.x = np.clip(np.asarray(initial_real, dtype=np.float64).copy(), self.stop_min, self.stop_max)
        self.v = np.zeros(6)
        self.force = np.zeros(6)
        self.integral = np.zeros(6)
        self.at_hard_stop = np.zeros(6, dtype=bool)
        self._m = params.effective_mass
        self._kv = params.velocity_gain
        self._ki = params.integral_gain
        self.measured = self.read_encoder()
        self._prev_measured = self.measured.copy()
        self.measured_velocity = np.zeros(6)
        self.at_hard_stop = np.zeros(6, dtype=np.bool_)
        play = np.zeros(6) if lost_motion is None else np.asarray(lost_motion, dtype=np.float64)
        settle = np.zeros((3, 6)) if settling is None else np.asarray(settling, dtype=np.float64).reshape(3, 6)
        self._length_map = np.ascontiguousarray(np.vstack([errors.length_map, play[None], settle]), dtype=np.float64)
        #: (3, 6): the rods' real lengths (m), their velocities (m/s) and their rest lengths (m: the nut's, x,
        #: within the lost motion); the rods carry the joints (core.kernels.rod_settle)
        self.rod_state = np.ascontiguousarray(np.vstack([self.x, np.zeros(6), self.x]))
        self._kernel_params = np.array([self._m, params.position_gain, self._kv, self._ki, params.max_velocity,
                                        params.max_force, params.viscous_friction, params.coulomb_friction,
                                        params.coulomb_velocity, self.dt, float(params.substeps),
                                        params.encoder_resolution])
        self._noise = np.zeros((0, 6))
        self._noise_k = 0

    @property
    def rod(self) -> FloatArray:
        """The rods' real lengths (6,), m: what carries the joints."""
        return np.asarray(self.rod_state[0])

    def set_params(self, params: ActuatorParams) -> None:
        """New drive gains and limits at run time (the controller's tuning). Bumpless: the integral
        state is rescaled so that the integral force (the load held at rest) is the same with the new
        integral gain; with Ki = 0 the velocity loop holds the load alone. The plant parameters
        (moving mass, rotor inertia, screw lead, friction, encoder) are the machine's and must not
        change: refused."""
        fixed = ("moving_mass", "rotor_inertia", "screw_lead", "viscous_friction", "coulomb_friction",
                 "coulomb_velocity", "encoder_resolution", "encoder_noise", "substeps")
        changed = [n for n in fixed if getattr(params, n) != getattr(self.p, n)]
        if changed:
            raise ConfigurationError(f"actuator.{', actuator.'.join(changed)}: properties of the machine, not of its "
                                     "controller; they change only when the driver is configured again")
        ki_new = params.integral_gain
        if ki_new > 0:
            self.integral *= self._ki / ki_new
        self.p = params
        self._kv, self._ki = params.velocity_gain, ki_new
        self._kernel_params[1:6] = [params.position_gain, self._kv, self._ki, params.max_velocity, params.max_force]

    # ---------------------------------------------------------------- sensing
    def read_encoder(self) -> FloatArray:
        """Encoder positions (6,) in controller units (m): the commanded-equivalent of the real
        length, quantised, with noise."""
        ideal = self.errors.commanded_from_real(self.x)
        if self.p.encoder_noise > 0:
            ideal = ideal + self.rng.normal(0.0, self.p.encoder_noise, 6)
        res = self.p.encoder_resolution
        return np.round(ideal / res) * res

    # ---------------------------------------------------------------- one servo period
    def step(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray, servo_on: bool) -> None:
        """Advance one servo period. x_d, v_d, a_d (6,): desired position, velocity, acceleration
        in controller units; load (6,) N axial load. servo_on False = drive off, brake holding.
        The period runs in the compiled kernel core.kernels.actuator_step (the model above)."""
        if self._noise_k >= self._noise.shape[0]:
            self._draw_noise()
        self._prev_measured = self.measured.copy()
        kernels.actuator_step(self.x, self.v, self.force, self.integral, self.measured, self.measured_velocity,
                      self.at_hard_stop, np.ascontiguousarray(x_d, dtype=np.float64),
                      np.ascontiguousarray(v_d, dtype=np.float64), np.ascontiguousarray(a_d, dtype=np.float64),
                      np.ascontiguousarray(load, dtype=np.float64), bool(servo_on), self._noise[self._noise_k],
                      self._kernel_params, self._length_map, self.stop_min, self.stop_max, self.rod_state)
        self._noise_k += 1

    def steps(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray, servo_on: bool
              ) -> tuple[int, FloatArray, FloatArray, FloatArray, FloatArray]:
        """n periods in one kernel call with desired states x_d, v_d, a_d (n, 6): the same periods as n
        calls of `step`. Returns (periods run: fewer when one ends at a hard stop, tracking error before
        each (n,), encoder (n, 6), encoder velocity (n, 6), force (n, 6) after each)."""
        n = x_d.shape[0]
        noise = np.empty((n, 6))
        k = 0
        while k < n:  # the noise stream, as `step` takes it
            if self._noise_k >= self._noise.shape[0]:
                self._draw_noise()
            m = min(n - k, self._noise.shape[0] - self._noise_k)
            noise[k : k + m] = self._noise[self._noise_k : self._noise_k + m]
            self._noise_k += m
            k += m
        meas, vel, frc, err = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6)), np.empty(n)
        self._prev_measured = self.measured.copy()
        done = kernels.actuator_steps(self.x, self.v, self.force, self.integral, self.measured, self.measured_velocity,
                              self.at_hard_stop, x_d, v_d, a_d, np.ascontiguousarray(load, dtype=np.float64),
                              bool(servo_on), noise, self._kernel_params, self._length_map, self.stop_min,
                              self.stop_max, self.rod_state, meas, vel, frc, err)
        if done < n:
            self._noise_k = max(0, self._noise_k - (n - done))  # noise not used stays for the next period
        if done >= 2:
            self._prev_measured = meas[done - 2].copy()
        return done, err[:done], meas[:done], vel[:done], frc[:done]

    def step_reference(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray,
                       servo_on: bool) -> None:
        """The same period in numpy (the kernel's independent twin, for tests); same noise stream."""
        p = self.p
        if self._noise_k >= self._noise.shape[0]:
            self._draw_noise()
        x_start = self.x.copy()
        if servo_on:
            v_ref = np.clip(v_d + p.position_gain * (x_d - self.measured), -p.max_velocity, p.max_velocity)
            ev = v_ref - self.measured_velocity
            f_cmd = self._m * a_d + p.viscous_friction * v_d + self._kv * ev + self._ki * self.integral
            saturated = np.abs(f_cmd) >= p.max_force
            # conditional integration: do not wind up while the drive is at its current limit
            self.integral = self.integral + np.where(saturated & (np.sign(ev) == np.sign(f_cmd)), 0.0, ev * self.dt)
            self.force = np.clip(f_cmd, -p.max_force, p.max_force)
            h = self.dt / p.substeps
            for _ in range(p.substeps):
                acc = (self.force - load - p.viscous_friction * self.v
                       - p.coulomb_friction * np.tanh(self.v / p.coulomb_velocity)) / self._m
                self.v = self.v + acc * h
                self.x = self.x + self.v * h
            low = self.x < self.stop_min
            high = self.x > self.stop_max
            hit = low | high
            if np.any(hit):
                self.x = np.clip(self.x, self.stop_min, self.stop_max)
                self.v = np.where(hit, 0.0, self.v)
            self.at_hard_stop = hit
        else:
            self.v = np.zeros(6)
            self.force = np.zeros(6)
            self.integral = np.zeros(6)
            self.at_hard_stop = np.zeros(6, dtype=bool)
        self._settle_reference(x_start)
        self._prev_measured = self.measured
        ideal = self.errors.commanded_from_real(self.x) + self._noise[self._noise_k]
        self._noise_k += 1
        res = self.p.encoder_resolution
        self.measured = np.round(ideal / res) * res
        self.measured_velocity = (self.measured - self._prev_measured) / self.dt

    def _settle_reference(self, x_start: FloatArray) -> None:
        """The rods over the period just run, in numpy (core.kernels.rod_settle's twin)."""
        lm, n = self._length_map, self.p.substeps
        half, w, zeta, fa = 0.5 * lm[5], lm[6], lm[7], lm[8]
        r, u, rest = (self.rod_state[k].copy() for k in range(3))
        h = self.dt / n
        rigid = w == 0.0
        for s in range(n):
            nut = x_start + (self.x - x_start) * (s + 1) / n
            rest_new = np.clip(rest, nut - half, nut + half)
            f = w**2 * (rest_new - r) + 2.0 * zeta * w * ((rest_new - rest) / h - u)
            rest = rest_new
            stuck = (u == 0.0) & (np.abs(f) <= fa)
            direction = np.where(u == 0.0, np.sign(f), np.sign(u))
            u_new = u + (f - fa * direction) * h
            u_new = np.where((u != 0.0) & (u_new * u < 0.0), 0.0, u_new)
            u = np.where(stuck, 0.0, u_new)
            r = r + u * h
        self.rod_state[:] = np.where(rigid, np.vstack([rest, np.zeros(6), rest]), np.vstack([r, u, rest]))

    def _draw_noise(self) -> None:
        """Encoder noise for the next periods, drawn in blocks (one generator call per second of servo)."""
        sigma = self.p.encoder_noise
        self._noise = self.rng.normal(0.0, sigma, (1000, 6)) if sigma > 0 else np.zeros((1000, 6))
        self._noise_k = 0

    def reset_servo(self) -> None:
        """Clear the integrator (on enable), so a drive starts from rest without a stored push."""
        self.integral = np.zeros(6)
        self.measured_velocity = np.zeros(6)
        self._prev_measured = self.measured.copy()

    def release_brakes(self, load: FloatArray) -> None:
        """Enable (the DriveBackend's): the servo from rest, its integrator preset to hold `load` (6,) N, as drives
        preset the holding force on brake release (the legs do not sag). Without an integral term (integral_corner
        0) there is nothing to preset: the position loop takes the load with a static error."""
        self.reset_servo()
        ki = self.p.integral_gain
        self.integral = np.asarray(load, dtype=np.float64) / ki if ki > 0 else np.zeros(6)

    def set_gains(self, params: object) -> None:
        """New drive gains at run time (the DriveBackend's): set_params."""
        if not isinstance(params, ActuatorParams):
            raise RequestError(f"the simulated drives' gains are ActuatorParams, got {type(params).__name__}")
        self.set_params(params)
