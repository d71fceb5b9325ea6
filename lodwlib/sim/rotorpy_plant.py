"""RotorPy's multirotor model as a :class:`~lodwlib.sim.plant.Plant` (optional extra ``lodwlib[rotorpy]``).

A third-party quadrotor model, written by nobody here, that the closed-loop
results must also hold on: :class:`RotorPyPlant` wraps
``rotorpy.vehicles.multirotor.Multirotor`` (rotorpy >= 3.0) with
``control_abstraction='cmd_ctatt'`` (collective thrust + attitude quaternion)
behind the same ``reset`` / ``step`` / ``state`` interface as
:class:`~lodwlib.sim.plant.SagittalPlant`.  :func:`rotorpy_wind` makes a wind
field of time out of RotorPy's wind models.

What RotorPy models (and this plant therefore has): 3-D rigid-body dynamics of
a quadrotor with four rotors (thrust ``k_eta w^2`` per rotor), first-order rotor
speed dynamics (``tau_m``) with rotor speeds clipped to ``[rotor_speed_min,
rotor_speed_max]``, and, with ``aero=True``, parasitic frame drag (quadratic in
the airspeed ``v - wind``), rotor drag (the H force, linear in airspeed and
rotor speed), induced inflow and translational lift.  Wind enters only through
the airspeed: RotorPy keeps it in the state dict (``state['wind']``, world
frame, m/s) with zero derivative, and its own simulator overwrites it from a
wind profile before every step; :meth:`RotorPyPlant.step` does the same with
the wind it is given.

The ``cmd_ctatt`` inner loop is RotorPy's own
(``Multirotor.get_cmd_motor_speeds``): the attitude error
``e_R = vee(R_des^T R - R^T R_des) / 2`` gives the moment
``M = J (-kp_att e_R - kd_att w) + w x J w`` (gains ``kp_att``, ``kd_att`` from the
vehicle dict, RotorPy's defaults 3000 and 360 when absent); ``[f, M]`` is
allocated to the rotors by the inverse mixer, converted to speeds by
``sign(f_i) sqrt(|f_i| / k_eta)`` and clipped to the rotor limits.  There is no
separate collective-thrust clip and no thrust/moment priority: a command
beyond the rotor limits saturates individual rotors, so the actual thrust and
moment both deviate (``state().thrust`` reports the actual thrust).  The
commanded rotor speeds are held constant over one step, exactly as in
``Multirotor.step``; the attitude loop thus runs at the step rate.

Integration: ``Multirotor.step`` integrates with ``scipy.integrate.solve_ivp``
(RK45, rtol 1e-3), 0.9-1.2 ms per step.  The default ``integrator="rk4"`` takes
one fixed classic RK4 step of RotorPy's own state derivative
(``Multirotor._s_dot_fn``, the private function ``solve_ivp`` integrates) with
the same held rotor command, then renormalises the quaternion and clips the
rotor speeds as ``Multirotor.step`` does: the same model at ~0.4 ms per step
(the derivative :meth:`RotorPyPlant.state` computes is reused as the next RK4
stage when the wind is unchanged).  ``integrator="solve_ivp"`` calls
``Multirotor.step`` itself, for cross-checks.  The ground contact of RotorPy is disabled (the
simulation detects ground hits itself).

Conventions (those of :class:`~lodwlib.sim.plant.SagittalPlant`): world Z up,
RotorPy quaternions are scalar-last ``[x, y, z, w]`` (scipy's convention), body to
world; the command is the attitude quaternion itself (``cmd_q``).  The paper's roll
``phi`` is the attitude ``R_x(phi)`` (:func:`roll_quaternion`), whose body thrust axis
is ``b3 = (0, -sin phi, cos phi)``: a positive roll accelerates the vehicle towards
-Y, ``a_y = -(f/m) sin phi``.  :class:`~lodwlib.sim.plant.PlantState` reports the
attitude and the body rates (its ``roll`` is the angle of the thrust axis in the Y-Z
plane, ``atan2(-b3_y, b3_z)``, its ``roll_rate`` the rate about body x).
"""

from __future__ import annotations

import copy
import importlib
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array, as_finite_float, as_positive_float, as_vector3
from ..constants import GRAVITY
from ..errors import InvalidInputError
from .plant import PlantState

__all__ = ["VEHICLES", "RotorPyPlant", "RotorPyWind", "load_vehicle", "rk4_step", "roll_quaternion", "rotorpy_wind"]

