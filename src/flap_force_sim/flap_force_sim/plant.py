"""Pneumatic servo plant of the flap-wheel polishing spindle: model, RK4 integrator, batch.

ROS-free, numpy only. SI units throughout (m, s, N, Pa, kg, V).

State of one plant (``nx = 6``, order of :data:`STATE_NAMES`)::

    x = [S_v, P3, l_x, v, z, F_m]

``S_v`` signed effective valve area [m^2] (> 0 supply -> chamber, < 0 chamber -> exhaust),
``P3`` chamber pressure, absolute [Pa], ``l_x`` slide position [m] (+ toward the
workpiece), ``v`` slide velocity [m/s], ``z`` LuGre bristle deflection [m], ``F_m``
anti-alias-filtered sensor force [N].

Equations (paper Eqs 12-16 as reconstructed in the project's paper notes; docs/physics.md)::

    valve      dS_v/dt = (S_cmd(U) - S_v) / tau_v,
               S_cmd = A_max (U - U_h)/(U_max - U_h)   U > U_h
                     = A_max (U - U_d)/(U_d - U_min)   U < U_d,   0 in the dead band
    flow       m_in  = delta_f max(S_v, 0)  P_s tau_s(P3/P_s) / sqrt(T)     (intake)
               m_out = delta_f max(-S_v, 0) P3  tau_s(P1/P3)  / sqrt(T)     (exhaust, up = P3)
    chamber    dP3/dt = n R T (m_in - m_out - rho1 (P3 - P1)) / V - n P3 S_q v / V,
               V = V_w + S_q l_x
    contact    d = l_x - (l_surface + w(t) + wear(t)),
               F_p = max(0, C_z(R_jq) d^1.5 + 2 zeta sqrt(k(d) m) d_dot)  for d > 0, else 0
    friction   dz/dt = v - sigma0 |v| z / g(v),   g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2),
               F_f = sigma0 z + sigma1 exp(-(v/v_s)^2) dz/dt + sigma2 v    (LuGre)
    slide      m dv/dt = S_q (P3 - P1) - F_f - F_p + m g cos(A) - (F_r0 + k_r l_x) + F_stop
    sensor     dF_m/dt = (F_p + m_t (dv/dt - g cos A) - F_m) / tau_aa,
               sample_k = F_m(t_k) + bias + N(0, sigma^2) at t_k = k / f_s

The contact law (``C_z`` and the damping ``2 zeta sqrt(k m)``) comes from
:class:`~flap_force_sim.contact.ContactModel`: ``C_z`` is its ``force_coefficient`` and the
damped force is the formula of its ``damped_force`` (a test checks the two agree).

One source: the right-hand side is written once, for plain floats, in
:mod:`flap_force_sim.equations` (with the orifice laws of :mod:`flap_force_sim.flow`); every
backend is derived from it. Integration: classical RK4 in equal sub-steps of at most
``dt_sim`` inside each ``step(u, dt)`` (zero-order hold on the command), split at the sensor
sample instants and shortened where the fastest pole needs it for stability
(``PneumaticPlant._nsub``). A single plant runs those functions on plain Python floats,
inlined into one RK4 kernel (:mod:`flap_force_sim._inline`: no CPython call per stage); a
batch of N plants runs the same equations vectorised over (6, N) arrays (numpy, tested
against the scalar functions at random states to 1e-12).

Backends (``PneumaticPlant(backend=...)``): ``'python'`` is the above, the reference;
``'numba'`` compiles the same functions of :mod:`flap_force_sim.equations`
(:mod:`flap_force_sim._plant_numba`, numba optional, cached machine code), bit-identical to
the Python scalar path; ``'auto'`` (default) takes numba for batches (n > 1) when it is
importable and Python otherwise (see docs/physics.md, "Backends", for the measurements
behind the choice).
"""

from __future__ import annotations

import importlib.util
import math
from typing import NamedTuple, Sequence

import numpy as np

from . import _inline, equations
from .contact import ContactModel
from .flow import critical_ratio, flow_constants, laminar_slope, pressure_ratio, tau_s, tau_s_array
from .params import PlantParams

__all__ = [
    'PneumaticPlant',
    'Measurement',
    'ProfileSamples',
    'STATE_NAMES',
    'NX',
    'valve_area_command',
    'effective_command',
    'BACKENDS',
    'numba_available',
]

#: Names of the state components, in order.
STATE_NAMES = ('valve_area', 'pressure', 'position', 'velocity', 'bristle', 'sensor_filter')
#: Number of states per plant.
NX = len(STATE_NAMES)
#: Largest |lambda h| the integrator allows for the model's fastest pole (classical RK4
#: is stable up to 2.78 on the real axis and 2.83 on the imaginary axis) [-].
STABLE_STEP = 2.5
#: Most RK4 sub-steps one interval may take before the state is declared diverged [-].
MAX_SUBSTEPS = 100000
#: Accepted values of ``PneumaticPlant(backend=...)``.
BACKENDS = ('auto', 'python', 'numba')
#: Smallest batch that ``backend='auto'`` runs on numba (one plant stays on Python: a ROS
#: node or a short test then never pays numba's import and cache load, about 0.5 s) [-].
AUTO_NUMBA_MIN_PLANTS = 2


#: Functions inlined into :func:`flap_force_sim.equations.rk4` for the scalar Python kernel.
_INLINED = (equations.rhs, equations.contact_force, tau_s, pressure_ratio)
_inline.snapshot((equations.rk4,) + _INLINED)


def numba_available() -> bool:
    """Return True when numba can be imported (the compiled backend is usable).

    Only looks for the package; the import itself (about 0.3 s) happens when a plant first
    uses the numba backend.
    """
    return importlib.util.find_spec('numba') is not None


def _numba_kernels():
    """Return the compiled kernels module (imports numba on first use)."""
    from . import _plant_numba
    return _plant_numba


class Measurement(NamedTuple):
    """What the plant's sensors report, one entry per plant (arrays of shape (n,)).

    Attributes
    ----------
    force : ndarray
        Latest force-sensor sample [N] (filtered, biased, noisy), held between samples.
    pressure : ndarray
        Latest chamber-pressure sample, absolute [Pa].
    position : ndarray
        Slide position l_x [m].
    velocity : ndarray
        Slide velocity [m/s].
    time : float
        Plant time [s].
    """

    force: np.ndarray
    pressure: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    time: float


def _raise_kernel_status(status: int, t: float) -> None:
    """Raise for a compiled profile kernel's status (1: non-finite, 2: too stiff; 0: fine)."""
    if status == 1:
        raise FloatingPointError(f'plant state became non-finite after t = {t!r} s')
    if status == 2:
        raise FloatingPointError(f'plant state diverged or too stiff after t = {t!r} s: needs '
                                 f'more than {MAX_SUBSTEPS} sub-steps in one interval')


