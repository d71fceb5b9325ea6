"""A PX4-like quadrotor: RotorPy's rigid body driven at the rotor level by PX4's control cascade.

:class:`Px4Plant` is a :class:`~lodwlib.sim.plant.Plant` (optional extra ``lodwlib[rotorpy]``)
that flies what PX4 flies in offboard mode: RotorPy's ``Multirotor`` with
``control_abstraction='cmd_motor_speeds'`` (rotor speeds are the only input; RotorPy's rotor lag
``tau_m`` and its aerodynamics are on), in front of it PX4's multicopter cascade written after
PX4's sources (``docs/px4-plant.md`` names the files and commits), run at every integration step
(the simulation steps at 600 Hz; at least :data:`MIN_RATE` is required):

1. **Sensors.** The body rate is the true one through PX4's gyro low-pass (``IMU_GYRO_CUTOFF``,
   2nd-order Butterworth, ``math::LowPassFilter2p``); the angular acceleration for the D term is
   the difference of the unfiltered rate through its own low-pass (``IMU_DGYRO_CUTOFF``). The
   attitude is the true one (an estimator's error is a sensor model's business, not the plant's).
2. **Attitude** (``mode="attitude"``; ``AttitudeControl::update`` of ``mc_att_control``): the
   reduced attitude ``q_red`` turns the body z axis onto the commanded one, the full command's
   remaining yaw is scaled by ``MC_YAW_WEIGHT``, ``q_e = q^-1 q_d``, the rate setpoint is
   ``w_sp = K . 2 Im(q_e)`` (``K = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT)``), plus
   the yaw-rate feed-forward ``R^T e_z r``, clipped to ``MC_ROLLRATE_MAX``, ``MC_PITCHRATE_MAX``,
   ``MC_YAWRATE_MAX``.  In ``mode="rate"`` the commanded body rate is the rate setpoint itself
   (PX4's offboard rate mode writes ``vehicle_rates_setpoint`` directly: no attitude loop, no
   rate clip).
3. **Body rate PID** (``RateControl::update``): ``tau = P e + I_int - D dw/dt + FF w_sp`` with
   ``P, I, D = K_rate * (MC_*RATE_P, _I, _D)``, in PX4's normalised torque; the integral grows by
   ``i_factor I e dt`` (``i_factor = max(0, 1 - (e / 400 deg/s)^2)``), not in a direction the
   allocator reported saturated (anti-windup), clipped to ``MC_*_INT_LIM``.
4. **Control allocation** (``ControlAllocationSequentialDesaturation``, ``MC_AIRMODE``):
   :class:`Px4Allocator`, the normalised pseudo-inverse of the vehicle's effectiveness and PX4's
   sequential desaturation (airmode off, PX4's default: the collective is only ever *reduced*
   to fit the roll/pitch moment, yaw is mixed last and given up first; roll/pitch are cut only
   when a rotor would have to go below zero, which reducing thrust cannot fix), clipped to
   ``[0, 1]``.
5. **Motors.** The actuator value ``u_i`` (a fraction of the rotor's maximum thrust) goes
   through PX4's thrust model inverse (``THR_MDL_FAC``: ``rel_thrust = f s^2 + (1 - f) s`` of
   the signal ``s``) to an ESC that sets the rotor speed ``w_i = w_min + (w_max - w_min) s``,
   clipped; with ``THR_MDL_FAC = 1`` and ``w_min = 0`` (the defaults) the rotor thrust is
   exactly ``u_i T_rotor_max``, i.e. ``w_i = sqrt(T_i / k_eta)``.  RotorPy then lags the rotor
   speeds with ``tau_m`` and integrates the body (one RK4 step, :func:`rk4_step`).

**Thrust.** :meth:`Px4Plant.step` takes the collective thrust in newtons, as every plant does.
A flight-stack bridge hands PX4 a normalised collective thrust instead: it converts through its
*estimate* of the hover thrust, ``u = clip(f / (m g) * h_est, 0, 1)``, and PX4's allocator turns
``u`` into ``u T_max`` (linear, the thrust model above).  ``h_est = h (1 + e)`` where ``h = m g /
T_max`` is the true hover thrust and ``e`` is drawn uniformly in ``+-hover_thrust_error`` from the
plant's generator (or fixed by ``hover_thrust_bias``): with ``e = +0.1`` every command is flown
10 % stronger.

**Torque scaling.** PX4's rate gains act on normalised torque; what a unit of it is in N m follows
from the allocator's normalisation of the vehicle's geometry (``Px4Allocator.torque_scale``): for
a symmetric X quad with arm ``L`` (centre to rotor) and maximum rotor thrust ``T_r``, a unit roll
or pitch torque is ``2 L T_r`` and a unit yaw torque is ``4 k T_r`` (``k = k_m / k_eta``).

Frames: the lodwlib conventions (world ENU, body FLU, quaternions ``[x, y, z, w]``); PX4 works
in NED/FRD.  The attitude and rate laws are the same written in either (the gains are per axis
and symmetric), so they are evaluated in FLU; the allocator works in PX4's FRD axes, so that its
"only reduce the thrust" steps are PX4's literally.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_float, as_positive_float, as_vector3
from ..config import SettingsBase
from ..constants import GRAVITY
from ..errors import InvalidInputError
from .plant import PlantState
from .rotorpy_plant import rk4_step, rotorpy_plant_state, rotorpy_wind

__all__ = [
    "MIN_RATE",
    "MODES",
    "Px4Allocator",
    "Px4PlantFactory",
    "Px4Params",
    "Px4Plant",
    "Px4Vehicle",
    "px4_attitude_rate",
    "px4_parameters",
]

#: The lowest cascade (= integration) rate the plant accepts, Hz: PX4 runs its attitude loop at the
#: estimator's rate (about 250 Hz) and its rate loop at the gyro's (400 Hz and up).
MIN_RATE: float = 250.0
#: Offboard modes: ``"attitude"`` (attitude quaternion + thrust, at most a yaw rate) and ``"rate"``
#: (body rates + thrust).
MODES = ("attitude", "rate")

Vec3 = tuple[float, float, float]

_DT_MAX = 1.0 / MIN_RATE * (1.0 + 1e-9)
_SQRT_HALF = math.sqrt(0.5)
#: PX4's ``FLT_EPSILON`` (the saturation flags, the thrust model).
_FLT_EPS = 1.1920929e-07
#: ``computeDesaturationGain`` skips actuators whose entry in the desaturation vector is this weak.
_WEAK_EFFECTIVENESS = 0.2
#: PX4's ``i_factor`` rate-error scale (``math::radians(400.f)``).
_I_FACTOR_RATE = math.radians(400.0)
#: PX4 zeroes mix entries below this (``normalizeControlAllocationMatrix``).
_MIX_ZERO = 1e-3
#: Extra headroom PX4 grants yaw above the actuator maximum (``mixYaw``: 15 %).
_YAW_HEADROOM = 0.15


@dataclass(frozen=True)
class Px4Vehicle(SettingsBase):
    """The pinned airframe of :class:`Px4Plant`: a 1 kg X quadrotor on 5-inch propellers.

    Every value is an assumption about one plausible vehicle, chosen so that the shipped library's
    limits fit inside it (``docs/px4-plant.md`` has the table, ``scripts/bench_px4_plant.py``
    prints the derived figures); none is a measurement of a real airframe.

    Parameters
    ----------
    mass : kg
        1.0: the sagittal plant's and RotorPy's ``px4_sihsim_quadx`` (PX4 SIH) mass.
    inertia : (3,) kg m^2
        ``(Ixx, Iyy, Izz)`` = (2.5e-3, 2.5e-3, 4.5e-3): four 35 g motor+propeller sets at the arm
        tips give (1.1e-3, 1.1e-3, 2.2e-3), a 0.86 kg central stack of 0.10 x 0.10 x 0.05 m
        (0.9e-3, 0.9e-3, 1.4e-3); rounded up by ~25 % for arms, wiring and a camera (and equal to
        the sagittal plant's roll inertia).
    arm_length : m
        0.125, centre to rotor: a 250 mm (motor-to-motor diagonal) 5-inch frame.
    thrust_to_weight : -
        3.0 at full rotor speed: the planner's ``VehicleLimits.thrust_to_weight`` 2.5 plus
        headroom for the roll/pitch moment at full collective.
    rotor_speed_max, rotor_speed_min : rad/s
        2500 (about 24 000 rpm, a loaded 5-inch propeller on a 2306-class motor) and 0.
        ``k_eta = thrust_to_weight m g / (4 rotor_speed_max^2)`` follows (1.18e-6 N/(rad/s)^2).
    torque_ratio : m
        ``k_m / k_eta`` = 0.012: the propeller's torque per thrust (``C_Q D / C_T`` of a 5-inch
        propeller, ``C_T`` ~0.11, ``C_P`` ~0.06); RotorPy's Hummingbird has 0.024, PX4's
        ``CA_ROTOR*_KM`` default is 0.05.
    rotor_time_constant : s
        0.03, RotorPy's ``tau_m``: 5-inch motors spin up in 15-30 ms (small-signal); between that
        and PX4 SIH's generic ``SIH_T_TAU`` 0.05 s (RotorPy's ``px4_sihsim_quadx``), the slow end
        of the 5-inch class.
    drag : (3,) N/(m/s)^2
        RotorPy's parasitic frame drag ``c_Dx, c_Dy, c_Dz`` = 1e-2 each, ``px4_sihsim_quadx``'s
        (a 1 kg vehicle).
    rotor_drag, induced_inflow : kg/rad
        RotorPy's ``k_d`` = 7.73e-5 and ``k_z`` = 1.507e-4: the Hummingbird's (1.19e-4, 2.32e-4)
        scaled so that the linear rotor drag per unit mass at hover is the Hummingbird's
        (``4 k w_hover / m`` = 0.45 and 0.87 1/s).
    translational_lift : kg/m
        RotorPy's ``k_h`` = 6.78e-3: the Hummingbird's 3.39e-3 scaled with the mass (the same
        lift acceleration per (m/s)^2 of airspeed).
    rotor_radius : m
        0.0635 (5 inches diameter), RotorPy's ``rotor_radius`` (informational).
    """

    mass: float = 1.0
    inertia: Vec3 = (2.5e-3, 2.5e-3, 4.5e-3)
    arm_length: float = 0.125
    thrust_to_weight: float = 3.0
    rotor_speed_max: float = 2500.0
    rotor_speed_min: float = 0.0
    torque_ratio: float = 0.012
    rotor_time_constant: float = 0.03
    drag: Vec3 = (1e-2, 1e-2, 1e-2)
    rotor_drag: float = 7.73e-5
    induced_inflow: float = 1.507e-4
    translational_lift: float = 6.78e-3
    rotor_radius: float = 0.0635

    _table: ClassVar[str] = "px4_vehicle"

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("mass", "arm_length", "rotor_speed_max", "torque_ratio", "rotor_time_constant",
                     "rotor_radius"):
            s(self, name, as_positive_float(getattr(self, name), name))
        s(self, "thrust_to_weight", as_finite_float(self.thrust_to_weight, "thrust_to_weight", 1.0 + 1e-9))
        s(self, "rotor_speed_min", as_finite_float(self.rotor_speed_min, "rotor_speed_min", 0.0,
                                                   self.rotor_speed_max * (1.0 - 1e-9)))
        for name in ("inertia", "drag"):
            v = as_vector3(getattr(self, name), name)
            if name == "inertia" and np.any(v <= 0.0):
                raise InvalidInputError(f"inertia must be positive on every axis, got {tuple(v)}")
            if name == "drag" and np.any(v < 0.0):
                raise InvalidInputError(f"drag must be >= 0 on every axis, got {tuple(v)}")
            s(self, name, tuple(float(x) for x in v))
        for name in ("rotor_drag", "induced_inflow", "translational_lift"):
            s(self, name, as_finite_float(getattr(self, name), name, 0.0))

    @property
    def max_thrust(self) -> float:
        """Collective thrust at full rotor speed (N)."""
        return self.thrust_to_weight * self.mass * GRAVITY

    @property
    def k_eta(self) -> float:
        """RotorPy's thrust coefficient ``T_i = k_eta w_i^2`` (N/(rad/s)^2)."""
        return self.max_thrust / (4.0 * self.rotor_speed_max**2)

    @property
    def hover_thrust(self) -> float:
        """The true normalised hover thrust ``m g / T_max`` (PX4's ``MPC_THR_HOVER`` for this vehicle)."""
        return 1.0 / self.thrust_to_weight

    def rotor_positions(self) -> np.ndarray:
        """Rotor positions (4, 3) m, body FLU, in PX4's quad-X order: front right, rear left, front left,
        rear right (motors 1-2 spin counter-clockwise, 3-4 clockwise seen from above)."""
        a = self.arm_length * _SQRT_HALF
        return np.array([[a, -a, 0.0], [-a, a, 0.0], [a, a, 0.0], [-a, -a, 0.0]])

    def rotor_directions(self) -> np.ndarray:
        """RotorPy's yaw-moment signs (4,): ``-1`` for a counter-clockwise rotor (its reaction torque on
        the body is clockwise seen from above, negative about body z up), ``+1`` clockwise."""
        return np.array([-1.0, -1.0, 1.0, 1.0])

    def quad_params(self) -> dict[str, Any]:
        """RotorPy's ``quad_params`` dict of this airframe (for ``Multirotor``)."""
        r = self.rotor_positions()
        ixx, iyy, izz = self.inertia
        cdx, cdy, cdz = self.drag
        return {
            "mass": self.mass, "Ixx": ixx, "Iyy": iyy, "Izz": izz, "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
            "num_rotors": 4, "rotor_radius": self.rotor_radius,
            "rotor_pos": {f"r{i + 1}": r[i].copy() for i in range(4)},
            "rotor_directions": self.rotor_directions(), "rI": np.zeros(3),
            "c_Dx": cdx, "c_Dy": cdy, "c_Dz": cdz,
            "k_eta": self.k_eta, "k_m": self.torque_ratio * self.k_eta, "k_d": self.rotor_drag,
            "k_z": self.induced_inflow, "k_h": self.translational_lift, "k_flap": 0.0,
            "tau_m": self.rotor_time_constant, "rotor_speed_min": self.rotor_speed_min,
            "rotor_speed_max": self.rotor_speed_max, "motor_noise_std": 0.0,
        }