#: RotorPy's bundled parameter sets usable with ``cmd_ctatt`` (name -> module), see :func:`load_vehicle`.
#: ``hummingbird`` (AscTec Hummingbird, 0.5 kg, max thrust 50 N) is the default: the bundled set closest to
#: a ~1 kg quadrotor that also carries tuned ``cmd_ctatt`` gains (the 1 kg ``px4_sihsim_quadx`` preset has
#: none; RotorPy's default gains saturate its rotors and it loses altitude at a 0.2 rad roll step).
VEHICLES: dict[str, str] = {
    "hummingbird": "rotorpy.vehicles.hummingbird_params",
    "crazyflie": "rotorpy.vehicles.crazyflie_params",
    "crazyfliebrushless": "rotorpy.vehicles.crazyfliebrushless_params",
    "px4_sihsim_quadx": "rotorpy.vehicles.px4_sihsim_quadx_params",
}

_INTEGRATORS = ("rk4", "solve_ivp")


def _rotorpy(module: str) -> Any:
    """Import a rotorpy module, or say which extra provides it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{module} is missing: the RotorPy plant needs pip install 'lodwlib[rotorpy]'") from exc


def load_vehicle(name: str = "hummingbird") -> dict[str, Any]:
    """A copy of one of RotorPy's bundled vehicle parameter dicts.

    Parameters
    ----------
    name : str
        A key of :data:`VEHICLES`.

    Returns
    -------
    dict
        RotorPy ``quad_params`` (SI units: kg, kg m^2, m, N/(rad/s)^2, s, rad/s).
    """
    if name not in VEHICLES:
        raise InvalidInputError(f"vehicle must be one of {sorted(VEHICLES)} or a RotorPy params dict, got {name!r}")
    return copy.deepcopy(_rotorpy(VEHICLES[name]).quad_params)


def roll_quaternion(roll: float) -> np.ndarray:
    """RotorPy's (scalar-last) quaternion of a rotation by ``roll`` rad about +X.

    Parameters
    ----------
    roll : rad

    Returns
    -------
    (4,) ndarray
        ``[sin(roll/2), 0, 0, cos(roll/2)]``; its body z axis is ``(0, -sin roll, cos roll)``.
    """
    h = 0.5 * float(roll)
    return np.array([math.sin(h), 0.0, 0.0, math.cos(h)])


def rk4_step(vehicle: Any, s: np.ndarray, cmd: np.ndarray, dt: float, k1: np.ndarray | None = None) -> np.ndarray:
    """One classic RK4 step of RotorPy's state derivative under a held rotor-speed command.

    The integrator of :class:`RotorPyPlant` (``integrator="rk4"``) and of
    :class:`~lodwlib.sim.px4_plant.Px4Plant`: four evaluations of ``Multirotor._s_dot_fn``
    with ``cmd`` constant over the step, then the quaternion renormalised (as ``Multirotor.step``
    does after ``solve_ivp``).  Rotor noise and the rotor-speed clip are the caller's.

    Parameters
    ----------
    vehicle : rotorpy.vehicles.multirotor.Multirotor
    s : (20,)
        RotorPy's packed state (``x, v, q, w, wind, rotor_speeds``); not modified.
    cmd : (4,) rad/s
        Commanded rotor speeds, held over the step.
    dt : s
    k1 : (20,), optional
        RotorPy's derivative at ``s`` computed with another command (a cache): only its rotor
        rows depend on the command, ``(cmd - w) / tau_m``, and they are recomputed here (``k1``
        is modified).  ``None``: evaluated.

    Returns
    -------
    (20,) ndarray
        The state after ``dt``.
    """
    h = float(dt)
    f = vehicle._s_dot_fn
    if k1 is None:
        k1 = f(0.0, s, cmd)
    else:  # only the rotor rows of RotorPy's derivative depend on the command: (cmd - w) / tau_m
        k1[16:] = (1 / vehicle.tau_m) * (cmd - s[16:])
    k2 = f(0.0, s + 0.5 * h * k1, cmd)
    k3 = f(0.0, s + 0.5 * h * k2, cmd)
    k4 = f(0.0, s + h * k3, cmd)
    out = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out[6:10] /= np.linalg.norm(out[6:10])
    return out


def _attitude(value: ArrayLike) -> np.ndarray:
    """A quaternion ``[x, y, z, w]``, normalised (:class:`InvalidInputError` unless finite and nonzero)."""
    q = as_finite_array(value, "attitude", (4,))
    n = float(np.linalg.norm(q))
    if n == 0.0:
        raise InvalidInputError("attitude must be a nonzero quaternion")
    return q / n


class RotorPyPlant:
    """RotorPy's ``Multirotor`` driven through ``cmd_ctatt`` (see the module docstring).

    Parameters
    ----------
    vehicle : dict or str, optional
        A RotorPy ``quad_params`` dict, or a name of :data:`VEHICLES`; default ``"hummingbird"``
        (0.5 kg, thrust-to-weight 10.2, ``kp_att`` 544 1/s^2, ``kd_att`` 46.6 1/s: a critically damped
        attitude loop of natural frequency 23 rad/s). The dict is copied.
    aero : bool
        RotorPy's aerodynamic forces (frame drag, rotor drag, translational lift); default on.
    integrator : {"rk4", "solve_ivp"}
        One fixed RK4 step of RotorPy's state derivative per :meth:`step` (default), or
        ``Multirotor.step`` (scipy ``solve_ivp``, RK45).
    seed : int or numpy.random.Generator, optional
        Seeds the rotor-speed noise (``motor_noise_std`` of the vehicle, rad/s per step, as in
        ``Multirotor.step``); unused when that is 0, as for every bundled vehicle.

    Attributes
    ----------
    mass : kg
    max_thrust : N
        Collective thrust with every rotor at ``rotor_speed_max``.
    vehicle : rotorpy.vehicles.multirotor.Multirotor
    """

    def __init__(self, vehicle: Mapping[str, Any] | str | None = None, *, aero: bool = True,
                 integrator: str = "rk4", seed: int | np.random.Generator | None = None) -> None:
        Multirotor = _rotorpy("rotorpy.vehicles.multirotor").Multirotor
        if vehicle is None:
            vehicle = "hummingbird"
        params = load_vehicle(vehicle) if isinstance(vehicle, str) else copy.deepcopy(dict(vehicle))
        if integrator not in _INTEGRATORS:
            raise InvalidInputError(f"integrator must be one of {_INTEGRATORS}, got {integrator!r}")
        self._Multirotor = Multirotor
        self.params = params
        self.integrator = integrator
        self.aero = bool(aero)
        self.vehicle = Multirotor(params, control_abstraction="cmd_ctatt", aero=bool(aero), enable_ground=False)
        if self.vehicle.num_rotors != 4:
            raise InvalidInputError(f"RotorPyPlant needs a quadrotor, got {self.vehicle.num_rotors} rotors")
        self.mass = as_positive_float(self.vehicle.mass, "vehicle mass")
        self._k_eta = float(self.vehicle.k_eta)
        self._w_min = float(self.vehicle.rotor_speed_min)
        self._w_max = float(self.vehicle.rotor_speed_max)
        self.max_thrust = 4.0 * self._k_eta * self._w_max**2
        self._noise = abs(float(self.vehicle.motor_noise))
        self._rng = np.random.default_rng(seed)
        self._s = np.zeros(20)
        self._cmd = np.zeros(4)
        self._sdot: np.ndarray | None = None  # RotorPy's state derivative at self._s, computed by state()
        self._sdot_wind = np.zeros(3)  # the wind it was computed with
        self.reset(np.zeros(3), np.zeros(3), roll_quaternion(0.0), self.mass * GRAVITY)

    # -- the Plant interface -------------------------------------------------------------------------------------
    def nominal(self) -> RotorPyPlant:
        """A fresh plant of the same vehicle, aero and integrator, its rotor noise (if any) seeded 0: what a
        plant's measured response is taken on (:func:`~lodwlib.sim.trial.plant_attitude_lag`)."""
        return RotorPyPlant(self.params, aero=self.aero, integrator=self.integrator, seed=0)

    @property
    def thrust_time_constant(self) -> float:
        """RotorPy's rotor time constant ``tau_m`` (s): a vehicle parameter a controller may model."""
        return float(self.vehicle.tau_m)

    def make_wind(self, mean: float, direction: ArrayLike, seed: int) -> Callable[[float], np.ndarray]:
        """RotorPy's wind models (:func:`rotorpy_wind`)."""
        return rotorpy_wind(mean, seed, direction=direction)

    def reset(self, position: ArrayLike, velocity: ArrayLike, attitude: ArrayLike, thrust: float) -> None:
        """Start at rest in attitude, at this centroid state and collective thrust.

        Parameters
        ----------
        position, velocity : (3,) m, m/s
            World frame.
        attitude : (4,)
            Quaternion ``[x, y, z, w]`` (body to world; :func:`roll_quaternion` for ``R_x(roll)``);
            zero body rates.
        thrust : N
            Every rotor spins at the speed giving ``thrust / 4`` (clipped to the rotor limits); no wind.
        """
        s = np.zeros(20)
        s[0:3] = as_vector3(position, "position")
        s[3:6] = as_vector3(velocity, "velocity")
        s[6:10] = _attitude(attitude)
        f = as_finite_float(thrust, "thrust", 0.0)
        s[16:] = min(max(math.sqrt(f / (4.0 * self._k_eta)), self._w_min), self._w_max)
        self._s = s
        self._cmd = s[16:].copy()
        self._sdot = None

    def step(self, thrust_cmd: float, attitude_cmd: ArrayLike, dt: float, wind: ArrayLike,
             body_rate: ArrayLike | None = None) -> None:
        """Advance by ``dt`` under RotorPy's ``cmd_ctatt`` control and this wind.

        Parameters
        ----------
        thrust_cmd : N
            Collective thrust command (``cmd_thrust``).
        attitude_cmd : (4,)
            Attitude command ``cmd_q`` (quaternion ``[x, y, z, w]``, body to world).
        dt : s
            Step (the rotor command is held over it); 1/600 s or less keeps RK4 accurate.
        wind : (3,) m/s
            World-frame wind velocity during the step (RotorPy's ``state['wind']``).
        body_rate : (3,) rad/s, optional
            Accepted and ignored (``cmd_ctatt`` takes no rate feed-forward).
        """
        Multirotor = self._Multirotor
        veh = self.vehicle
        s = self._s
        s[13:16] = wind
        k1 = self._cached_derivative()
        state = Multirotor._unpack_state(s)
        control = {"cmd_thrust": float(thrust_cmd), "cmd_q": _attitude(attitude_cmd)}
        cmd = np.clip(veh.get_cmd_motor_speeds(state, control), self._w_min, self._w_max)
        if self.integrator == "solve_ivp":
            new = veh.step(state, control, dt)  # draws its rotor noise from numpy's global generator
            s = Multirotor._pack_state(new)
        else:
            s = rk4_step(veh, s, cmd, dt, k1)
            if self._noise > 0.0:
                s[16:] += self._rng.normal(scale=self._noise, size=4)
            s[16:] = np.clip(s[16:], self._w_min, self._w_max)
        self._s = s
        self._cmd = cmd
        self._sdot = None

    def state(self) -> PlantState:
        """The current state.

        Returns
        -------
        PlantState
            ``acceleration`` is RotorPy's ``v_dot`` at the current state and the last step's wind
            (thrust, gravity and aerodynamic forces); ``thrust`` is ``k_eta sum(w_i^2)`` (the rotor thrusts,
            without translational lift, which is counted in the acceleration).
        """
        s = self._s
        if self._sdot is None:
            self._sdot = self.vehicle._s_dot_fn(0.0, s, self._cmd)
            self._sdot_wind = s[13:16].copy()
        return rotorpy_plant_state(s, self._sdot, self._k_eta)

    # -- extras --------------------------------------------------------------------------------------------------
    @property
    def quaternion(self) -> np.ndarray:
        """Current attitude, RotorPy's scalar-last quaternion ``[x, y, z, w]``, shape ``(4,)``."""
        return self._s[6:10].copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Current rotor speeds (rad/s), shape ``(4,)``."""
        return self._s[16:].copy()

    def rotorpy_state(self) -> dict[str, np.ndarray]:
        """The current state as RotorPy's state dict (``x, v, q, w, wind, rotor_speeds``), a copy."""
        return self._Multirotor._unpack_state(self._s.copy())

    def _cached_derivative(self) -> np.ndarray | None:
        """A copy of the derivative :meth:`state` computed at this state, if its wind is still the current one."""
        if self._sdot is None or not np.array_equal(self._sdot_wind, self._s[13:16]):
            return None
        return self._sdot.copy()


