r"""Linear active disturbance rejection control (LADRC, Gao's bandwidth parameterisation).

The force loop is treated as the second-order plant

.. math::

    \ddot x = f + b_0 u,

where ``f`` (the "total disturbance": the plant's own dynamics, the model error, friction,
the residual of the dead-band compensation, ...) is unknown and ``b_0`` [N/(s^2 V)] is the
only model knowledge used: the nominal model's ``g_intake`` where the effort opens the supply
port (``u >= 0``) and ``g_exhaust`` elsewhere (as SMC uses them), times ``b0_scale``, or one
fixed ``b0`` for both ports. An extended state observer (ESO) of order 3 estimates
``z_1 ~ x``, ``z_2 ~ x'`` and ``z_3 ~ f`` from the measured force alone:

.. math::

    \dot z_1 = z_2 + \beta_1 (y - z_1), \quad
    \dot z_2 = z_3 + \beta_2 (y - z_1) + b_0 u, \quad
    \dot z_3 = \beta_3 (y - z_1),

with all three observer poles at ``-w_o`` (``beta = 3 w_o, 3 w_o^2, w_o^3``). The control law
cancels the estimated disturbance and closes a PD loop with both poles at ``-w_c``
(``k_p = w_c^2``, ``k_d = 2 w_c``), plus the reference acceleration as feedforward:

.. math::

    u_0 = k_p (x_d - z_1) + k_d (\dot x_d - z_2) + \ddot x_d, \qquad
    u = \frac{u_0 - z_3}{b_0},

with ``b_0 = g_intake`` where ``u_0 - z_3 >= 0`` and ``g_exhaust`` elsewhere (the sign of
``u`` and the gain used agree). Then the valve dead-band compensation and the limits of every
law (:meth:`~.base.Controller._finish`).

Discretisation (``discretisation``, both at the control period ``h`` of each update):

* ``"zoh"`` (default): the current discrete ESO of Miklosovic, Radke and Gao (2006): the
  chain of integrators discretised exactly for a zero-order-held effort (prediction
  ``z^- = Phi z + Gamma b_0 u``, ``Phi`` the exact transition of the triple integrator), then
  corrected with the newest sample, ``z = z^- + L (y_k - z_1^-)``; the gains
  ``L = (1 - beta^3, 3 (1 - beta)^2 (1 + beta) / (2h), (1 - beta)^3 / h^2)`` place the three
  poles of the estimation error at ``beta = exp(-w_o h)``, the exact image of ``-w_o``, for any
  ``w_o h`` (stable for every ``w_o > 0``);
* ``"euler"``: forward Euler of the continuous ESO with the newest sample,
  ``z_k = z_{k-1} + h (A z_{k-1} + B b_0 u_{k-1} + beta (y_k - z_{1,k-1}))``; it needs roughly
  ``w_o h < 1`` (above that the discrete poles leave the unit circle).

Anti-windup: the ESO is fed the effort actually applied (after the effort limits), so when the
valve saturates ``z_3`` keeps estimating the real disturbance instead of winding up.

Command filter (``command_filter`` ``w_f`` [rad/s] > 0; 0: off, the default): the effort passes
a first-order low-pass inside the observer's loop before the dead-band compensation,
``u_k = u_{k-1} + (1 - exp(-w_f h)) (u^*_k - u_{k-1})``, ``u^*`` the law's effort and ``u_{k-1}``
the previous applied (limited) effort, so the filter does not wind up either. The ESO is fed the
filtered effort, which is what the plant receives; the loop's extra lag is left to the tuning.
It cuts the sensor noise that the observer's gains carry to the valve, the usual way to lower
ADRC's chattering without slowing its observer. It starts (and restarts at a take-over) from the
law's first effort.

Start and bumpless take-over: at the first update after :meth:`reset` the ESO starts from the
measurement, ``z_1 = y``, ``z_2 = y'`` (the measured-rate filter's estimate), and ``z_3`` from
the nominal model, ``f_nom(y, y')`` (0 without one). At the first update after
:meth:`~.base.Controller.transfer` with ``transfer_time = 0`` (the default) it starts from the
measurement as well, with ``z_3 = u_0 - b_0 u_prev``: the first command equals the previous
controller's last one, and the observer removes the offset from ``z_3`` at its own bandwidth.
With ``transfer_time > 0``, ``z_3`` starts from the nominal model instead and the offset
``u_prev - u`` is blended out linearly over ``transfer_time``, as in SMC and AFSMC.

Outputs: ``f_hat`` reports ``z_3``, ``g_hat`` the ``b_0`` used, ``sliding_variable`` is NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flap_force_common.config import ConfigMixin, check_nonnegative, check_positive, first_reason

from .base import Controller, NominalModel

__all__ = ['ADRCConfig', 'ADRCController', 'DISCRETISATIONS', 'eso_gains', 'eso_zoh_step']

DISCRETISATIONS = ('zoh', 'euler')


@dataclass(frozen=True)
class ADRCConfig(ConfigMixin):
    """Gains and options of the linear ADRC (force in N, effort ``u`` in V)."""

    # wc, wo, b0_scale: tuned on the simulated plant (reproduce_paper --tune-adrc, rounded;
    # docs/controllers.md)
    wc: float = 534.0  # controller bandwidth w_c: kp = wc^2, kd = 2 wc [rad/s]
    wo: float = 444.0  # observer bandwidth w_o: the three ESO poles at -wo [rad/s]
    b0: float = 0.0  # fixed input gain for both ports [N/(s^2 V)]; 0: nominal g_intake/g_exhaust
    b0_scale: float = 5.48  # factor on b0 (on both nominal gains when b0 = 0) [-]
    discretisation: str = 'zoh'  # ESO at the sample period: "zoh" (exact, current form), "euler"
    transfer_time: float = 0.0  # take-over: 0 puts the offset into z3; > 0 blends it out [s]
    # first-order low-pass on the effort inside the observer's loop (the ESO sees the filtered
    # effort) [rad/s]; 0: off
    command_filter: float = 0.0

    def validate(self) -> str | None:
        r = first_reason(
            check_positive('wc', self.wc),
            check_nonnegative('command_filter', self.command_filter),
            check_positive('wo', self.wo),
            check_nonnegative('b0', self.b0),
            check_positive('b0_scale', self.b0_scale),
            check_nonnegative('transfer_time', self.transfer_time),
        )
        if r is not None:
            return r
        if self.discretisation not in DISCRETISATIONS:
            return (f'discretisation must be one of {", ".join(DISCRETISATIONS)}, '
                    f'got {self.discretisation!r}')
        return None


def eso_zoh_step(z1, z2, z3, u_eff, x, h: float, gains):
    """One update of the current discrete ESO (``"zoh"``) with the newest sample ``x``.

    Predicts the triple integrator exactly over ``h`` [s] with the held effort ``u_eff`` (the
    model's ``f + b u`` part the ESO does not estimate [N/s^2]) and corrects with the output
    error; ``gains`` from :func:`eso_gains`. Works on floats and arrays alike.

    Returns
    -------
    (z1, z2, z3)
        Force [N], its rate [N/s] and the extended state [N/s^2].
    """
    l1, l2, l3 = gains
    hh = 0.5 * h * h
    p1 = z1 + h * z2 + hh * (z3 + u_eff)
    p2 = z2 + h * (z3 + u_eff)
    eo = x - p1
    return p1 + l1 * eo, p2 + l2 * eo, z3 + l3 * eo


def eso_gains(wo: float, h: float, discretisation: str = 'zoh') -> tuple[float, float, float]:
    """Return the correction gains ``(l1, l2, l3)`` of the ESO at sample period ``h`` [s].

    ``"zoh"``: the current-form gains placing the error poles at ``exp(-wo h)``;
    ``"euler"``: ``h`` times the continuous gains ``(3 wo, 3 wo^2, wo^3)``.
    """
    if discretisation == 'zoh':
        beta = math.exp(-wo * h)
        q = 1.0 - beta
        return 1.0 - beta ** 3, 1.5 * q * q * (1.0 + beta) / h, q ** 3 / (h * h)
    return 3.0 * wo * h, 3.0 * wo * wo * h, wo ** 3 * h


class ADRCController(Controller):
    """Linear ADRC with a third-order ESO (see module docstring), scalar or batch mode.

    ``update`` uses the measured force and the reference with its two derivatives; the measured
    rate enters only the ESO's initial ``z_2``.

    Parameters
    ----------
    config : ADRCConfig or mapping
    nominal : NominalModel or mapping, optional
        Source of ``b_0`` (``g_intake``, ``g_exhaust``) when ``config.b0 == 0`` (then
        required) and of the initial ``z_3``.
    deadband : DeadbandConfig or mapping, optional
    batch : int, optional
        Number of plants in batch mode (None: scalar mode).
    """

    name = 'adrc'

    def __init__(self, config=None, nominal=None, deadband=None, batch: int | None = None):
        super().__init__(deadband=deadband, batch=batch)
        self.config = ADRCConfig.from_dict(config)
        c = self.config
        if nominal is not None and not isinstance(nominal, NominalModel):
            nominal = NominalModel.from_dict(nominal)
        self.nominal = nominal
        if c.b0 > 0.0:
            self._b_in = self._b_ex = c.b0 * c.b0_scale
        elif nominal is None:
            raise ValueError('ADRCController needs a NominalModel for b0 (or a fixed b0 > 0)')
        else:
            self._b_in = nominal.g_intake * c.b0_scale
            self._b_ex = nominal.g_exhaust * c.b0_scale
        self._kp = c.wc * c.wc
        self._kd = 2.0 * c.wc
        self._transfer_time = c.transfer_time
        self._h = None
        self._l = (0.0, 0.0, 0.0)
        self._wf = float(c.command_filter)  # the base class's command filter
        self.reset()

    def reset(self) -> None:
        """Forget the ESO state: the next update starts it from the measurement."""
        super().reset()
        self.z1 = self.z2 = self.z3 = None  # ESO state: force [N], rate [N/s], f [N/s^2]
        self._bu = 0.0  # b_0 u of the last applied effort [N/s^2]

    @property
    def gains(self) -> tuple[float, float]:
        """Controller gains ``(kp, kd) = (wc^2, 2 wc)`` [1/s^2, 1/s]."""
        return self._kp, self._kd

    def _f0(self, x, dx):
        """Return the initial ``z_3``: the nominal drift at the measurement (0 without a model)."""
        nm = self.nominal
        if nm is None:
            return 0.0 * x
        return -nm.a1 * x - nm.a2 * dx + nm.d

    def _step(self, ops, x, dx, xd, dxd, ddxd, h):
        e = x - xd
        de = dx - dxd
        kp, kd = self._kp, self._kd
        b_in, b_ex = self._b_in, self._b_ex
        if self.z1 is None or self._pending_transfer is not None:
            # start (or take over) from the measurement
            self.z1 = ops.copy(x)
            self.z2 = ops.copy(dx)
            prev = self._pending_transfer
            if prev is not None and self._transfer_time <= 0.0:
                u0 = kp * (xd - self.z1) + kd * (dxd - self.z2) + ddxd
                self.z3 = u0 - ops.where(prev >= 0.0, b_in, b_ex) * prev
                self._pending_transfer = None
            else:
                self.z3 = self._f0(x, dx)
        else:
            if h != self._h:
                self._h = h
                self._l = eso_gains(self.config.wo, h, self.config.discretisation)
            z1, z2, z3, bu = self.z1, self.z2, self.z3, self._bu
            if self.config.discretisation == 'zoh':
                self.z1, self.z2, self.z3 = eso_zoh_step(z1, z2, z3, bu, x, h, self._l)
            else:
                l1, l2, l3 = self._l
                eo = x - z1
                self.z1 = z1 + h * z2 + l1 * eo
                self.z2 = z2 + h * (z3 + bu) + l2 * eo
                self.z3 = z3 + l3 * eo
        u0 = kp * (xd - self.z1) + kd * (dxd - self.z2) + ddxd
        num = u0 - self.z3
        g = ops.where(num >= 0.0, b_in, b_ex)
        u = num / g
        if self._transfer_time > 0.0:
            u = self._blend(u, h)
        out, u_applied = self._finish(ops, u, e, de, None, self.z3, g)  # with the command filter
        self._bu = ops.where(u_applied >= 0.0, b_in, b_ex) * u_applied
        return out