@dataclass(frozen=True)
class Px4Params(SettingsBase):
    """The PX4 parameters :class:`Px4Plant` flies with (PX4's names, lower case; PX4's units).

    Defaults are PX4's own defaults (``mc_att_control_params.c``, ``mc_rate_control_params.c``,
    ``imu_gyro_parameters.c``, ``motor_params.c``; ``docs/px4-plant.md`` cites the commits), except
    the four a user must set for this vehicle and manoeuvre: ``mc_rollrate_max`` and
    ``mc_pitchrate_max`` (PX4: 220 deg/s; the library plans up to 20 rad/s = 1146 deg/s),
    ``thr_mdl_fac`` (PX4: 0; 1 for rotor-speed-controlled ESCs, thrust linear in the actuator value)
    and ``MPC_THR_HOVER`` (not a field: the vehicle's :attr:`Px4Vehicle.hover_thrust`,
    :func:`px4_parameters`).

    Parameters
    ----------
    mc_roll_p, mc_pitch_p, mc_yaw_p : 1/s
        Attitude P gains (rad/s of rate setpoint per rad of error): 6.5, 6.5, 2.8.
    mc_yaw_weight : -
        Yaw de-prioritisation in the attitude error, 0.4.
    mc_rollrate_max, mc_pitchrate_max, mc_yawrate_max : deg/s
        Rate-setpoint limits of the attitude loop: 1200, 1200 (PX4's maximum is 1800), 200 (PX4's).
    mc_rollrate_p, mc_rollrate_i, mc_rollrate_d, mc_rollrate_ff, mc_rollrate_k : -
        Roll-rate PID in normalised torque per rad/s (P, FF), per rad (I), per rad/s^2 (D), and its
        overall gain K: 0.15, 0.2, 0.003, 0, 1.
    mc_rr_int_lim : -
        Roll-rate integrator limit (normalised torque), 0.3.
    mc_pitchrate_p, mc_pitchrate_i, mc_pitchrate_d, mc_pitchrate_ff, mc_pitchrate_k, mc_pr_int_lim
        The same for pitch: 0.15, 0.2, 0.003, 0, 1, 0.3.
    mc_yawrate_p, mc_yawrate_i, mc_yawrate_d, mc_yawrate_ff, mc_yawrate_k, mc_yr_int_lim
        Yaw: 0.2, 0.1, 0, 0, 1, 0.3.
    mc_airmode : {0, 1, 2}
        0 (PX4's default): airmode off; 1 roll/pitch, 2 roll/pitch/yaw airmode (the collective may
        also be raised to keep the moment).
    imu_gyro_cutoff, imu_dgyro_cutoff : Hz
        2nd-order Butterworth low-pass on the rate (30) and on its derivative for the D term (30);
        0 disables.
    thr_mdl_fac : -
        PX4's thrust model ``rel_thrust = f s^2 + (1 - f) s`` of the motor signal ``s``: 1.0.
    """

    mc_roll_p: float = 6.5
    mc_pitch_p: float = 6.5
    mc_yaw_p: float = 2.8
    mc_yaw_weight: float = 0.4
    mc_rollrate_max: float = 1200.0
    mc_pitchrate_max: float = 1200.0
    mc_yawrate_max: float = 200.0
    mc_rollrate_p: float = 0.15
    mc_rollrate_i: float = 0.2
    mc_rollrate_d: float = 0.003
    mc_rollrate_ff: float = 0.0
    mc_rollrate_k: float = 1.0
    mc_rr_int_lim: float = 0.3
    mc_pitchrate_p: float = 0.15
    mc_pitchrate_i: float = 0.2
    mc_pitchrate_d: float = 0.003
    mc_pitchrate_ff: float = 0.0
    mc_pitchrate_k: float = 1.0
    mc_pr_int_lim: float = 0.3
    mc_yawrate_p: float = 0.2
    mc_yawrate_i: float = 0.1
    mc_yawrate_d: float = 0.0
    mc_yawrate_ff: float = 0.0
    mc_yawrate_k: float = 1.0
    mc_yr_int_lim: float = 0.3
    mc_airmode: int = 0
    imu_gyro_cutoff: float = 30.0
    imu_dgyro_cutoff: float = 30.0
    thr_mdl_fac: float = 1.0

    _table: ClassVar[str] = "px4"

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("mc_roll_p", "mc_pitch_p", "mc_yaw_p", "mc_rollrate_i", "mc_rollrate_d", "mc_rollrate_ff",
                     "mc_rr_int_lim", "mc_pitchrate_i", "mc_pitchrate_d", "mc_pitchrate_ff", "mc_pr_int_lim",
                     "mc_yawrate_p", "mc_yawrate_i", "mc_yawrate_d", "mc_yawrate_ff", "mc_yr_int_lim",
                     "imu_gyro_cutoff", "imu_dgyro_cutoff"):
            s(self, name, as_finite_float(getattr(self, name), name, 0.0))
        for name in ("mc_rollrate_p", "mc_pitchrate_p", "mc_rollrate_k", "mc_pitchrate_k", "mc_yawrate_k"):
            s(self, name, as_positive_float(getattr(self, name), name))
        for name in ("mc_rollrate_max", "mc_pitchrate_max", "mc_yawrate_max"):
            s(self, name, as_positive_float(getattr(self, name), name, 1800.0))
        s(self, "mc_yaw_weight", as_finite_float(self.mc_yaw_weight, "mc_yaw_weight", 0.0, 1.0))
        s(self, "thr_mdl_fac", as_finite_float(self.thr_mdl_fac, "thr_mdl_fac", 0.0, 1.0))
        if isinstance(self.mc_airmode, bool) or self.mc_airmode not in (0, 1, 2):
            raise InvalidInputError(f"mc_airmode must be 0, 1 or 2, got {self.mc_airmode!r}")
        s(self, "mc_airmode", int(self.mc_airmode))

    def rate_gains(self) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec3]:
        """``(P, I, D, FF, integrator limit)`` per body axis (roll, pitch, yaw), ``K`` applied to P, I, D
        as ``MulticopterRateControl::parameters_updated`` does."""
        k = (self.mc_rollrate_k, self.mc_pitchrate_k, self.mc_yawrate_k)
        p = (self.mc_rollrate_p, self.mc_pitchrate_p, self.mc_yawrate_p)
        i = (self.mc_rollrate_i, self.mc_pitchrate_i, self.mc_yawrate_i)
        d = (self.mc_rollrate_d, self.mc_pitchrate_d, self.mc_yawrate_d)
        ff = (self.mc_rollrate_ff, self.mc_pitchrate_ff, self.mc_yawrate_ff)
        lim = (self.mc_rr_int_lim, self.mc_pr_int_lim, self.mc_yr_int_lim)

        def mul(a: Vec3, b: Vec3) -> Vec3:
            return (a[0] * b[0], a[1] * b[1], a[2] * b[2])

        return mul(k, p), mul(k, i), mul(k, d), ff, lim

    def attitude_gains(self) -> Vec3:
        """The attitude P gains as ``AttitudeControl::setProportionalGain`` stores them (yaw divided by
        the yaw weight, which the reduced-attitude mixing multiplies back)."""
        yaw = self.mc_yaw_p / self.mc_yaw_weight if self.mc_yaw_weight > 1e-4 else self.mc_yaw_p
        return (self.mc_roll_p, self.mc_pitch_p, yaw)

    def rate_limits(self) -> Vec3:
        """``(MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX)`` in rad/s."""
        return (math.radians(self.mc_rollrate_max), math.radians(self.mc_pitchrate_max),
                math.radians(self.mc_yawrate_max))