def rotorpy_plant_state(s: np.ndarray, sdot: np.ndarray, k_eta: float) -> PlantState:
    """The :class:`~lodwlib.sim.plant.PlantState` of RotorPy's packed state ``s`` (20,) with its
    derivative ``sdot`` (20,): acceleration ``v_dot``, thrust ``k_eta sum(w_i^2)`` (copies)."""
    return PlantState(position=s[0:3].copy(), velocity=s[3:6].copy(), acceleration=sdot[3:6].copy(),
                      attitude=s[6:10].copy(), body_rate=s[10:13].copy(), thrust=k_eta * float(np.dot(s[16:], s[16:])))


class RotorPyWind:
    """A wind velocity field of time made of RotorPy's wind models (see :func:`rotorpy_wind`).

    ``wind(t) = ConstantWind(mean).update(t) + sum_k SinusoidWind_k.update(t)``: a mean wind plus
    ``n_modes`` sinusoidal gust components per axis (``rotorpy.wind.default_winds``). Position independent.
    Calling it is a pure function of ``t``: any call order, any step size, the same seed gives the same wind.

    Parameters
    ----------
    mean : (3,) m/s
        Mean wind velocity, world frame.
    gust_std : (3,) m/s
        Standard deviation of the gusts per axis (over time and over seeds).
    n_modes : int
        Sinusoids per axis.
    freq_range : (2,) Hz
        Gust frequencies are drawn log-uniformly in this range.
    seed : int or numpy.random.Generator, optional
        Draws the frequencies and phases.

    Attributes
    ----------
    mean, gust_std : (3,) m/s
    components : list
        The RotorPy wind objects (one ``ConstantWind``, ``n_modes`` ``SinusoidWind``).
    """

    def __init__(self, mean: ArrayLike, gust_std: ArrayLike, *, n_modes: int = 8,
                 freq_range: tuple[float, float] = (0.1, 2.0),
                 seed: int | np.random.Generator | None = None) -> None:
        winds = _rotorpy("rotorpy.wind.default_winds")
        ConstantWind, SinusoidWind = winds.ConstantWind, winds.SinusoidWind
        self.mean = as_vector3(mean, "mean")
        self.gust_std = as_vector3(gust_std, "gust_std")
        if np.any(self.gust_std < 0.0):
            raise InvalidInputError(f"gust_std must be >= 0, got {self.gust_std}")
        if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
            raise InvalidInputError(f"n_modes must be a positive integer, got {n_modes!r}")
        f_lo = as_positive_float(freq_range[0], "freq_range[0]")
        f_hi = as_finite_float(freq_range[1], "freq_range[1]", f_lo)
        rng = np.random.default_rng(seed)
        amplitude = self.gust_std * math.sqrt(2.0 / n_modes)  # each sinusoid has variance amplitude^2 / 2
        self.components: list[Any] = [ConstantWind(*self.mean)]
        for _ in range(int(n_modes)):
            freq = np.exp(rng.uniform(math.log(f_lo), math.log(f_hi), size=3))
            phase = rng.uniform(0.0, 1.0, size=3) / freq  # RotorPy's phase is a time offset (s)
            self.components.append(SinusoidWind(amplitudes=amplitude, frequencies=freq, phase=phase))
        self._gusty = bool(np.any(self.gust_std > 0.0))

    def __call__(self, t: float) -> np.ndarray:
        """The wind velocity (3,) m/s at time ``t`` (s)."""
        w = np.array(self.components[0].update(t, None), dtype=np.float64)
        if self._gusty:
            for c in self.components[1:]:
                w += c.update(t, None)
        return w


