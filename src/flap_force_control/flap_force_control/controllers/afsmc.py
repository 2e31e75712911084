r"""Adaptive fuzzy sliding-mode controller (AFSMC, Eqs 37-38 with corrected adaptive laws).

Plant class ``x'' = f(x, x') + g(x, x') u`` with unknown ``f`` and unknown ``g > 0``.
With ``e = x - x_d``, ``s = c_1 e + \dot e`` and the fuzzy estimates
``\hat f = \theta_f^T \xi(z)``, ``\hat g = \theta_g^T \xi(z)`` (:mod:`.fuzzy`, inputs
``z = (x, \dot x)`` or ``(e, \dot e)``):

.. math::

    R = \ddot x_d - c_1 \dot e - k\,\mathrm{sw}(s) - \tau s, \qquad
    u = \frac{R - \hat f}{\hat g}

    \dot\theta_f = +r_1 s \xi(z), \qquad \dot\theta_g = +r_2 s \xi(z) u.

**Signs.** The paper prints ``-r_1 s xi`` and ``-r_1 s xi u``; those belong to
``e = x_d - x``. For ``e = x - x_d`` the Lyapunov function
``V = s^2/2 + phi_f^T phi_f/(2 r_1) + phi_g^T phi_g/(2 r_2)`` (``phi = theta - theta*``) has

.. math::

    \dot V = s(-\phi_f^T\xi - \phi_g^T\xi u - k\,\mathrm{sw}(s) - \tau s + \omega)
             + \phi_f^T\dot\theta_f / r_1 + \phi_g^T\dot\theta_g / r_2
           = -k s\,\mathrm{sw}(s) - \tau s^2 + s\omega

only with the plus signs above. ``law="printed"`` reproduces the printed signs (and its
``r_1`` in both laws) for demonstration; it diverges or does clearly worse.

Robustness modifications (all optional, documented per field of :class:`AFSMCConfig`):

* projection: after every step ``theta_g <- max(theta_g, g_min)`` elementwise; since
  ``sum xi = 1`` this keeps ``g_hat >= g_min > 0`` (and, for convex bounds containing
  ``theta*``, it never increases ``V``); optional box ``|theta_f - theta_f0| <= theta_f_bound``;
* dead zone: no adaptation while ``|s| <= dead_zone`` (noise would otherwise drive drift);
* adaptation region: no adaptation while ``|s| > adapt_limit``, i.e. during the reaching
  phase of a large step, where the robust part (``k``, ``tau``) acts alone and the huge
  ``s`` would otherwise fling the parameters (Slotine and Li's "adaptive inside, robust
  outside" modification);
* sigma-modification: ``theta' += -sigma (theta - theta_0)``, a leak towards the initial
  (nominal) values; on by default (1 1/s): without it the noise drives ``theta_g`` down
  (the dead zone does not cover the noise's ``|s|``) until the loop oscillates;
* ``freeze_when_limited``: no adaptation while the valve command is clipped (the plant
  does not see ``u`` then);
* effort gate ``adapt_effort_max`` (1 V by default; inf: off): no adaptation while the applied
  effort's magnitude exceeds it. With the valve open that wide a force short of the reference
  is the supply's force ceiling, not a model error; learnt, it lowers ``f_hat`` and ``g_hat``
  and the law then pushes too hard down the next falling flank;
* ``separate_g``: two ``g`` rule bases, one used when the effort opens the supply port
  (``R - f_hat >= 0``) and one for the exhaust port; the pneumatic valve's gains differ
  by up to about 2.4x.

Disturbance observer (``observer_bandwidth`` ``w_o > 0``; 0 = off, the paper's law): an
extended state observer on the measured force estimates the residual of the fuzzy model,
``d = x'' - f_hat - g_hat u``, with the model ``x'' = f_hat + g_hat u + d``:

.. math::

    \dot z_1 = z_2 + \beta_1 (y - z_1), \quad
    \dot z_2 = z_3 + \hat f + \hat g u_a + \beta_2 (y - z_1), \quad
    \dot z_3 = \beta_3 (y - z_1),

discretised as ADRC's ``"zoh"`` current ESO (:func:`.adrc.eso_gains`: the three error poles at
``exp(-w_o h)``), with ``u_a`` the applied (limited) effort of the previous update (anti-
windup) and ``g_hat`` of its port. The law becomes ``u = (R - f_hat - z_3) / g_hat`` (the port
chosen by the sign of ``R - f_hat - z_3``) and the output's ``f_hat`` reports ``f_hat + z_3``.
The estimate acts only inside the adaptation region, ``|s| <= adapt_limit`` (outside it the
robust part acts alone, as the adaptation is off there; the observer runs on unless restarted,
below): a plant pressed against its force ceiling (the supply cannot give more force, the valve
fully open) makes ``z_3`` large and negative, and applied after the peak it would hold the
valve open for as long as ``z_3`` takes to recover (measured: 2.5x the error on such plants).
While ``|s|`` exceeds ``observer_restart * adapt_limit`` (factor 1 by default: outside the
region; >= 1; inf: never) the observer also restarts from the measurement (``z_1 = y``, ``z_2 =
y'``, ``z_3 = 0``) at every update, so it enters the region without what it made of a step's
rise (measured on the 60 N step: 0.523 instead of 0.531 N mean |e|; docs/controllers.md); the
nominal sine does not leave the region. The adaptive laws are unchanged (driven by ``s``).
Start: ``z_1 = y``, ``z_2 = y'``, ``z_3 = 0`` (the fuzzy model is the nominal one). Take-over:
as ADRC's, the observer restarts from the measurement with ``z_3 = R - f_hat - g_hat u_prev``,
so inside the adaptation region the law's first effort is the previous law's last one and the
observer removes the offset at its own bandwidth; outside it (``d`` not acting) the offset is
blended out over ``transfer_time`` as without the observer.

Composite adaptation (``composite_gain`` ``k_c > 0`` [s]; 0 = off; it acts only while the
observer is on, so ``observer_bandwidth = 0`` alone gives the paper's law): the
adaptive laws are driven by ``s + k_c z_3`` instead of ``s`` (``z_3`` is the observer's
estimate of the fuzzy model's prediction error), so the rule base also learns what the
observer sees and the observer is left with less; the gate (dead zone, adaptation region,
``freeze_when_limited``) is the same, and the composite term is left out while the applied
effort exceeds ``composite_effort_max`` [V] (inf: never): near the force ceiling the valve is
open wide and the force does not follow ``u``, so ``z_3`` holds that, not a model error.

Initial parameters: ``theta_f0[l] = f_nom(z_l)`` at the rule centres ``z_l`` (for error inputs
at ``x = operating_point + e_l``), ``theta_g0 = g_intake`` / ``g_exhaust`` (their mean for a
single ``g``). Discrete time: forward Euler of the adaptive laws at the control period.

Command filter (``command_filter`` ``w_f`` [rad/s] > 0, 1000 by default; 0: off): the effort passes
a first-order low-pass before the dead-band compensation,
``u_k = u_{k-1} + (1 - exp(-w_f h)) (u^*_k - u_{k-1})``, ``u^*`` the law's effort and ``u_{k-1}``
the previous applied (limited) effort; the observer and the adaptive laws see the filtered,
applied effort, which is what the plant receives. It starts (and restarts at a take-over) from
the law's first effort. It lowers the valve's movement under sensor noise (docs/controllers.md,
"A command filter for AFSMC"); the loop's extra lag costs delay margin.

Loop-delay schedule (``delay_reference`` ``D_ref`` [s], 4 ms by default; inf: off): given the
loop's sample-to-actuation delay ``D`` (:meth:`AFSMCController.set_loop_delay`; the controller
node measures it, the offline harness knows it), ``lambda = min(1, D_ref / D)`` scales the
observer bandwidth by ``lambda`` and ``r_1``, ``r_2`` by ``lambda^2``. The adaptation and the
observer set the loop's delay margin (docs/controllers.md, "The loop-delay schedule"): without
the schedule the default rings on a Modbus chain with 2 ms of module latency.

Bumpless take-over: a decaying offset (see :meth:`Controller._blend`); with the disturbance
observer, through ``z_3`` (above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flap_force_common.config import check_finite, check_nonnegative, check_positive, first_reason

from .adrc import eso_gains, eso_zoh_step
from .base import NominalModel
from .fuzzy import FuzzySystem
from .smc import SlidingModeConfig, SlidingModeController, reaching_law

__all__ = ['AFSMCConfig', 'AFSMCController', 'BACKENDS', 'prepare_scalar_kernels']

#: Scalar-mode implementations of the fuzzy parts: "auto" (numba when importable, else
#: numpy), "numba" (ImportError without it), "numpy" (the batch mode's functions on one plant).
BACKENDS = ('auto', 'numba', 'numpy')
_KERNELS: list = []


def _numba_kernels(required: bool):
    """Return the compiled scalar kernels (:mod:`._afsmc_numba`; loaded, warmed up once) or None."""
    if not _KERNELS:
        try:
            from . import _afsmc_numba
        except ImportError:
            _KERNELS.append(None)
        else:
            _afsmc_numba.warm_up()
            _KERNELS.append(_afsmc_numba)
    if _KERNELS[0] is None and required:
        raise ImportError("AFSMCController(backend='numba') needs the numba package")
    return _KERNELS[0]


def prepare_scalar_kernels() -> str:
    """Import numba and compile (or load from its cache) the scalar kernels now.

    Otherwise that happens when the first scalar-mode AFSMC is built (about 1 s; call this at
    a node's start-up). Returns the backend ``"auto"`` will use: ``"numba"`` or ``"numpy"``.
    """
    return 'numpy' if _numba_kernels(False) is None else 'numba'


@dataclass(frozen=True)
class AFSMCConfig(SlidingModeConfig):
    """Gains, rule base and robustness options of the AFSMC (defaults: pneumatic force loop).

    The sliding surface and reaching-law fields ``c1, k, tau, switching, phi, sat_scale,
    force_scale`` are those of :class:`~.smc.SlidingModeConfig` (here ``k = 6.0e3``,
    ``switching = "sat"``). The default (2026-12-22, sixth session) runs the effort through a
    1000 rad/s low-pass and the disturbance observer at 50 rad/s, with the gated composite
    adaptation (3.0e-3 s, 0.72 V); before it, the observer at 25 rad/s with ``k = 2.0e3`` and no
    filter; ``observer_bandwidth = 0``, ``command_filter = 0`` with ``k = 3.9e3`` is the paper's
    law as tuned here (docs/controllers.md, "A command filter for AFSMC: the default of
    2026-12-22, sixth session", "The default of 2026-12-22" and "The composite gain of
    2026-12-22").
    """

    k: float = 6.0e3  # switching gain k [N/s^2] (3.9e3 for the paper's law: docs/controllers.md)
    switching: str = 'sat'  # "sat" or "sgn"
    r1: float = 1.8e4  # adaptation gain of theta_f [1/s^2]
    r2: float = 4.3e4  # adaptation gain of theta_g [1/(s^2 V^2)]
    g_min: float = 1.0e4  # projection floor of every theta_g element [N/(s^2 V)]
    dead_zone: float = 7.7  # no adaptation while |s| <= dead_zone [N/s]
    adapt_limit: float = 300.0  # no adaptation while |s| > adapt_limit (reaching phase) [N/s]
    sigma: float = 1.0  # sigma-modification leak towards theta_0 [1/s]; 0: none (the paper's
    # law). Without it theta_g drifts down under sensor noise on a held or slowly varying force
    # until the loop oscillates (about a minute at 1 kHz, 20 s at 400 Hz); 0.3 held that but not
    # the irregular timing of the whole suite on 2 cores (docs/controllers.md)
    theta_f_bound: float = math.inf  # box |theta_f - theta_f0| <= bound [N/s^2]
    inputs: str = 'state'  # fuzzy inputs: "state" (x, x') or "error" (e, e')
    centres_1: tuple = (0.0, 35.0, 70.0, 105.0, 140.0)  # centres of input 1 (x or e) [N]
    widths_1: tuple = (17.5,)  # Gaussian sigma of input 1, one or one per centre [N]
    centres_2: tuple = (
        -6000.0,
        -3000.0,
        0.0,
        3000.0,
        6000.0,
    )  # centres of input 2 (x' or e') [N/s]
    widths_2: tuple = (1500.0,)  # Gaussian sigma of input 2 [N/s]
    operating_point: float = 60.0  # x at which f_nom is evaluated for error inputs [N]
    separate_g: bool = True  # separate g rule bases for intake (u >= 0) and exhaust (u < 0)
    freeze_when_limited: bool = True  # stop adapting while the command is clipped
    law: str = 'corrected'  # "corrected" (+r1, +r2) or "printed" (the paper's signs; demo only)
    transfer_time: float = 0.05  # bumpless-transfer blend-out time [s]
    # disturbance observer: an ESO on the measured force estimating d = x'' - f_hat - g_hat u,
    # added to the equivalent control; its three poles at -observer_bandwidth; 0: off
    observer_bandwidth: float = 50.0  # [rad/s]; 0: off, the paper's law (docs/controllers.md)
    # while |s| exceeds observer_restart * adapt_limit (in the reaching phase, where the estimate
    # is not used anyway; >= 1) the observer restarts from the measurement at every update
    # (z1 = y, z2 = y', z3 = 0), so it enters the region without a step's rise in its estimate;
    # inf: it runs on through the reaching phase [-]
    observer_restart: float = 1.0
    # composite adaptation: the adaptive laws driven by s + composite_gain * z3 (the observer's
    # estimate of the model's prediction error) instead of s; acts only with the observer; 0: off
    composite_gain: float = 3.0e-3  # [s]
    # no composite term while the applied effort exceeds this (near the force ceiling the valve
    # is open wide and the force does not follow u: z3 holds that, not a model error) [V]
    composite_effort_max: float = 0.72  # [V]
    # no adaptation while the applied effort's magnitude exceeds this: the valve open wide, where
    # a force short of the reference says more about the supply (the force ceiling) than about
    # the rule base, which would otherwise learn the ceiling and carry it down the next flank
    # (docs/controllers.md, "The adaptation's effort gate") [V]; inf: never
    adapt_effort_max: float = 1.0
    # first-order low-pass on the effort before the dead-band compensation (the observer and the
    # adaptation see the filtered effort) [rad/s]; 0: off (docs/controllers.md: it cuts the
    # valve's movement under noise, which leaves room for the faster observer and larger k)
    command_filter: float = 1000.0
    # loop-delay schedule: with the loop's sample-to-actuation delay D above this (set by
    # set_loop_delay: the node measures it, the harness knows it), the observer bandwidth is
    # scaled by D_ref / D and r1, r2 by (D_ref / D)^2 (docs/controllers.md, "The loop-delay
    # schedule") [s]; inf: off (the gains as configured whatever the delay)
    delay_reference: float = 4.0e-3

    def validate(self) -> str | None:
        r = first_reason(
            super().validate(),
            check_nonnegative('command_filter', self.command_filter),
            check_nonnegative('observer_bandwidth', self.observer_bandwidth),
            check_nonnegative('composite_gain', self.composite_gain),
            check_nonnegative('r1', self.r1),
            check_nonnegative('r2', self.r2),
            check_positive('g_min', self.g_min),
            check_nonnegative('dead_zone', self.dead_zone),
            check_positive('adapt_limit', self.adapt_limit)
            if not self.adapt_limit == math.inf
            else None,
            check_nonnegative('sigma', self.sigma),
            check_finite('operating_point', self.operating_point),
            check_positive('transfer_time', self.transfer_time),
        )
        if r is not None:
            return r
        if not (isinstance(self.theta_f_bound, (int, float)) and self.theta_f_bound > 0):
            return f'theta_f_bound must be > 0 (may be inf), got {self.theta_f_bound!r}'
        if not (isinstance(self.observer_restart, (int, float))
                and not isinstance(self.observer_restart, bool)
                and self.observer_restart >= 1.0):
            return ('observer_restart must be >= 1 (a factor on adapt_limit: the observer '
                    'restarts only where its estimate is not used; may be inf), got '
                    f'{self.observer_restart!r}')
        if not (isinstance(self.delay_reference, (int, float))
                and not isinstance(self.delay_reference, bool) and self.delay_reference > 0):
            return ('delay_reference must be > 0 [s] (may be inf: off), got '
                    f'{self.delay_reference!r}')
        for name in ('adapt_effort_max', 'composite_effort_max'):   # effort limits [V]
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
                return f'{name} must be > 0 (may be inf), got {v!r}'
        if self.inputs not in ('state', 'error'):
            return f"inputs must be 'state' or 'error', got {self.inputs!r}"
        if self.law not in ('corrected', 'printed'):
            return f"law must be 'corrected' or 'printed', got {self.law!r}"
        for flag in ('separate_g', 'freeze_when_limited'):
            if not isinstance(getattr(self, flag), bool):
                return f'{flag} must be true or false, got {getattr(self, flag)!r}'
        for cn, wn in (('centres_1', 'widths_1'), ('centres_2', 'widths_2')):
            c, w = getattr(self, cn), getattr(self, wn)
            try:
                ca = np.asarray(c, dtype=float)
                wa = np.asarray(w, dtype=float)
            except (TypeError, ValueError):
                return f'{cn} and {wn} must be lists of numbers'
            if ca.ndim != 1 or ca.size < 1 or not np.all(np.isfinite(ca)):
                return f'{cn} must be a non-empty list of finite numbers'
            if ca.size > 1 and not np.all(np.diff(ca) > 0):
                return f'{cn} must be strictly increasing'
            if wa.ndim != 1 or wa.size not in (1, ca.size):
                return f'{wn} must hold one width or one per centre of {cn}'
            if not np.all(np.isfinite(wa)) or not np.all(wa > 0):
                return f'{wn} must be finite and > 0'
        return None

    def fuzzy_system(self) -> FuzzySystem:
        """Return the grid rule base described by the centres and widths."""
        w1 = self.widths_1 if len(self.widths_1) > 1 else self.widths_1[0]
        w2 = self.widths_2 if len(self.widths_2) > 1 else self.widths_2[0]
        return FuzzySystem([self.centres_1, self.centres_2], [w1, w2])


class AFSMCController(SlidingModeController):
    """Adaptive fuzzy sliding-mode controller (see module docstring).

    ``update`` is one step of the control law (Eq 37) followed by one Euler step of the
    adaptive laws; its output reports the fuzzy estimates ``f_hat`` and ``g_hat`` used.

    Parameters
    ----------
    config : AFSMCConfig or mapping
    nominal : NominalModel or mapping, optional
        Initial guess of ``f`` and ``g``; default: ``f = 0``, ``g = 1`` (nothing known).
    deadband : DeadbandConfig or mapping, optional
    batch : int, optional
        Number of plants in batch mode (None: scalar mode).

    Attributes
    ----------
    theta_f : ndarray, shape (n, m)
        Consequents of ``f_hat`` [N/s^2] (row per plant).
    theta_g_intake, theta_g_exhaust : ndarray, shape (n, m)
        Consequents of ``g_hat`` [N/(s^2 V)]; the same array when ``separate_g`` is false.
    """

    name = 'afsmc'

    def __init__(
        self,
        config=None,
        nominal=None,
        deadband=None,
        batch: int | None = None,
        backend: str = 'auto',
    ):
        super().__init__(deadband=deadband, batch=batch)
        self.config = c = AFSMCConfig.from_dict(config)
        if backend not in BACKENDS:
            raise ValueError(f'backend must be one of {", ".join(BACKENDS)}, got {backend!r}')
        self._kernels = (
            _numba_kernels(backend == 'numba') if batch is None and backend != 'numpy' else None
        )
        self.backend = 'numpy' if self._kernels is None else 'numba'
        if nominal is None:
            nominal = NominalModel()
        self.nominal = (
            nominal if isinstance(nominal, NominalModel) else NominalModel.from_dict(nominal)
        )
        self.fuzzy = c.fuzzy_system()
        self.n_rules = self.fuzzy.n_rules
        self._transfer_time = c.transfer_time
        self._layer = c.layer
        centres = self.fuzzy.rule_centres()
        x1 = centres[:, 0] + (c.operating_point if c.inputs == 'error' else 0.0)
        self.theta_f0 = self.nominal.f(x1, centres[:, 1])
        if c.separate_g:
            self.theta_g0_intake = np.full(self.n_rules, max(self.nominal.g_intake, c.g_min))
            self.theta_g0_exhaust = np.full(self.n_rules, max(self.nominal.g_exhaust, c.g_min))
        else:
            g0 = max(0.5 * (self.nominal.g_intake + self.nominal.g_exhaust), c.g_min)
            self.theta_g0_intake = self.theta_g0_exhaust = np.full(self.n_rules, g0)
        sign = 1.0 if c.law == 'corrected' else -1.0
        self._rf0 = self._rf = sign * c.r1
        self._rg0 = self._rg = sign * (c.r2 if c.law == 'corrected' else c.r1)
        self._theta0 = np.stack(
            [self.theta_f0, self.theta_g0_intake, self.theta_g0_exhaust]
        )  # (3, m)
        if self._kernels is not None:
            self._tables = self._kernels.pack_tables(self.fuzzy)
        self._wo0 = self._wo = float(c.observer_bandwidth)
        self.loop_delay = None   # [s], as last set by set_loop_delay (None: never)
        self.delay_scale = 1.0   # [-], the schedule's factor on the observer bandwidth
        self._kc = float(c.composite_gain)
        self._wf = float(c.command_filter)  # the base class's command filter (in _finish)
        self._h_obs = None
        self._l_obs = (0.0, 0.0, 0.0)
        self._xi = np.empty((self._n, self.n_rules))
        self._xi_s = self._xi[0]  # (m,) view for the kernels
        self._work: dict = {}
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Restore the initial (nominal) parameters."""
        super().reset()
        self.z1 = self.z2 = self.z3 = None  # observer: force [N], rate [N/s], d [N/s^2]
        self._acc = 0.0  # f_hat + g_hat u_applied of the last update [N/s^2]
        self._theta = np.repeat(self._theta0[:, None, :], self._n, axis=1)  # (3, n, m)
        if self.batch is None:
            self._theta_s = self._theta.reshape(3, self.n_rules)  # (3, m) view for the kernels

    def set_loop_delay(self, delay: float) -> float:
        r"""Schedule the observer and the adaptation on the loop's delay; return the scale.

        With ``D`` the sample-to-actuation delay of the loop [s] (what passes between the
        instant a force sample is taken and the instant the command computed from it has acted:
        the computation, the transport and, for a sampled hold, about one sample interval) and
        ``D_ref = delay_reference``:

        .. math::

            \lambda = \min(1, D_{ref} / D), \qquad
            w_o \leftarrow \lambda\, w_o, \qquad r_{1,2} \leftarrow \lambda^2 r_{1,2}.

        A loop with more delay tolerates less bandwidth; the observer's bandwidth scales as
        ``1/D`` and the adaptation gains, whose units are those of a bandwidth squared, as
        ``1/D^2``. Without delay (``D <= D_ref``) the configured gains act unchanged. The state
        (observer, learned parameters) is kept; the scaled gains act from the next update.

        Parameters
        ----------
        delay : float
            Loop delay [s], finite and > 0.

        Returns
        -------
        float
            The scale ``lambda`` in (0, 1] now in use.

        Raises
        ------
        ValueError
            For a delay that is not a finite number > 0.
        """
        delay = float(delay)
        if not (math.isfinite(delay) and delay > 0.0):
            raise ValueError(f'loop delay must be a finite number > 0 [s], got {delay!r}')
        lam = min(1.0, self.config.delay_reference / delay)
        self.loop_delay = delay
        if lam != self.delay_scale:
            self.delay_scale = lam
            self._wo = self._wo0 * lam
            self._rf = self._rf0 * lam * lam
            self._rg = self._rg0 * lam * lam
            self._h_obs = None   # the observer's gains are recomputed at the next update
        return lam

    @property
    def theta_f(self) -> np.ndarray:
        """Consequents of ``f_hat`` [N/s^2], shape (n, m) (a view: edits change the controller)."""
        return self._theta[0]

    @property
    def theta_g_intake(self) -> np.ndarray:
        """Consequents of ``g_hat`` for intake (u >= 0) [N/(s^2 V)], shape (n, m) (view)."""
        return self._theta[1]

    @property
    def theta_g_exhaust(self) -> np.ndarray:
        """Consequents of ``g_hat`` for exhaust (u < 0) [N/(s^2 V)], shape (n, m) (view).

        Equal to :attr:`theta_g_intake` when ``separate_g`` is false (both adapt alike).
        """
        return self._theta[2]

    def set_parameters(self, theta_f=None, theta_g_intake=None, theta_g_exhaust=None) -> None:
        """Overwrite the adaptive parameters (broadcast to (n, m)); for tests and warm starts."""
        for row, val in ((0, theta_f), (1, theta_g_intake), (2, theta_g_exhaust)):
            if val is not None:
                self._theta[row] = np.broadcast_to(
                    np.asarray(val, dtype=float), (self._n, self.n_rules)
                )
        if theta_g_intake is not None and theta_g_exhaust is None and not self.config.separate_g:
            self._theta[2] = self._theta[1]
        np.maximum(self._theta[1:], self.config.g_min, out=self._theta[1:])

    def estimates(self, z1, z2):
        """``(f_hat, g_hat_intake, g_hat_exhaust)`` at fuzzy inputs ``z = (z1, z2)``, batched."""
        xi = self.fuzzy.basis(
            np.stack([np.broadcast_to(z1, (self._n,)), np.broadcast_to(z2, (self._n,))], -1)
        )
        est = np.einsum('kim,im->ki', self._theta, xi)
        return est[0], est[1], est[2]

    @property
    def disturbance(self):
        """Observer's estimate ``z_3`` of ``d = x'' - f_hat - g_hat u`` [N/s^2].

        None while the observer is off or before the first update.
        """
        return self.z3

    def _step(self, ops, x, dx, xd, dxd, ddxd, h):
        if self._wo <= 0.0:
            return super()._step(ops, x, dx, xd, dxd, ddxd, h)
        c = self.config
        e = x - xd
        de = dx - dxd
        s = c.c1 * e + de
        f, g_in, g_ex = self._model(ops, x, dx, e, de)
        r = reaching_law(ops, c, s, de, ddxd, self._layer)
        if self.z1 is None or self._pending_transfer is not None:
            # start (or take over) from the measurement, as ADRC's ESO
            self.z1 = ops.copy(x)
            self.z2 = ops.copy(dx)
            prev = self._pending_transfer
            if prev is not None:  # the law's effort equals prev where d acts (below)
                self.z3 = r - f - ops.where(prev >= 0.0, g_in, g_ex) * prev
            else:
                self.z3 = 0.0 * x
        else:
            if h != self._h_obs:
                self._h_obs = h
                self._l_obs = eso_gains(self._wo, h, 'zoh')
            self.z1, self.z2, self.z3 = eso_zoh_step(self.z1, self.z2, self.z3, self._acc, x,
                                                     h, self._l_obs)
        # the estimate acts inside the adaptation region only (the robust part alone outside)
        d = ops.where(ops.abs(s) <= c.adapt_limit, self.z3, 0.0 * self.z3)
        num = r - f - d
        g = ops.where(num >= 0.0, g_in, g_ex)
        u = self._blend(num / g, h)  # at a take-over outside the region: the usual blend
        out, u_applied = self._finish(ops, u, e, de, s, f + d, g)
        self._acc = f + ops.where(u_applied >= 0.0, g_in, g_ex) * u_applied
        self._after(ops, s, u, u_applied, h)
        if c.observer_restart < math.inf:  # in the reaching phase: start afresh from here
            far = ops.abs(s) > c.observer_restart * c.adapt_limit
            self.z1 = ops.where(far, x, self.z1)
            self.z2 = ops.where(far, dx, self.z2)
            self.z3 = ops.where(far, 0.0 * x, self.z3)  # x is finite where s is
        return out

    def _model(self, ops, x, dx, e, de):
        if self.config.inputs == 'error':
            x, dx = e, de
        if ops.scalar and self._kernels is not None:
            return self._kernels.estimate(x, dx, self._theta_s, self._tables, self._xi_s)
        return self._estimate(ops, x, dx)

    def _after(self, ops, s, u, u_applied, h):
        # adaptation (forward Euler) outside the dead zone and the reaching phase, frozen
        # while the command is clipped; the comparisons are False for NaN
        c = self.config
        a = ops.abs(s)
        gate = (a > c.dead_zone) & (a <= c.adapt_limit)
        if c.freeze_when_limited:
            gate = gate & (u >= self._u_lo) & (u <= self._u_hi)
        if c.adapt_effort_max < math.inf:
            gate = gate & (ops.abs(u_applied) <= c.adapt_effort_max)
        if self._kc > 0.0 and self._wo > 0.0:  # composite: the observer's error drives it too
            kc = ops.where(u_applied <= c.composite_effort_max, self._kc, 0.0)
            s = s + kc * self.z3
        self._adapt(ops, gate, s * h, u_applied, h)

    # ----------------------------------------------------------------- fuzzy parts of the law
    def _estimate(self, ops, z1, z2):
        """Fill the basis ``xi(z1, z2)`` and return ``(f_hat, g_hat_intake, g_hat_exhaust)``."""
        if ops.scalar:  # without the compiled kernels: the numpy functions on one plant
            est = self._estimate_arrays(np.array((z1,)), np.array((z2,)))
            return float(est[0, 0]), float(est[1, 0]), float(est[2, 0])
        est = self._estimate_arrays(z1, z2)
        return est[0], est[1], est[2]

    def _estimate_arrays(self, z1, z2):
        xi = self.fuzzy.basis2_into(z1, z2, self._xi, self._work)
        return np.einsum('kim,im->ki', self._theta, xi)

    def _adapt(self, ops, gate, sh, u_app, h):
        """Euler step of the adaptive laws where ``gate`` (``sh = s h``), leak, projection, box."""
        c = self.config
        if ops.scalar:
            if self._kernels is not None:
                side = (1 if u_app >= 0.0 else 2) if c.separate_g else 0
                self._kernels.adapt(
                    self._theta_s,
                    self._theta0,
                    self._xi_s,
                    gate,
                    self._rf * sh,
                    self._rg * sh * u_app,
                    side,
                    c.sigma * h,
                    c.g_min,
                    c.theta_f_bound,
                )
                return
            gate, sh, u_app = np.array((gate,)), np.array((sh,)), np.array((u_app,))
        th = self._theta
        xi = self._xi
        if gate.any():
            sh = np.where(gate, sh, 0.0)
            cg = self._rg * sh * u_app
            coef = np.empty((3, self._n))
            coef[0] = self._rf * sh
            if c.separate_g:
                intake = u_app >= 0.0
                coef[1] = np.where(intake, cg, 0.0)
                coef[2] = np.where(intake, 0.0, cg)
            else:
                coef[1] = cg
                coef[2] = cg
            upd = coef[:, :, None] * xi[None, :, :]
            if not gate.all():  # 0 * NaN would poison the parameters of a faulty channel
                upd[:, ~gate, :] = 0.0
            th += upd
        if c.sigma > 0.0:
            th -= (c.sigma * h) * (th - self._theta0[:, None, :])
        np.maximum(th[1:], c.g_min, out=th[1:])
        if math.isfinite(c.theta_f_bound):
            np.clip(
                th[0],
                self._theta0[0] - c.theta_f_bound,
                self._theta0[0] + c.theta_f_bound,
                out=th[0],
            )