def px4_parameters(vehicle: Px4Vehicle | None = None, params: Px4Params | None = None) -> dict[str, float]:
    """The PX4 parameter values (PX4's names and units) that make a PX4 vehicle this plant.

    Parameters
    ----------
    vehicle : Px4Vehicle, optional
    params : Px4Params, optional

    Returns
    -------
    dict
        ``{"MC_ROLL_P": 6.5, ..., "MPC_THR_HOVER": 0.333, "THR_MDL_FAC": 1.0, "CA_ROTOR0_PX": ...}``:
        the :class:`Px4Params` fields upper-cased, ``MPC_THR_HOVER`` (the vehicle's hover thrust),
        and the allocator's geometry ``CA_ROTOR_COUNT``, ``CA_ROTORi_PX/PY`` (m, body FRD),
        ``CA_ROTORi_CT`` (N at full signal) and ``CA_ROTORi_KM`` (m, positive counter-clockwise).
    """
    v = vehicle if vehicle is not None else Px4Vehicle()
    p = params if params is not None else Px4Params()
    out: dict[str, float] = {k.upper(): float(val) for k, val in p.to_dict().items()}
    out["MPC_THR_HOVER"] = v.hover_thrust
    out["CA_ROTOR_COUNT"] = 4.0
    r, d = v.rotor_positions(), v.rotor_directions()
    for i in range(4):
        out[f"CA_ROTOR{i}_PX"] = float(r[i, 0])
        out[f"CA_ROTOR{i}_PY"] = float(-r[i, 1])  # FRD
        out[f"CA_ROTOR{i}_CT"] = v.max_thrust / 4.0
        out[f"CA_ROTOR{i}_KM"] = float(-d[i] * v.torque_ratio)
    return out