def rotorpy_wind(mean_speed: float, seed: int | np.random.Generator | None = None, *,
                 direction: ArrayLike = (0.0, -1.0, 0.0), gust_std: ArrayLike | None = None,
                 n_modes: int = 8, freq_range: tuple[float, float] = (0.1, 2.0)) -> Callable[[float], np.ndarray]:
    """A gusty wind of time for :meth:`RotorPyPlant.step`, from RotorPy's wind models.

    Parameters
    ----------
    mean_speed : m/s
        Mean wind speed along ``direction``.
    seed : int or numpy.random.Generator, optional
        Seeds the gusts (the same seed, the same wind).
    direction : (3,)
        Direction of the mean wind (normalised); default -Y, a headwind for a quadrotor flying +Y.
    gust_std : m/s, scalar or (3,)
        Gust standard deviation per axis; default ``0.2 * |mean_speed|`` on every axis
        (turbulence intensity 20%).
    n_modes : int
        Sinusoidal gust components per axis.
    freq_range : (2,) Hz
        Range of the gust frequencies (log-uniform).

    Returns
    -------
    RotorPyWind
        ``wind(t) -> (3,)`` m/s, world frame.

    Notes
    -----
    The gusts are sums of ``rotorpy.wind.default_winds.SinusoidWind`` with seeded random frequencies and
    phases rather than RotorPy's Dryden model: in rotorpy 3.0.0 ``rotorpy.wind.dryden_winds`` imports
    ``torch`` (not a dependency of the wheel), draws from numpy's global generator (not seedable per
    trial without touching global state) and advances one ``dt`` per call regardless of ``t``.
    """
    d = as_vector3(direction, "direction")
    n = float(np.linalg.norm(d))
    if n == 0.0:
        raise InvalidInputError("direction must be nonzero")
    v = as_finite_float(mean_speed, "mean_speed")
    std = 0.2 * abs(v) if gust_std is None else gust_std
    return RotorPyWind(v * d / n, std, n_modes=n_modes, freq_range=freq_range, seed=seed)