class ProfileSamples(NamedTuple):
    """Sensor samples of :meth:`PneumaticPlant.run_profile`.

    Attributes
    ----------
    time : ndarray, shape (m,)
        Sample instants [s].
    force : ndarray, shape (m, n)
        Force-sensor samples [N] (filtered, biased, noisy).
    pressure : ndarray, shape (m, n)
        Chamber-pressure samples, absolute [Pa].
    """

    time: np.ndarray
    force: np.ndarray
    pressure: np.ndarray


def effective_command(U, params: PlantParams):
    """Valve command with the dead band removed (Eq 12's ``u_i``).

    ``u_i = U - U_h`` above the band, ``U - U_d`` below it, 0 inside; ``U`` is first
    clipped to ``[u_min, u_max]``.

    Parameters
    ----------
    U : float or array_like
        Valve voltage [V].
    params : PlantParams

    Returns
    -------
    float or ndarray
        u_i [V].
    """
    U = np.clip(np.asarray(U, dtype=float), params.u_min, params.u_max)
    out = np.where(U > params.u_deadband_high, U - params.u_deadband_high,
                   np.where(U < params.u_deadband_low, U - params.u_deadband_low, 0.0))
    return out[()] if out.ndim == 0 else out


def valve_area_command(U, params: PlantParams):
    """Steady-state signed valve area for a voltage, ``S_cmd(U)`` [m^2].

    Linear from 0 at the dead-band edge to ``+valve_area_max`` at ``u_max`` (supply ->
    chamber) and to ``-valve_area_max`` at ``u_min`` (chamber -> exhaust).

    Parameters
    ----------
    U : float or array_like
        Valve voltage [V] (clipped to the valve's range).
    params : PlantParams

    Returns
    -------
    float or ndarray
        Signed area [m^2].
    """
    ui = np.asarray(effective_command(U, params), dtype=float)
    k_in = params.valve_area_max / (params.u_max - params.u_deadband_high)
    k_ex = params.valve_area_max / (params.u_deadband_low - params.u_min)
    out = np.where(ui > 0.0, k_in * ui, k_ex * ui)
    return out[()] if out.ndim == 0 else out


def _area_command(U, u_dh, u_dl, k_in, k_ex):
    """Valve-area command [m^2] of voltages ``U`` [V] already clipped to the valve's range.

    The operations of the scalar fast path (``_scmd1``) on arrays, so both agree to the bit.
    """
    return np.where(U > u_dh, k_in * (U - u_dh), np.where(U < u_dl, k_ex * (U - u_dl), 0.0))


class _Coeffs:
    """Per-plant coefficient arrays (shape (n,)) precomputed from the parameters."""

    def __init__(self, plist: Sequence[PlantParams]):
        def arr(fn):
            return np.array([fn(p) for p in plist], dtype=float)

        k = arr(lambda p: p.heat_ratio)
        R = arr(lambda p: p.gas_constant)
        self.u_min = arr(lambda p: p.u_min)
        self.u_max = arr(lambda p: p.u_max)
        self.u_dl = arr(lambda p: p.u_deadband_low)
        self.u_dh = arr(lambda p: p.u_deadband_high)
        self.k_in = arr(lambda p: p.valve_area_max / (p.u_max - p.u_deadband_high))
        self.k_ex = arr(lambda p: p.valve_area_max / (p.u_deadband_low - p.u_min))
        self.itv = arr(lambda p: 1.0 / p.valve_tau)
        self.dsq = arr(lambda p: p.flow_coefficient / math.sqrt(p.temperature))
        xi = [flow_constants(p.heat_ratio, p.gas_constant) for p in plist]
        self.xi1 = np.array([a for a, _ in xi])
        self.xi2 = np.array([b for _, b in xi])
        self.rc = arr(lambda p: critical_ratio(p.heat_ratio))
        self.ik = 1.0 / k
        self.lam_slope = arr(lambda p: laminar_slope(p.heat_ratio, p.gas_constant))
        self.npoly = arr(lambda p: p.polytropic_index)
        self.nRT = self.npoly * R * arr(lambda p: p.temperature)
        self.Sq = arr(lambda p: p.piston_area)
        self.npSq = self.npoly * self.Sq
        self.Vw = arr(lambda p: p.dead_volume)
        self.rho1 = arr(lambda p: p.leak_coefficient)
        self.P1 = arr(lambda p: p.p_atm)
        self.m = arr(lambda p: p.mass)
        self.im = 1.0 / self.m
        self.grav = arr(lambda p: p.gravity)
        self.Fc = arr(lambda p: p.friction_coulomb)
        self.dF = arr(lambda p: p.friction_static - p.friction_coulomb)
        self.ivs2 = arr(lambda p: 1.0 / p.stribeck_velocity ** 2)
        self.s0 = arr(lambda p: p.bristle_stiffness)
        self.s1 = arr(lambda p: p.bristle_damping)
        self.s2 = arr(lambda p: p.viscous)
        self.krs = arr(lambda p: p.return_spring_rate)
        self.Frs0 = arr(lambda p: p.return_spring_preload)
        self.kst = arr(lambda p: p.stop_stiffness)
        self.cst = arr(lambda p: p.stop_damping)
        self.L = arr(lambda p: p.stroke)
        self.lsurf = arr(lambda p: p.surface_position)
        self.zeta = arr(lambda p: p.contact.damping_ratio)
        self.mt = arr(lambda p: p.sensor_tool_mass)
        self.its = arr(lambda p: 1.0 / p.sensor_tau)
        self.Psa = arr(lambda p: p.p_supply_ripple)
        self.ws = arr(lambda p: 2.0 * math.pi * p.p_supply_ripple_freq)
        self.bias = arr(lambda p: p.sensor_bias)
        self.noise = arr(lambda p: p.sensor_noise_rms)
        self.pnoise = arr(lambda p: p.pressure_noise_rms)
        # runtime-changeable (set through PneumaticPlant's setters)
        self.Ps0 = arr(lambda p: p.p_supply)
        self.tilt = arr(lambda p: p.tilt_angle)
        self.R_jq = arr(lambda p: p.curvature_radius)
        self.wav_A = arr(lambda p: p.waviness_amplitude)
        self.wav_w = arr(lambda p: 2.0 * math.pi * p.feed_speed / p.waviness_wavelength)
        self.wav_phi = np.zeros(len(plist))
        self.wear_rate = arr(lambda p: p.wear_rate)
        self.wear_c = np.zeros(len(plist))
        self.Cz = np.zeros(len(plist))
        self.cd = np.zeros(len(plist))
        self.gcos = np.zeros(len(plist))
        self.Fg = np.zeros(len(plist))
        self.flags()

    def flags(self):
        """Recompute derived runtime values and the 'is this term active' flags."""
        self.gcos = self.grav * np.cos(self.tilt)
        self.Fg = self.m * self.gcos
        self.has_ripple = bool(np.any(self.Psa != 0.0))
        self.has_wav = bool(np.any(self.wav_A != 0.0))
        self.has_wear = bool(np.any(self.wear_rate != 0.0) or np.any(self.wear_c != 0.0))

    def row(self, i: int) -> dict:
        """Plain-float coefficients of plant ``i`` (for the scalar fast path)."""
        out = {}
        for name, val in vars(self).items():
            if isinstance(val, np.ndarray):
                out[name] = float(val[i])
            else:
                out[name] = val
        return out