class Px4Allocator:
    """PX4's multirotor control allocation for :class:`Px4Vehicle`: normalised pseudo-inverse and
    sequential desaturation (``ControlAllocationSequentialDesaturation``).

    The effectiveness of actuator ``i`` (its value ``u_i`` in ``[0, 1]`` is the fraction of the
    rotor's maximum thrust ``T_r``) in FRD is ``[y_i T_r, x_i T_r, -k d_i T_r, -T_r]``
    (roll, pitch, yaw moment in N m, thrust along FRD z in N; ``x, y`` FLU positions,
    ``d`` RotorPy's rotor directions).  The mix is its inverse with PX4's column normalisation
    (``updateControlAllocationMatrixScale``): roll and pitch by ``sqrt(max(|c_0|^2, |c_1|^2) /
    (n/2))``, yaw by the largest entry of its column, thrust by the mean norm of the thrust rows.
    A unit of normalised torque is therefore :attr:`torque_scale` N m, a unit of collective
    :attr:`thrust_scale` N.

    Parameters
    ----------
    vehicle : Px4Vehicle
    airmode : {0, 1, 2}
        ``MC_AIRMODE``.

    Attributes
    ----------
    effectiveness : (4, 4)
        FLU physical effectiveness, rows ``M_x, M_y, M_z`` (N m) and ``F`` (N) per unit actuator value.
    mix : (4, 4)
        PX4's normalised mix in FRD, columns roll, pitch, yaw, thrust-z (``u = mix @ c``).
    torque_scale : (3,) N m
        Physical moment of a unit normalised torque (roll, pitch, yaw).
    thrust_scale : N
        Physical collective of a unit normalised thrust (the maximum thrust).
    """

    def __init__(self, vehicle: Px4Vehicle, airmode: int = 0) -> None:
        if isinstance(airmode, bool) or airmode not in (0, 1, 2):
            raise InvalidInputError(f"airmode must be 0, 1 or 2, got {airmode!r}")
        self.airmode = int(airmode)
        t_r = vehicle.max_thrust / 4.0
        r, d = vehicle.rotor_positions(), vehicle.rotor_directions()
        flu = np.array([r[:, 1] * t_r, -r[:, 0] * t_r, d * vehicle.torque_ratio * t_r, np.full(4, t_r)])
        self.effectiveness = flu
        frd = flu * np.array([[1.0], [-1.0], [-1.0], [-1.0]])  # FLU -> FRD axes (y, z flipped)
        raw = np.linalg.pinv(frd)  # (4 actuators, 4 axes)
        n = raw.shape[0]
        rp = math.sqrt(max(float(raw[:, 0] @ raw[:, 0]), float(raw[:, 1] @ raw[:, 1])) / (n / 2.0))
        yaw = float(raw[:, 2].max())
        thr = float(np.mean(np.abs(raw[:, 3])))
        scale = np.array([rp, rp, yaw, thr])
        mix = raw / scale
        mix[np.abs(mix) < _MIX_ZERO] = 0.0
        self.mix = mix
        self._scale = [float(x) for x in scale]
        self._frd = [[float(x) for x in row] for row in frd]
        self.torque_scale = 1.0 / scale[:3]
        self.thrust_scale = float(1.0 / scale[3])
        self._cols = [[float(mix[i, j]) for i in range(n)] for j in range(4)]  # roll, pitch, yaw, thrust_z

    def allocate(self, torque: Any, thrust: float) -> tuple[list[float], list[float]]:
        """Actuator values for a normalised torque and collective (PX4's sequential desaturation ``allocate``).

        Parameters
        ----------
        torque : (3,)
            Normalised roll, pitch, yaw torque, body FLU.
        thrust : -
            Normalised collective in ``[0, 1]`` (up).

        Returns
        -------
        u : list of 4 float
            Actuator values, clipped to ``[0, 1]``.
        unallocated : list of 3 float
            Commanded minus allocated normalised torque, body FLU (what the rate loop's anti-windup reads).
        """
        tx, ty, tz = float(torque[0]), -float(torque[1]), -float(torque[2])  # FRD
        cz = -float(thrust)
        roll, pitch, yaw, thr = self._cols
        u = [roll[i] * tx + pitch[i] * ty + thr[i] * cz for i in range(4)]
        if self.airmode == 2:
            for i in range(4):
                u[i] += yaw[i] * tz
            _desaturate(u, thr, 1.0)
            _desaturate(u, yaw, 1.0)
        else:
            if self.airmode == 1:
                _desaturate(u, thr, 1.0)
            else:  # airmode disabled: never increase the thrust to unsaturate a motor
                _desaturate(u, thr, 1.0, increase_only=True)
                _desaturate(u, roll, 1.0)
                _desaturate(u, pitch, 1.0)
            for i in range(4):  # mixYaw
                u[i] += yaw[i] * tz
            _desaturate(u, yaw, 1.0 + _YAW_HEADROOM)
            _desaturate(u, thr, 1.0, increase_only=True)
        u = [min(max(x, 0.0), 1.0) for x in u]
        e, sc = self._frd, self._scale
        ax = (e[0][0] * u[0] + e[0][1] * u[1] + e[0][2] * u[2] + e[0][3] * u[3]) * sc[0]
        ay = (e[1][0] * u[0] + e[1][1] * u[1] + e[1][2] * u[2] + e[1][3] * u[3]) * sc[1]
        az = (e[2][0] * u[0] + e[2][1] * u[1] + e[2][2] * u[2] + e[2][3] * u[3]) * sc[2]
        return u, [tx - ax, -(ty - ay), -(tz - az)]

    def allocated(self, u: ArrayLike) -> tuple[np.ndarray, float]:
        """The normalised torque (3,) FLU and collective that actuator values ``u`` (4,) produce."""
        phys = self.effectiveness @ np.asarray(u, dtype=np.float64)
        return phys[:3] / self.torque_scale, float(phys[3] / self.thrust_scale)