def _orifice_vec(pu, pd, c):
    """Signed ``P_hi tau_s(P_lo/P_hi)``, positive from ``pu`` to ``pd`` [Pa sqrt(K) s/m]."""
    hi = np.maximum(pu, pd)
    lo = np.minimum(pu, pd)
    tau = tau_s_array(lo / hi, c.rc, c.xi1, c.xi2, c.ik, c.lam_slope)
    return np.sign(pu - pd) * hi * tau


def _boundary_vec(t, c):
    """Slide position of first touch ``l_surface + w(t) + wear(t)`` and its rate."""
    lc = c.lsurf
    rate = 0.0
    if c.has_wav:
        ph = c.wav_w * t + c.wav_phi
        lc = lc + c.wav_A * np.sin(ph)
        rate = c.wav_A * c.wav_w * np.cos(ph)
    if c.has_wear:
        lc = lc + c.wear_c + c.wear_rate * t
        rate = rate + c.wear_rate
    return lc, rate


def _contact_vec(t, lx, v, c):
    """Damped contact force (>= 0) and interference ``d`` for arrays of plants."""
    lc, rate = _boundary_vec(t, c)
    d = lx - lc
    dp = np.maximum(d, 0.0)
    sd = np.sqrt(dp)
    F = np.maximum(c.Cz * dp * sd + c.cd * np.sqrt(sd) * (v - rate), 0.0)
    return F, d


def _deriv_vec(t, X, Scmd, c):
    """Time derivative of the (6, n) state for a held valve-area command ``Scmd``."""
    Sv, P, lx, v, z, Fs = X
    Ps = c.Ps0 + c.Psa * np.sin(c.ws * t) if c.has_ripple else c.Ps0
    # one orifice per plant: supply -> chamber when the spool is open to supply, else
    # chamber -> exhaust; dsq S_v phi is then the net inflow in both cases
    to_supply = Sv > 0.0
    mdot = c.dsq * Sv * _orifice_vec(np.where(to_supply, Ps, P), np.where(to_supply, P, c.P1), c)
    dP = (c.nRT * (mdot - c.rho1 * (P - c.P1)) - c.npSq * P * v) / (c.Vw + c.Sq * lx)
    Fc, _ = _contact_vec(t, lx, v, c)
    e = np.exp(-(v * v) * c.ivs2)
    dz = v - c.s0 * np.abs(v) * z / (c.Fc + c.dF * e)
    F = (c.Sq * (P - c.P1) - (c.s0 * z + c.s1 * e * dz + c.s2 * v) - Fc + c.Fg
         - (c.Frs0 + c.krs * lx))
    if np.any((lx < 0.0) | (lx > c.L)):
        pen_lo = np.maximum(-lx, 0.0)
        pen_hi = np.maximum(lx - c.L, 0.0)
        F = F + (np.maximum(c.kst * pen_lo - c.cst * v, 0.0) * (pen_lo > 0.0)
                 - np.maximum(c.kst * pen_hi + c.cst * v, 0.0) * (pen_hi > 0.0))
    a = F * c.im
    out = np.empty((NX, Sv.shape[0]))
    out[0] = (Scmd - Sv) * c.itv
    out[1] = dP
    out[2] = v
    out[3] = a
    out[4] = dz
    out[5] = (Fc + c.mt * (a - c.gcos) - Fs) * c.its
    return out


def _rk4_vec(X, t, h, nsub, Scmd, c):
    """Advance the (6, n) state by ``nsub`` RK4 steps of ``h`` from ``t``."""
    hh = 0.5 * h
    h6 = h / 6.0
    for i in range(nsub):
        ti = t + i * h
        k1 = _deriv_vec(ti, X, Scmd, c)
        k2 = _deriv_vec(ti + hh, X + hh * k1, Scmd, c)
        k3 = _deriv_vec(ti + hh, X + hh * k2, Scmd, c)
        k4 = _deriv_vec(ti + h, X + h * k3, Scmd, c)
        X = X + h6 * (k1 + 2.0 * (k2 + k3) + k4)
    return X


def _make_scalar_kernel(q: dict):
    """Build the scalar RK4 integrator of one plant from its plain-float coefficients.

    Returns ``(integrate, contact)``: ``integrate(x0, ..., x5, t, h, nsub, Scmd) -> tuple``
    of the 6 new state values and ``contact(t, l, v) -> float``. ``integrate`` is
    :func:`flap_force_sim.equations.rk4` with the right-hand side, the contact law and the
    orifice-flow laws inlined (:func:`flap_force_sim._inline.inline_kernel`), the coefficients
    bound as local variables and the inactive disturbance terms left out: the same operations
    as the plain functions, without CPython's per-call overhead (``integrate.source`` holds
    the generated code).
    """
    values = tuple(float(q[name]) for name in equations.FIELDS)
    flags = dict(ripple=q['Psa'] != 0.0, wav=q['wav_A'] != 0.0,
                 wear=q['wear_rate'] != 0.0 or q['wear_c'] != 0.0)
    integrate = _inline.inline_kernel(equations.rk4, _INLINED, equations.COEFFS, values, flags)
    cell = [values]  # coefficients of contact(), changed with the contact law
    i_cz, i_cd = equations.FIELDS.index('Cz'), equations.FIELDS.index('cd')

    def set_contact(Cz_new: float, cd_new: float) -> None:
        """Change C_z and the damping coefficient in place (a new curvature radius).

        Cheap, where regenerating the kernel costs about 2 ms.
        """
        integrate.__kwdefaults__['Cz'] = Cz_new
        integrate.__kwdefaults__['cd'] = cd_new
        row = list(cell[0])
        row[i_cz], row[i_cd] = Cz_new, cd_new
        cell[0] = tuple(row)

    integrate.set_contact = set_contact
    wav, wear = flags['wav'], flags['wear']

    def contact(t, lx, v):
        return equations.contact_force(cell[0], t, lx, v, wav, wear)

    return integrate, contact


class PneumaticPlant:
    """N independent pneumatic polishing-force plants, integrated together.

    Parameters
    ----------
    params : PlantParams or sequence of PlantParams
        One parameter set per plant (a single one makes ``n = 1``). All plants of a
        batch must share ``sensor_rate`` (their samples are taken together).
    seed : int, sequence of int, or None
        Seed of the sensor-noise generator (``numpy.random.default_rng``). A batch
        draws its noise as one vector per sample, so a batch's noise is not that of
        single runs with the same seed; each is deterministic for a given seed and n.
    dt_sim : float
        Largest RK4 sub-step [s] (default 50 us). Each ``step`` is split into equal
        sub-steps no longer than this, and shorter where the model's fastest pole needs
        it for RK4 stability (``|lambda h| <= 2.5``): the end stops, sensor filter,
        spool, contact and sticking-bristle modes (fixed), and the LuGre bristle pole
        ``sigma0 |v| / F_c``, which grows with the slide speed. So a coarse ``dt_sim``
        (e.g. 0.5 ms for Monte Carlo runs) stays stable in fast free motion.
    fast_path : bool
        Python backend only: use the scalar (plain-float) integrator when ``n == 1``
        (default True). Same equations; about 10x faster for one plant.
    backend : {'auto', 'python', 'numba'}
        Integrator implementation. ``'python'``: the inlined scalar kernel for one plant,
        numpy for a batch (the reference). ``'numba'``: the same equations compiled with numba
        (one plant and batches; needs the optional numba package, ImportError otherwise);
        the first use on a machine compiles for about 30 s, later processes load the
        cached code in about 0.5 s (import included). ``'auto'`` (default): numba for
        batches of at least :data:`AUTO_NUMBA_MIN_PLANTS` plants when numba is
        installed, else Python. Results agree with the Python path to rounding (about
        1e-13 relative).

    Attributes
    ----------
    n : int
        Number of plants.
    backend : str
        The backend in use, ``'python'`` or ``'numba'`` (``'auto'`` resolved).
    params : tuple of PlantParams
    contact_models : tuple of ContactModel
        The contact law of each plant.

    Notes
    -----
    After construction the plants are reset with :meth:`reset` defaults: at rest,
    valve exhausted, chamber at atmosphere, wheel touching the surface with zero force.
    """

    nx = NX

    def __init__(self, params, seed: int | None = 0, dt_sim: float = 5e-5,
                 fast_path: bool = True, backend: str = 'auto'):
        if isinstance(params, PlantParams):
            plist = (params,)
        else:
            plist = tuple(params)
            if not plist:
                raise ValueError('params: need at least one PlantParams')
            for i, p in enumerate(plist):
                if not isinstance(p, PlantParams):
                    raise TypeError(f'params[{i}] must be a PlantParams, got {type(p).__name__}')
        if not (isinstance(dt_sim, (int, float)) and dt_sim > 0 and math.isfinite(dt_sim)):
            raise ValueError(f'dt_sim must be a positive number of seconds, got {dt_sim!r}')
        rates = {p.sensor_rate for p in plist}
        if len(rates) > 1:
            raise ValueError(f'sensor_rate must be the same for all plants of a batch, '
                             f'got {sorted(rates)}')
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, "
                             f"got {backend!r}")
        if backend == 'numba' and not numba_available():
            raise ImportError("backend='numba' needs the numba package (pip install numba, "
                              "pinned in ros2_ws/requirements.txt); use backend='python' or "
                              "'auto' to run without it")
        if backend == 'auto':
            backend = ('numba' if len(plist) >= AUTO_NUMBA_MIN_PLANTS and numba_available()
                       else 'python')
        self.backend = backend
        self._nb = _numba_kernels() if backend == 'numba' else None
        if self._nb is not None:
            self._nb.warm_up()  # compile or load every kernel now, not within a run
        self._nb_C = None
        self._record = None  # run_profile: list collecting (t, force, pressure) samples
        self.params = plist
        self.n = len(plist)
        self.dt_sim = float(dt_sim)
        self.fast_path = bool(fast_path)
        self._fs = plist[0].sensor_rate
        self._c = _Coeffs(plist)
        cache: dict = {}
        self.contact_models = tuple(cache.setdefault(p.contact, ContactModel(p.contact))
                                    for p in plist)
        self._rng = np.random.default_rng(seed)
        c = self._c
        self._pnoise = bool(np.any(c.pnoise != 0.0))
        self._update_contact()
        self.reset()

    # ------------------------------------------------------------------ internals
    def _bcast(self, value, name: str) -> np.ndarray:
        a = np.asarray(value, dtype=float)
        if a.ndim == 0:
            a = np.full(self.n, float(a))
        if a.shape != (self.n,):
            raise ValueError(f'{name} must be a scalar or have shape ({self.n},), got {a.shape}')
        return a.copy()

    def _update_contact(self):
        c = self._c
        Cz = np.empty(self.n)
        groups: dict = {}
        for i, m in enumerate(self.contact_models):
            groups.setdefault(id(m), (m, []))[1].append(i)
        for m, idx in groups.values():
            Cz[idx] = m.force_coefficient(c.R_jq[idx])
        c.Cz = Cz
        # damped_force of ContactModel: c(d) = 2 zeta sqrt(1.5 C_z sqrt(d) m) = cd d^(1/4)
        c.cd = 2.0 * c.zeta * np.sqrt(1.5 * Cz * c.m)
        kernel = getattr(self, '_kernel', None)
        if kernel is not None:  # keep the generated scalar kernel, change its contact law only
            kernel[0].set_contact(float(c.Cz[0]), float(c.cd[0]))
        else:
            self._kernel = None
        self._nb_C = None
        self._refresh_bounds()

    def _refresh_bounds(self):
        c = self._c
        self._a_bound = (c.Sq * (c.Ps0 + c.Psa - c.P1) + c.Fc + c.dF + c.m * c.grav
                         + c.Frs0 + c.krs * c.L) * c.im
        self._lam_static = self._static_stiffness()
        self._sig_over_fc0 = float(c.s0[0] / c.Fc[0])
        self._q1 = tuple(float(a[0]) for a in (c.u_min, c.u_max, c.u_dh, c.u_dl, c.k_in, c.k_ex))
        self._a_bound0 = float(self._a_bound[0])

    def _scalar(self):
        if self._kernel is None:
            self._kernel = _make_scalar_kernel(self._c.row(0))
        return self._kernel

    def _scmd(self, u) -> np.ndarray:
        c = self._c
        U = np.clip(self._bcast(u, 'u_volts'), c.u_min, c.u_max)
        if not np.all(np.isfinite(U)):
            raise ValueError('u_volts must be finite')
        return _area_command(U, c.u_dh, c.u_dl, c.k_in, c.k_ex)

    def _scmd1(self, u) -> float:
        """Valve-area command of a single plant as a float (fast path of :meth:`_scmd`)."""
        if isinstance(u, (float, int)):
            U = float(u)
        else:
            a = np.asarray(u, dtype=float)
            if a.size != 1 or a.ndim > 1:
                raise ValueError(f'u_volts must be a scalar or have shape (1,), got {a.shape}')
            U = float(a.reshape(-1)[0])
        if not math.isfinite(U):
            raise ValueError('u_volts must be finite')
        q = self._q1
        U = min(max(U, q[0]), q[1])
        if U > q[2]:
            return q[4] * (U - q[2])
        if U < q[3]:
            return q[5] * (U - q[3])
        return 0.0

    def _static_stiffness(self) -> float:
        """Largest state-independent rate of the model over all plants [1/s] (RK4 step bound)."""
        c = self._c
        k_contact = 1.5 * c.Cz * np.sqrt(2e-3)  # contact stiffness at 2 mm infeed (several kN)
        lam = np.maximum.reduce([
            np.sqrt(c.kst * c.im) + 0.5 * c.cst * c.im,      # end stop
            c.its, c.itv,                                    # sensor filter, spool
            c.nRT / c.Vw * c.dsq * (c.k_in * (c.u_max - c.u_dh)) * c.lam_slope,  # laminar flow
            np.sqrt(c.s0 * c.im) + c.s1 * c.im,              # sticking bristles
            np.sqrt(k_contact * c.im) + c.cd * 0.2 * c.im,   # contact mode
        ])
        return float(np.max(lam))

    def _nsub(self, T: float, v) -> int:
        """Sub-steps for an interval T: at most dt_sim long, and RK4-stable for the bristles."""
        n0 = math.ceil(T / self.dt_sim * (1.0 - 1e-12))
        # LuGre bristle pole sigma0 |v| / F_c, with the speed the slide can gain within T
        c = self._c
        if self.n == 1:
            lam_b = self._sig_over_fc0 * (abs(float(v[0])) + self._a_bound0 * T)
        else:
            lam_b = float(np.max(c.s0 / c.Fc * (np.abs(v) + self._a_bound * T)))
        lam = max(self._lam_static, lam_b)
        if not lam * T < MAX_SUBSTEPS * STABLE_STEP:   # also catches NaN
            raise FloatingPointError(
                f'plant state diverged or too stiff: {lam!r} 1/s needs more than '
                f'{MAX_SUBSTEPS} sub-steps in {T!r} s')
        return max(1, n0, math.ceil(T * lam / STABLE_STEP))

    def _coeff_matrix(self) -> np.ndarray:
        """Coefficients of the numba kernels, rebuilt after a run-time setting changed."""
        if self._nb_C is None:
            self._nb_C = self._nb.pack(self._c, self.n)
        return self._nb_C

    def _integrate(self, t, T, Scmd):
        if T <= 1e-15:
            return
        nsub = self._nsub(T, self._X[3])
        h = T / nsub
        if self._nb is not None:
            c = self._c
            C = self._coeff_matrix()
            X = self._X
            if not X.flags.c_contiguous:
                X = self._X = np.ascontiguousarray(X)
            if self.n == 1:
                ok = self._nb.rk4_one(X, C, t, h, nsub, float(Scmd), c.has_ripple, c.has_wav,
                                      c.has_wear)
            else:
                ok = self._nb.rk4_batch(X, C, t, h, nsub, Scmd, c.has_ripple, c.has_wav,
                                        c.has_wear)
            if not ok:
                raise FloatingPointError(f'plant state became non-finite at t = {t + T!r} s')
            return
        if self.n == 1 and self.fast_path:
            x = self._scalar()[0](*self._X[:, 0].tolist(), t, h, nsub, Scmd)
            self._X[:, 0] = x
            if not all(map(math.isfinite, x)):
                raise FloatingPointError(f'plant state became non-finite at t = {t + T!r} s')
            return
        self._X = _rk4_vec(self._X, t, h, nsub, Scmd, self._c)
        if not np.all(np.isfinite(self._X)):
            raise FloatingPointError(f'plant state became non-finite at t = {t + T!r} s')

    def _sample(self):
        c = self._c
        if self.n == 1:
            self._y = self._X[5] + c.bias + c.noise * self._rng.standard_normal()
            if self._pnoise:
                self._yp = self._X[1] + c.pnoise * self._rng.standard_normal()
            else:
                self._yp = self._X[1].copy()
            return
        self._y = self._X[5] + c.bias + c.noise * self._rng.standard_normal(self.n)
        if self._pnoise:
            self._yp = self._X[1] + c.pnoise * self._rng.standard_normal(self.n)
        else:
            self._yp = self._X[1].copy()

    # ------------------------------------------------------------------ public API
    def reset(self, gap=None, force=None, t0: float = 0.0, seed: int | None = None):
        """Put every plant at rest at time ``t0``.

        Parameters
        ----------
        gap : float or array_like, optional
            Distance of the wheel from the surface [m], >= 0 (0: touching, zero force).
            Used when ``force`` is None: valve spool at full exhaust (the safe state),
            chamber at atmosphere, bristles relaxed. Default (None): touching, or fully
            extended (``l_x = stroke``) where the surface lies beyond the stroke.
        force : float or array_like, optional
            Start instead in static equilibrium pressing with this contact force [N]:
            valve open just enough to make up for the leak, chamber pressure
            ``P1 + (F - m g cos A + F_spring)/S_q``, slide at the matching deformation,
            relaxed bristles, sensor filter settled.
        t0 : float
            Start time [s].
        seed : int, optional
            Reseed the noise generator.

        Notes
        -----
        Runtime settings (tilt, supply pressure, curvature, waviness amplitude, wavelength
        and feed, wear rate) are kept; the accumulated wear restarts at 0 and the waviness
        phase at 0 at ``t0``.

        Raises
        ------
        ValueError
            For a negative gap, a start position outside the stroke, or a force the
            supply cannot hold.
        """
        c = self._c
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        t0 = float(t0)
        self._t = t0
        # continuous disturbances restart with zero wear and waviness phase 0 at t0
        c.wav_phi = -c.wav_w * t0
        c.wear_c = -c.wear_rate * t0
        c.flags()
        self._kernel = None
        self._nb_C = None
        lc, _ = _boundary_vec(t0, c)
        lc = np.broadcast_to(lc, (self.n,)).astype(float)
        X = np.zeros((NX, self.n))
        if force is None:
            if gap is None:
                gap = np.maximum(lc - c.L, 0.0)
            gap = self._bcast(gap, 'gap')
            if np.any(gap < 0):
                raise ValueError(f'gap must be >= 0, got {float(gap.min())!r}')
            l0 = lc - gap
            X[0] = -c.k_ex * (c.u_dl - c.u_min)  # spool at full exhaust
            X[1] = c.P1
            X[2] = l0
        else:
            F0 = self._bcast(force, 'force')
            if np.any(F0 < 0):
                raise ValueError(f'force must be >= 0, got {float(F0.min())!r}')
            l0 = lc + np.array([m.deformation(F0[i], c.R_jq[i])
                                for i, m in enumerate(self.contact_models)])
            P3 = c.P1 + (F0 - c.Fg + c.Frs0 + c.krs * l0) / c.Sq
            if np.any(P3 < c.P1):
                i = int(np.argmax(P3 < c.P1))
                raise ValueError(f'force {float(F0[i])!r} N of plant {i} is below what gravity '
                                 f'alone presses')
            phi = _orifice_vec(c.Ps0, P3, c)
            if np.any(phi <= 0.0) or np.any(P3 >= c.Ps0):
                i = int(np.argmax(P3 >= c.Ps0))
                raise ValueError(f'force {float(F0[i])!r} N of plant {i} needs more than the '
                                 f'supply pressure')
            Sv = c.rho1 * (P3 - c.P1) / (c.dsq * phi)
            X[0] = Sv
            X[1] = P3
            X[2] = l0
            X[5] = F0
        if np.any(l0 < 0.0) or np.any(l0 > c.L):
            i = int(np.argmax((l0 < 0.0) | (l0 > c.L)))
            raise ValueError(f'start position {float(l0[i])!r} m of plant {i} is outside the '
                             f'stroke [0, {float(c.L[i])!r}] m (check surface_position and gap)')
        self._X = X
        self._k = math.floor(t0 * self._fs + 1e-9) + 1
        self._sample()

    def step(self, u_volts, dt: float):
        """Advance all plants by ``dt`` seconds holding the valve command.

        Parameters
        ----------
        u_volts : float or array_like
            Valve voltage [V], scalar or shape (n,); clipped to ``[u_min, u_max]``.
        dt : float
            Duration [s], > 0 (typically the control period). Split into RK4
            sub-steps of at most ``dt_sim`` and at the sensor sample instants.
        """
        dt = float(dt)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be a positive number of seconds, got {dt!r}')
        if self.n == 1 and (self.fast_path or self._nb is not None):
            Scmd = self._scmd1(u_volts)
        else:
            Scmd = self._scmd(u_volts)
        t = self._t
        t_end = t + dt
        # a sample instant within tol of the interval's end belongs to it, and the end snaps
        # to it: rounding of long sums of dt never makes a sample one step late
        tol = 1e-6 * min(dt, 1.0 / self._fs)
        while True:
            ts = self._k / self._fs
            if ts <= t_end + tol:
                self._integrate(t, ts - t, Scmd)
                t = ts
                self._sample()
                if self._record is not None:
                    self._record.append((ts, self._y.copy(), self._yp.copy()))
                self._k += 1
                if abs(t_end - ts) <= tol:
                    t_end = ts
                    break
            else:
                if t_end - t > tol:
                    self._integrate(t, t_end - t, Scmd)
                break
        self._t = t_end

    def run_profile(self, u_volts, dt: float) -> "ProfileSamples":
        """Play a whole valve-command profile: ``step(u_volts[j], dt)`` for every ``j``.

        For open-loop work (a recorded ``valve_command`` replayed through the model, system
        identification, the speed benchmark). On the numba backend one plant runs the whole
        profile inside one compiled call, with no Python between control periods; otherwise
        (Python backend, or a batch) it loops over :meth:`step`. Both give the same samples
        as the loop to the bit (same sub-steps, same sample instants, same noise draws).

        Parameters
        ----------
        u_volts : array_like, shape (K,) or (K, n)
            Valve voltage of each control period [V] (of each plant for a batch).
        dt : float
            Control period [s], > 0.

        Returns
        -------
        ProfileSamples
            Every sensor sample taken during the profile: times [s], shape (m,); force [N]
            and chamber pressure [Pa], shape (m, n). The plant ends at ``t0 + K dt`` with
            :meth:`measure` holding the last samples, as after the loop.

        Raises
        ------
        ValueError
            Non-finite command, bad shape or ``dt``.
        FloatingPointError
            The state became non-finite or too stiff within an interval; as after a failing
            :meth:`step`, the plant's time is where that interval began and its state is
            not to be trusted (reset it).
        """
        dt = float(dt)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be a positive number of seconds, got {dt!r}')
        U = np.asarray(u_volts, dtype=float)
        if U.ndim == 1 and self.n == 1:
            U = U[:, None]
        if U.ndim != 2 or U.shape[1] != self.n:
            raise ValueError(f'u_volts must have shape (K,) or (K, {self.n}), '
                             f'got {np.shape(u_volts)}')
        if not np.all(np.isfinite(U)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(U), axis=1))[0])
            raise ValueError(f'u_volts must be finite: period {bad} is not')
        K = U.shape[0]
        if self.n != 1 or self._nb is None:
            self._record = rec = []
            try:
                for j in range(K):
                    self.step(U[j], dt)
            finally:
                self._record = None
            return ProfileSamples(np.array([r[0] for r in rec], dtype=float),
                                  np.array([r[1] for r in rec], dtype=float).reshape(-1, self.n),
                                  np.array([r[2] for r in rec], dtype=float).reshape(-1, self.n))
        c = self._c
        q = self._q1
        Scmd = _area_command(np.clip(U[:, 0], q[0], q[1]), q[2], q[3], q[4], q[5])
        cap = int(math.ceil(K * dt * self._fs)) + 2
        out_t = np.empty(cap)
        out_f = np.empty(cap)
        out_p = np.empty(cap)
        X = self._X
        if not X.flags.c_contiguous:
            X = self._X = np.ascontiguousarray(X)
        t, k, m, status = self._nb.run_profile_one(
            X, self._coeff_matrix(), float(self._t), int(self._k), float(self._fs), dt, Scmd,
            self.dt_sim, float(self._lam_static), self._sig_over_fc0, self._a_bound0,
            STABLE_STEP, MAX_SUBSTEPS, c.has_ripple, c.has_wav, c.has_wear, out_t, out_f, out_p)
        y, yp = self._noisy_samples(out_f[:m], out_p[:m])
        self._t, self._k = float(t), int(k)
        _raise_kernel_status(status, t)
        return ProfileSamples(out_t[:m].copy(), y[:, None], yp[:, None])

    def _noisy_samples(self, F: np.ndarray, P: np.ndarray):
        """Sensor samples of one plant from noise-free force and pressure; the last one held.

        Noise in the order :meth:`_sample` draws it: force, then pressure when it has noise.
        """
        c = self._c
        m = F.size
        z = self._rng.standard_normal(m * (2 if self._pnoise else 1)).reshape(m, -1)
        y = F + c.bias[0] + c.noise[0] * z[:, 0]
        yp = P + c.pnoise[0] * z[:, 1] if self._pnoise else P.copy()
        if m:
            self._y = y[-1:].copy()
            self._yp = yp[-1:].copy()
        return y, yp

    def run_intervals(self, u_volts, h) -> "ProfileSamples":
        """Play valve commands held for intervals of their own lengths, sampled at each end.

        Interval ``j`` holds ``u_volts[j]`` for ``h[j]`` seconds; the sensors are read at its
        end (as :meth:`sample` after each :meth:`step`), not on the sensor clock. For the
        replay of a recording whose valve side ran irregular periods: ``plant_sim``'s ticks
        and a DAQ bridge's exchanges each read the force and then hold one voltage until the
        next, and their ``valve_applied`` stamps say when. One plant only. On the numba backend
        one compiled call; otherwise a loop over :meth:`step` (the same to the integration's
        accuracy, not to the bit: :meth:`step` also cuts at the sensor instants).

        Parameters
        ----------
        u_volts : array_like, shape (K,)
            Valve voltage of each interval [V].
        h : array_like, shape (K,)
            Length of each interval [s], > 0.

        Returns
        -------
        ProfileSamples
            Times of the interval ends [s], shape (K,); force [N] and chamber pressure [Pa]
            read there, shape (K, 1) (biased and noisy, as :meth:`sample`).

        Raises
        ------
        ValueError
            More than one plant, non-finite command, or a length that is not positive.
        FloatingPointError
            The state became non-finite or too stiff; the plant's time is where the failing
            interval began.
        """
        if self.n != 1:
            raise ValueError(f'run_intervals plays one plant, this one has {self.n}')
        U = np.asarray(u_volts, dtype=float).reshape(-1)
        H = np.asarray(h, dtype=float).reshape(-1)
        if U.shape != H.shape:
            raise ValueError(f'u_volts and h must have the same length, got {U.size} and '
                             f'{H.size}')
        if not np.all(np.isfinite(U)):
            raise ValueError(f'u_volts must be finite: interval '
                             f'{int(np.flatnonzero(~np.isfinite(U))[0])} is not')
        if not np.all(np.isfinite(H) & (H > 0.0)):
            bad = int(np.flatnonzero(~(np.isfinite(H) & (H > 0.0)))[0])
            raise ValueError(f'h must be positive seconds: interval {bad} is {H[bad]!r}')
        K = U.size
        c = self._c
        t_start = float(self._t)
        F = np.empty(K)
        P = np.empty(K)
        if self._nb is None:
            for j in range(K):
                self.step(U[j], H[j])
                F[j] = self._X[5, 0]
                P[j] = self._X[1, 0]
        else:
            q = self._q1
            Scmd = _area_command(np.clip(U, q[0], q[1]), q[2], q[3], q[4], q[5])
            X = self._X
            if not X.flags.c_contiguous:
                X = self._X = np.ascontiguousarray(X)
            t, done, status = self._nb.run_intervals_one(
                X, self._coeff_matrix(), t_start, H, Scmd, self.dt_sim,
                float(self._lam_static), self._sig_over_fc0, self._a_bound0, STABLE_STEP,
                MAX_SUBSTEPS, c.has_ripple, c.has_wav, c.has_wear, F, P)
            self._t = float(t)
            self._k = math.floor(self._t * self._fs + 1e-9) + 1
            _raise_kernel_status(status, t)
        y, yp = self._noisy_samples(F, P)
        return ProfileSamples(t_start + np.cumsum(H), y[:, None], yp[:, None])

    def sample(self) -> Measurement:
        """Read the sensors now, off the sensor clock, and return :meth:`measure`.

        The force and pressure samples are taken at the present state (with fresh noise) and
        held from here, as a DAQ that reads the sensor at each exchange; between calls
        :meth:`step` still samples at the sensor instants ``k / sensor_rate``. ``plant_sim``
        reads its sensors this way at every tick, so that a published sample is the state at
        its stamp, whatever the tick's jitter.
        """
        self._sample()
        return self.measure()

    def measure(self) -> Measurement:
        """Latest sensor readings.

        Returns
        -------
        Measurement
            Force-sensor sample [N] and chamber-pressure sample [Pa] (held since the
            last sample instant), slide position [m] and velocity [m/s] now, and the time [s].
        """
        return Measurement(self._y.copy(), self._yp.copy(), self._X[2].copy(),
                           self._X[3].copy(), self._t)

    @property
    def time(self) -> float:
        """Plant time [s]."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """Copy of the state, shape (n, nx), columns in :data:`STATE_NAMES` order."""
        return self._X.T.copy()

    @state.setter
    def state(self, x):
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n, NX):
            raise ValueError(f'state must have shape ({self.n}, {NX}), got {x.shape}')
        self._X = x.T.copy()

    @property
    def true_force(self) -> np.ndarray:
        """Noise-free contact force of each plant now (damped, >= 0) [N], shape (n,)."""
        if self.n == 1 and self._nb is not None:
            c = self._c
            return np.array([self._nb.contact_one(self._coeff_matrix(), self._t,
                                                  float(self._X[2, 0]), float(self._X[3, 0]),
                                                  c.has_wav, c.has_wear)])
        if self.n == 1 and self.fast_path:
            return np.array([self._scalar()[1](self._t, float(self._X[2, 0]),
                                               float(self._X[3, 0]))])
        F, _ = _contact_vec(self._t, self._X[2], self._X[3], self._c)
        return np.broadcast_to(F, (self.n,)).copy()

    def contact_force(self, x, t: float | None = None) -> np.ndarray:
        """Noise-free contact force [N] of a given state, a pure function (no side effects).

        Parameters
        ----------
        x : array_like
            State, shape (n, nx) or flattened (n * nx,).
        t : float, optional
            Time [s] for the surface disturbances; default the plant time.

        Returns
        -------
        ndarray
            Contact force per plant [N], shape (n,).
        """
        X = np.asarray(x, dtype=float).reshape(self.n, NX).T
        F, _ = _contact_vec(self._t if t is None else float(t), X[2], X[3], self._c)
        return np.broadcast_to(F, (self.n,)).copy()

    @property
    def deformation(self) -> np.ndarray:
        """Interference ``d`` of wheel and surface now [m] (negative: clear), shape (n,)."""
        _, d = _contact_vec(self._t, self._X[2], self._X[3], self._c)
        return np.broadcast_to(d, (self.n,)).copy()

    @property
    def pressure(self) -> np.ndarray:
        """True chamber pressure now, absolute [Pa], shape (n,)."""
        return self._X[1].copy()

    def rhs(self, t: float, x, u):
        """Time derivative of the state, a pure function of its arguments.

        Uses the plants' parameters and the current runtime settings (tilt, supply,
        curvature, waviness, wear); changes nothing. Usable with ``scipy.integrate.solve_ivp``::

            solve_ivp(lambda t, y: plant.rhs(t, y, u), (t0, t1), plant.state.ravel())

        Parameters
        ----------
        t : float
            Time [s].
        x : array_like
            State, shape (n, nx) or flattened (n * nx,).
        u : float or array_like
            Valve voltage [V], scalar or (n,).

        Returns
        -------
        ndarray
            dx/dt in the shape of ``x``.
        """
        x = np.asarray(x, dtype=float)
        shape = x.shape
        X = x.reshape(self.n, NX).T
        return _deriv_vec(float(t), X, self._scmd(u), self._c).T.reshape(shape)

    # ------------------------------------------------------------- runtime physics
    def set_tilt_angle(self, angle):
        """Set the A-axis angle between the extension direction and down-vertical [rad].

        Gravity then pushes the slide toward the workpiece with ``m g cos(angle)``.
        """
        a = self._bcast(angle, 'angle')
        if not np.all(np.isfinite(a)):
            raise ValueError('angle must be finite')
        self._c.tilt = a
        self._c.flags()
        self._kernel = None
        self._nb_C = None

    def set_supply_pressure(self, pressure):
        """Set the mean supply pressure, absolute [Pa] (above atmosphere plus ripple)."""
        p = self._bcast(pressure, 'pressure')
        c = self._c
        if not np.all(np.isfinite(p)) or np.any(p - c.Psa <= c.P1):
            raise ValueError('supply pressure must be finite and exceed atmosphere plus ripple')
        c.Ps0 = p
        self._kernel = None
        self._nb_C = None
        self._refresh_bounds()

    def set_leak_coefficient(self, coefficient):
        """Set the chamber leak coefficient rho_1 [kg/(s Pa)] (>= 0; fault injection)."""
        k = self._bcast(coefficient, 'coefficient')
        if not np.all(np.isfinite(k)) or np.any(k < 0.0):
            raise ValueError('leak coefficient must be finite and >= 0')
        self._c.rho1 = k
        self._kernel = None
        self._nb_C = None

    def set_curvature_radius(self, radius):
        """Set the signed workpiece curvature radius R_jq at the contact [m].

        > 0 convex, < 0 concave (``|R| > R_wheel``), ``inf`` flat.
        """
        r = self._bcast(radius, 'radius')
        old = self._c.R_jq
        self._c.R_jq = r
        try:
            self._update_contact()
        except ValueError:
            self._c.R_jq = old
            self._update_contact()
            raise

    def set_waviness(self, amplitude=None, wavelength=None, feed_speed=None):
        """Change the surface waviness ``w(t) = a sin(2 pi feed t / lambda + phi)``.

        The phase stays continuous at the current time. Arguments left None keep their value.

        Parameters
        ----------
        amplitude : float or array_like, optional
            Amplitude along the cylinder axis [m], >= 0.
        wavelength : float or array_like, optional
            Wavelength along the path [m], > 0.
        feed_speed : float or array_like, optional
            Feed speed along the path [m/s], >= 0.
        """
        c = self._c
        t = self._t
        phase_now = c.wav_w * t + c.wav_phi
        if amplitude is not None:
            a = self._bcast(amplitude, 'amplitude')
            if np.any(~np.isfinite(a) | (a < 0)):
                raise ValueError('amplitude must be finite and >= 0')
            c.wav_A = a
        lam = getattr(self, '_wav_lambda', None)
        if lam is None:
            lam = np.array([p.waviness_wavelength for p in self.params])
        feed = getattr(self, '_wav_feed', None)
        if feed is None:
            feed = np.array([p.feed_speed for p in self.params])
        if wavelength is not None:
            lam = self._bcast(wavelength, 'wavelength')
            if np.any(~np.isfinite(lam) | (lam <= 0)):
                raise ValueError('wavelength must be finite and > 0')
        if feed_speed is not None:
            feed = self._bcast(feed_speed, 'feed_speed')
            if np.any(~np.isfinite(feed) | (feed < 0)):
                raise ValueError('feed_speed must be finite and >= 0')
        self._wav_lambda, self._wav_feed = lam, feed
        c.wav_w = 2.0 * math.pi * feed / lam
        c.wav_phi = phase_now - c.wav_w * t
        c.flags()
        self._kernel = None
        self._nb_C = None

    def set_wear(self, rate=None, wear=None):
        """Change the flap wear: the wheel radius shrinks by ``wear(t)`` [m].

        Parameters
        ----------
        rate : float or array_like, optional
            Radius loss rate [m/s], >= 0; None keeps it.
        wear : float or array_like, optional
            Radius lost so far [m], >= 0; None keeps the current value (continuous).
        """
        c = self._c
        t = self._t
        now = c.wear_c + c.wear_rate * t
        if wear is not None:
            now = self._bcast(wear, 'wear')
            if np.any(~np.isfinite(now) | (now < 0)):
                raise ValueError('wear must be finite and >= 0')
        if rate is not None:
            r = self._bcast(rate, 'rate')
            if np.any(~np.isfinite(r) | (r < 0)):
                raise ValueError('rate must be finite and >= 0')
            c.wear_rate = r
        c.wear_c = now - c.wear_rate * t
        c.flags()
        self._kernel = None
        self._nb_C = None

    @property
    def wear(self) -> np.ndarray:
        """Radius lost to wear so far [m], shape (n,)."""
        c = self._c
        return np.broadcast_to(c.wear_c + c.wear_rate * self._t, (self.n,)).copy()

    @property
    def supply_pressure(self) -> np.ndarray:
        """Supply pressure now (mean plus ripple), absolute [Pa], shape (n,)."""
        c = self._c
        return c.Ps0 + c.Psa * np.sin(c.ws * self._t)

    @property
    def curvature_radius(self) -> np.ndarray:
        """Signed workpiece curvature radius now [m], shape (n,)."""
        return self._c.R_jq.copy()

    @property
    def tilt_angle(self) -> np.ndarray:
        """A-axis tilt angle now [rad], shape (n,)."""
        return self._c.tilt.copy()