def _desaturation_gain(vec: list[float], u: list[float], u_max: float) -> float:
    """``computeDesaturationGain``: ``k_min + k_max`` over the actuators outside ``[0, u_max]``."""
    k_min = k_max = 0.0
    for i in range(4):
        v = vec[i]
        if abs(v) < _WEAK_EFFECTIVENESS:
            continue
        x = u[i]
        if x < 0.0:
            k = -x / v
            k_min, k_max = min(k_min, k), max(k_max, k)
        if x > u_max:
            k = (u_max - x) / v
            k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max


def _desaturate(u: list[float], vec: list[float], u_max: float, increase_only: bool = False) -> None:
    """``desaturateActuators`` in place: one full and one half step along ``vec``."""
    gain = _desaturation_gain(vec, u, u_max)
    if gain == 0.0 or (increase_only and gain < 0.0):  # nothing outside the bounds (or thrust would rise)
        return
    for i in range(4):
        u[i] += gain * vec[i]
    gain = 0.5 * _desaturation_gain(vec, u, u_max)
    for i in range(4):
        u[i] += gain * vec[i]


class _LowPass2p:
    """PX4's ``math::LowPassFilter2p`` (2nd-order Butterworth, direct form II) on three axes."""

    def __init__(self, cutoff: float) -> None:
        self.cutoff = float(cutoff)
        self._rate = -1.0
        self._b = (1.0, 0.0, 0.0)
        self._a = (0.0, 0.0)
        self._d1 = [0.0, 0.0, 0.0]
        self._d2 = [0.0, 0.0, 0.0]

    def set_rate(self, rate: float) -> None:
        if rate == self._rate:
            return
        self._rate = rate
        if self.cutoff <= 0.0 or self.cutoff >= 0.5 * rate:
            self._b, self._a = (1.0, 0.0, 0.0), (0.0, 0.0)
            return
        ohm = math.tan(math.pi * self.cutoff / rate)
        c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
        b0 = ohm * ohm / c
        self._b = (b0, 2.0 * b0, b0)
        self._a = (2.0 * (ohm * ohm - 1.0) / c, (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)

    def reset(self, value: tuple[float, float, float]) -> None:
        g = sum(self._b)
        self._d1 = [v / g for v in value]
        self._d2 = list(self._d1)

    def apply(self, x: tuple[float, float, float]) -> tuple[float, float, float]:
        b0, b1, b2 = self._b
        a1, a2 = self._a
        d1, d2 = self._d1, self._d2
        out = []
        for i in range(3):
            d0 = x[i] - d1[i] * a1 - d2[i] * a2
            out.append(d0 * b0 + d1[i] * b1 + d2[i] * b2)
            d2[i] = d1[i]
            d1[i] = d0
        return out[0], out[1], out[2]


def _quat_wxyz(q: Any, name: str) -> tuple[float, float, float, float]:
    """``[x, y, z, w]`` -> normalised ``(w, x, y, z)`` (PX4's order); :class:`InvalidInputError` unless finite,
    nonzero."""
    try:
        x, y, z, w = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    except (TypeError, ValueError, IndexError) as exc:
        raise InvalidInputError(f"{name} must be a quaternion [x, y, z, w], got {q!r}") from exc
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 0.0) or len(q) != 4:
        raise InvalidInputError(f"{name} must be a finite nonzero quaternion [x, y, z, w], got {q!r}")
    return w / n, x / n, y / n, z / n


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qinv(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    return q[0], -q[1], -q[2], -q[3]


def _dcm_z(q: tuple[float, ...]) -> tuple[float, float, float]:
    """Third column of the rotation matrix of ``(w, x, y, z)``: the body z axis in the world."""
    w, x, y, z = q
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z


def _canonical(q: tuple[float, ...]) -> tuple[float, ...]:
    """PX4's ``Quaternion::canonical``: the sign that makes the first nonzero component positive."""
    for c in q:
        if abs(c) > _FLT_EPS:
            return q if c > 0.0 else tuple(-v for v in q)
    return q


def _quat_between(src: tuple[float, ...], dst: tuple[float, ...]) -> tuple[float, float, float, float]:
    """PX4's ``Quaternion(src, dst)``: the shortest rotation of unit ``src`` onto unit ``dst``."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dt = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dt < 0.0:  # opposite: any perpendicular axis
        ab = [abs(v) for v in src]
        if ab[0] < ab[1]:
            axis = (1.0, 0.0, 0.0) if ab[0] < ab[2] else (0.0, 0.0, 1.0)
        else:
            axis = (0.0, 1.0, 0.0) if ab[1] < ab[2] else (0.0, 0.0, 1.0)
        cx = src[1] * axis[2] - src[2] * axis[1]
        cy = src[2] * axis[0] - src[0] * axis[2]
        cz = src[0] * axis[1] - src[1] * axis[0]
        w = 0.0
    else:
        w = dt + 1.0  # dt + sqrt(|src|^2 |dst|^2), unit vectors
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return w / n, cx / n, cy / n, cz / n


def _attitude_rate_setpoint(q: tuple[float, ...], qd: tuple[float, ...], gains: Vec3, yaw_weight: float,
                           yaw_rate: float, limits: Vec3) -> tuple[float, float, float]:
    """PX4's quaternion attitude law (``AttitudeControl::update``), body FLU.

    Parameters
    ----------
    q, qd : (w, x, y, z)
        Unit quaternions, body to world: the current and the commanded attitude.
    gains : (3,) 1/s
        :meth:`Px4Params.attitude_gains` (yaw already divided by ``yaw_weight``).
    yaw_weight : -
        ``MC_YAW_WEIGHT``.
    yaw_rate : rad/s
        Yaw-rate feed-forward about the world z axis (PX4's ``yaw_sp_move_rate``).
    limits : (3,) rad/s
        Rate-setpoint limits.

    Returns
    -------
    (3,) rad/s
        The body-rate setpoint.
    """
    e_z, e_zd = _dcm_z(q), _dcm_z(qd)
    qd_red: tuple[float, ...] = _quat_between(e_z, e_zd)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd  # vehicle and command thrust axes opposite: full attitude control
    else:
        qd_red = _qmul(qd_red, q)  # the reduced attitude in the world frame
    q_mix = _canonical(_qmul(_qinv(qd_red), qd))  # the remaining rotation about body z
    mw = min(max(q_mix[0], -1.0), 1.0)
    mz = min(max(q_mix[3], -1.0), 1.0)
    qd_w = _qmul(qd_red, (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz))))
    qe = _canonical(_qmul(_qinv(q), qd_w))
    w, x, y, z = q
    # world z in body axes (third row of R): the yaw-rate feed-forward direction
    zb = (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z)
    out = []
    for i in range(3):
        r = 2.0 * qe[i + 1] * gains[i] + zb[i] * yaw_rate
        out.append(min(max(r, -limits[i]), limits[i]))
    return out[0], out[1], out[2]


def px4_attitude_rate(attitude: ArrayLike, attitude_cmd: ArrayLike, params: Px4Params | None = None,
                      yaw_rate: float = 0.0) -> np.ndarray:
    """PX4's attitude law (``AttitudeControl::update``): the body-rate setpoint of an attitude error.

    What :class:`Px4Plant` runs in attitude mode; in rate mode an offboard controller may use it to
    close its own attitude loop with a rate feed-forward added (which attitude mode drops).

    Parameters
    ----------
    attitude, attitude_cmd : (4,)
        Current and commanded attitude, quaternions ``[x, y, z, w]`` body FLU to world ENU.
    params : Px4Params, optional
        Gains, yaw weight and rate limits (default :class:`Px4Params`).
    yaw_rate : rad/s
        Feed-forward about the world z axis.

    Returns
    -------
    (3,) rad/s
        Body FLU rate setpoint, clipped to the rate limits.
    """
    p = params if params is not None else Px4Params()
    return np.array(_attitude_rate_setpoint(_quat_wxyz(attitude, "attitude"), _quat_wxyz(attitude_cmd, "attitude_cmd"),
                                            p.attitude_gains(), p.mc_yaw_weight, float(yaw_rate), p.rate_limits()))


class Px4Plant:
    """RotorPy's multirotor flown by PX4's offboard cascade (see the module docstring).

    Parameters
    ----------
    vehicle : Px4Vehicle, optional
        The airframe (default :class:`Px4Vehicle`).
    params : Px4Params, optional
        The PX4 parameters (default :class:`Px4Params`).
    mode : {"attitude", "rate"}
        PX4's offboard mode. ``"attitude"``: :meth:`step` flies the attitude quaternion and the
        collective; of ``body_rate`` only ``body_rate[2]`` is used, as PX4 uses the MAVLink
        ``body_yaw_rate`` (a yaw-rate feed-forward about the world z axis, ``yaw_sp_move_rate``);
        the roll and pitch rates are dropped, as PX4 drops them.  ``"rate"``: :meth:`step` flies
        ``body_rate`` (required) and the collective; the attitude is ignored.
    rng : numpy.random.Generator or int, optional
        Draws the hover-thrust estimate's error (:func:`~lodwlib.sim.trial.make_plant` passes
        ``rng.spawn(1)[0]``); ``None``: a fresh generator (not reproducible: pass one, or
        ``hover_thrust_bias``).
    hover_thrust_error : -
        Half-width of the uniform relative error of the bridge's hover-thrust estimate (0.10).
    hover_thrust_bias : -, optional
        The relative error itself (instead of a draw), ``> -1``.
    aero : bool
        RotorPy's aerodynamics (frame drag, rotor drag, induced inflow, translational lift); on.

    Attributes
    ----------
    mass : kg
    airframe : Px4Vehicle
    px4 : Px4Params
    vehicle : rotorpy.vehicles.multirotor.Multirotor
    allocator : Px4Allocator
    hover_thrust, hover_thrust_estimate : -
        True normalised hover thrust and the bridge's estimate of it.
    max_thrust : N
    rate_setpoint : (3,) rad/s
        The last step's body-rate setpoint (FLU).
    torque_setpoint : (3,)
        The last step's normalised torque (FLU).
    collective : -
        The last step's normalised collective.
    actuators : (4,)
        The last step's actuator values after allocation.
    unallocated : (3,)
        The last step's commanded minus allocated normalised torque (FLU).
    """

    def __init__(self, vehicle: Px4Vehicle | None = None, params: Px4Params | None = None, *,
                 mode: str = "attitude", rng: np.random.Generator | int | None = None,
                 hover_thrust_error: float = 0.10, hover_thrust_bias: float | None = None,
                 aero: bool = True) -> None:
        try:
            from rotorpy.vehicles.multirotor import Multirotor
        except ImportError as exc:
            raise ImportError("the PX4 plant needs RotorPy: pip install 'lodwlib[rotorpy]'") from exc
        if mode not in MODES:
            raise InvalidInputError(f"mode must be one of {MODES}, got {mode!r}")
        self.airframe = vehicle if vehicle is not None else Px4Vehicle()
        self.px4 = params if params is not None else Px4Params()
        self.mode = mode
        self.aero = bool(aero)
        self.params = self.airframe.quad_params()
        self.vehicle = Multirotor(copy.deepcopy(self.params), control_abstraction="cmd_motor_speeds",
                                  aero=bool(aero), enable_ground=False)
        self.mass = self.airframe.mass
        self.max_thrust = self.airframe.max_thrust
        self.allocator = Px4Allocator(self.airframe, self.px4.mc_airmode)
        err = as_finite_float(hover_thrust_error, "hover_thrust_error", 0.0, 0.99)
        if hover_thrust_bias is None:
            bias = float(np.random.default_rng(rng).uniform(-err, err)) if err > 0.0 else 0.0
        else:
            bias = as_finite_float(hover_thrust_bias, "hover_thrust_bias", -0.99, 10.0)
        self.hover_thrust = self.airframe.hover_thrust
        self.hover_thrust_estimate = self.hover_thrust * (1.0 + bias)
        self._k_eta = self.airframe.k_eta
        self._w_min = self.airframe.rotor_speed_min
        self._w_max = self.airframe.rotor_speed_max
        self._att_gains = self.px4.attitude_gains()
        self._rate_limits = self.px4.rate_limits()
        self._p, self._i, self._d, self._ff, self._int_lim = self.px4.rate_gains()
        self._gyro = _LowPass2p(self.px4.imu_gyro_cutoff)
        self._dgyro = _LowPass2p(self.px4.imu_dgyro_cutoff)
        self._s = np.zeros(20)
        self._cmd = np.zeros(4)
        self._sdot: np.ndarray | None = None
        self._sdot_wind = np.zeros(3)
        self.reset(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), self.mass * GRAVITY)

    # -- the Plant interface -------------------------------------------------------------------------------------
    @property
    def thrust_time_constant(self) -> float:
        """The rotor time constant ``tau_m`` (s): a vehicle parameter a controller may model."""
        return self.airframe.rotor_time_constant

    def nominal(self) -> Px4Plant:
        """A fresh plant of the same vehicle, PX4 parameters, mode and aero, without drawn errors (an exact
        hover-thrust estimate): what a plant's measured response is taken on
        (:func:`~lodwlib.sim.trial.plant_attitude_lag`)."""
        return Px4Plant(self.airframe, self.px4, mode=self.mode, hover_thrust_bias=0.0, aero=self.aero)

    def make_wind(self, mean: float, direction: ArrayLike, seed: int) -> Callable[[float], np.ndarray]:
        """RotorPy's wind models (:func:`~lodwlib.sim.rotorpy_plant.rotorpy_wind`)."""
        return rotorpy_wind(mean, seed, direction=direction)

    def reset(self, position: ArrayLike, velocity: ArrayLike, attitude: ArrayLike, thrust: float) -> None:
        """Start at this centroid state and collective thrust (N), at rest in attitude; the cascade's
        integrators and filters are cleared (zero body rate), no wind."""
        s = np.zeros(20)
        s[0:3] = as_vector3(position, "position")
        s[3:6] = as_vector3(velocity, "velocity")
        w, x, y, z = _quat_wxyz(np.asarray(attitude, dtype=np.float64), "attitude")
        s[6:10] = (x, y, z, w)
        f = as_finite_float(thrust, "thrust", 0.0)
        s[16:] = min(max(math.sqrt(f / (4.0 * self._k_eta)), self._w_min), self._w_max)
        self._s = s
        self._cmd = s[16:].copy()
        self._sdot = None
        self._rate_int = [0.0, 0.0, 0.0]
        self._sat_pos = [False, False, False]
        self._sat_neg = [False, False, False]
        self._rate_prev = (0.0, 0.0, 0.0)
        self._gyro.reset((0.0, 0.0, 0.0))
        self._dgyro.reset((0.0, 0.0, 0.0))
        self._filters_primed = False
        self.rate_setpoint = (0.0, 0.0, 0.0)
        self.torque_setpoint = (0.0, 0.0, 0.0)
        self.collective = min(max(f / self.max_thrust, 0.0), 1.0)
        self.actuators = [self.collective] * 4
        self.unallocated = [0.0, 0.0, 0.0]

    def step(self, thrust_cmd: float, attitude_cmd: ArrayLike, dt: float, wind: ArrayLike,
             body_rate: ArrayLike | None = None) -> None:
        """Advance by ``dt`` with the cascade run once on the current state, its rotor command held.

        Parameters
        ----------
        thrust_cmd : N
            Collective thrust command (converted through the hover-thrust estimate).
        attitude_cmd : (4,)
            Attitude quaternion ``[x, y, z, w]``, body FLU to world ENU (ignored in rate mode).
        dt : s
            At most ``1 / MIN_RATE``.
        wind : (3,) m/s
            World-frame wind during the step.
        body_rate : (3,) rad/s, optional
            Body FLU rates: the setpoint in rate mode (required there); in attitude mode only its
            z component is used, as a yaw-rate feed-forward.
        """
        cmd = self.command(thrust_cmd, attitude_cmd, dt, body_rate)
        s = self._s
        s[13:16] = wind
        k1 = self._cached_derivative()
        s = rk4_step(self.vehicle, s, cmd, float(dt), k1)
        np.clip(s[16:], self._w_min, self._w_max, out=s[16:])
        self._s = s
        self._sdot = None

    def command(self, thrust_cmd: float, attitude_cmd: ArrayLike, dt: float,
                body_rate: ArrayLike | None = None) -> np.ndarray:
        """Run the cascade once on the current state: the rotor-speed command for the next ``dt``.

        What :meth:`step` does before it integrates (the arguments are :meth:`step`'s); it advances
        the cascade's own state (filters, integrals, saturation flags), not the vehicle's.

        Returns
        -------
        (4,) rad/s
            Commanded rotor speeds (also :attr:`rotor_command`).
        """
        try:
            h = float(dt)
        except (TypeError, ValueError):
            h = math.nan
        if not 0.0 < h <= _DT_MAX:
            raise InvalidInputError(f"dt must be in (0, {1.0 / MIN_RATE:g}] s (the cascade runs at >= "
                                    f"{MIN_RATE:g} Hz), got {dt!r}")
        s = self._s
        rate_hz = 1.0 / h
        self._gyro.set_rate(rate_hz)
        self._dgyro.set_rate(rate_hz)
        raw = (float(s[10]), float(s[11]), float(s[12]))
        if not self._filters_primed:
            self._gyro.reset(raw)
            self._rate_prev = raw
            self._filters_primed = True
        rate = self._gyro.apply(raw)
        prev = self._rate_prev
        accel = self._dgyro.apply(((raw[0] - prev[0]) * rate_hz, (raw[1] - prev[1]) * rate_hz,
                                   (raw[2] - prev[2]) * rate_hz))
        self._rate_prev = raw
        br: Any = body_rate
        if self.mode == "attitude":
            qd = _quat_wxyz(attitude_cmd, "attitude_cmd")
            yaw_ff = 0.0 if br is None else float(br[2])
            q = (float(s[9]), float(s[6]), float(s[7]), float(s[8]))
            sp = _attitude_rate_setpoint(q, qd, self._att_gains, self.px4.mc_yaw_weight, yaw_ff, self._rate_limits)
        else:
            if body_rate is None:
                raise InvalidInputError("rate mode needs body_rate (3,) rad/s")
            sp = (float(br[0]), float(br[1]), float(br[2]))
        if not all(math.isfinite(v) for v in sp):
            raise InvalidInputError(f"body_rate must be finite, got {body_rate!r}")
        torque = self._rate_pid(sp, rate, accel, h)
        f = as_finite_float(thrust_cmd, "thrust_cmd")
        collective = min(max(f / (self.mass * GRAVITY) * self.hover_thrust_estimate, 0.0), 1.0)
        u, unalloc = self.allocator.allocate(torque, collective)
        self._saturation(unalloc)
        cmd = np.array([self._rotor_speed(x) for x in u])
        self._cmd = cmd
        self.rate_setpoint = sp
        self.torque_setpoint = torque
        self.collective = collective
        self.actuators = u
        self.unallocated = unalloc
        return cmd.copy()

    def state(self) -> PlantState:
        """The current state (as :meth:`~lodwlib.sim.rotorpy_plant.RotorPyPlant.state`: ``acceleration``
        is RotorPy's ``v_dot`` at the last step's wind, ``thrust`` is ``k_eta sum(w_i^2)``)."""
        s = self._s
        if self._sdot is None:
            self._sdot = self.vehicle._s_dot_fn(0.0, s, self._cmd)
            self._sdot_wind = s[13:16].copy()
        return rotorpy_plant_state(s, self._sdot, self._k_eta)

    # -- extras --------------------------------------------------------------------------------------------------
    @property
    def rotor_speeds(self) -> np.ndarray:
        """Current rotor speeds (rad/s), shape ``(4,)``."""
        return self._s[16:].copy()

    @property
    def rotor_command(self) -> np.ndarray:
        """The last step's commanded rotor speeds (rad/s), shape ``(4,)``."""
        return self._cmd.copy()

    def rotorpy_state(self) -> dict[str, np.ndarray]:
        """The current state as RotorPy's state dict (``x, v, q, w, wind, rotor_speeds``), a copy."""
        return type(self.vehicle)._unpack_state(self._s.copy())

    def _cached_derivative(self) -> np.ndarray | None:
        if self._sdot is None or not np.array_equal(self._sdot_wind, self._s[13:16]):
            return None
        return self._sdot.copy()

    def _rate_pid(self, sp: tuple[float, float, float], rate: tuple[float, float, float],
                  accel: tuple[float, float, float], dt: float) -> tuple[float, float, float]:
        """``RateControl::update``: the torque with the current integral, then the integral's update."""
        p, i_gain, d, ff, lim = self._p, self._i, self._d, self._ff, self._int_lim
        integ = self._rate_int
        out = []
        for k in range(3):
            e = sp[k] - rate[k]
            out.append(p[k] * e + integ[k] - d[k] * accel[k] + ff[k] * sp[k])
            if self._sat_pos[k]:
                e = min(e, 0.0)
            if self._sat_neg[k]:
                e = max(e, 0.0)
            fac = e / _I_FACTOR_RATE
            fac = max(0.0, 1.0 - fac * fac)
            integ[k] = min(max(integ[k] + fac * i_gain[k] * e * dt, -lim[k]), lim[k])
        return out[0], out[1], out[2]

    def _saturation(self, unalloc: list[float]) -> None:
        """The allocator's saturation flags for the next integral update (``MulticopterRateControl``)."""
        achieved = unalloc[0] ** 2 + unalloc[1] ** 2 + unalloc[2] ** 2 < 1e-6
        for k in range(3):
            self._sat_pos[k] = not achieved and unalloc[k] > _FLT_EPS
            self._sat_neg[k] = not achieved and unalloc[k] < -_FLT_EPS

    def _rotor_speed(self, u: float) -> float:
        """Actuator value -> motor signal (PX4's ``THR_MDL_FAC`` inverse) -> rotor speed (the ESC)."""
        a = self.px4.thr_mdl_fac
        if a > _FLT_EPS and u > _FLT_EPS:
            b = 1.0 - a
            sig = -b / (2.0 * a) + math.sqrt(b * b / (4.0 * a * a) + u / a)
        else:
            sig = max(u, 0.0)
        w = self._w_min + (self._w_max - self._w_min) * sig
        return min(max(w, self._w_min), self._w_max)


@dataclass(frozen=True)
class Px4PlantFactory:
    """A picklable plant factory ``(scenario, rng) -> Px4Plant`` for :func:`~lodwlib.sim.trial.run_trial`.

    The airframe, the PX4 parameters and the offboard mode are fixed here; the hover-thrust
    estimate's error is the scenario's ``hover_thrust_error``, drawn from a child of the trial's
    ``rng`` (``rng.spawn``, as :func:`~lodwlib.sim.trial.make_plant` does for ``"px4"``).
    """

    vehicle: Px4Vehicle | None = None
    params: Px4Params | None = None
    mode: str = "attitude"

    def __call__(self, scenario: Any, rng: np.random.Generator) -> Px4Plant:
        return Px4Plant(self.vehicle, self.params, mode=self.mode, rng=rng.spawn(1)[0],
                        hover_thrust_error=scenario.hover_thrust_error)
