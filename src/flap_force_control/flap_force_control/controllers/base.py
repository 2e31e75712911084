r"""Common machinery of the force controllers: configuration mix-in, nominal model, output record.

All four control laws (PID, SMC with ``sgn``, SMC with ``sat``, AFSMC) act on a generic
second-order plant

.. math::

    \ddot x = f(x, \dot x) + g(x, \dot x)\,u, \qquad g > 0,

where ``x`` is the controlled output (the polishing force [N]) and ``u`` [V] is the valve
effort measured from the valve's neutral voltage, before dead-band compensation. The error
convention is the paper's, ``e = x - x_d``. Nothing in this subpackage imports ROS or the
plant model (only the configuration base of ``flap_force_common.config``): the pneumatic
plant's coefficients enter only through :class:`NominalModel`.

Every controller can run on one plant (scalar mode, ``batch=None``; inputs and outputs are
Python floats) or on a batch of independent plants at once (``batch=n``; inputs broadcast to
shape ``(n,)`` and every output field is an array of that shape). Batch mode keeps one
independent controller state per plant and is what the offline harness uses for Monte Carlo
runs. Each law is written once, as ``_step(ops, ...)``: :meth:`Controller.update` runs it on
floats with ``ops = SCALAR`` or on arrays with ``ops = ARRAY`` (see :mod:`.ops`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flap_force_common.config import ConfigMixin, check_finite, check_positive, first_reason

from .deadband import DeadbandCompensator, DeadbandConfig
from .ops import ARRAY, SCALAR

__all__ = [
    'NominalModel',
    'ControllerOutput',
    'Controller',
]


# --------------------------------------------------------------------------- nominal model
@dataclass(frozen=True)
class NominalModel(ConfigMixin):
    r"""Nominal second-order model ``x'' = f_nom(x, x') + g_nom(u) u`` used by SMC and AFSMC.

    .. math::

        f_{nom}(x_1, x_2) = -a_1 x_1 - a_2 x_2 + d, \qquad
        g_{nom}(u) = \begin{cases} g_{intake} & u \ge 0 \\ g_{exhaust} & u < 0 \end{cases}

    For the polishing-force loop ``x_1`` is the force [N] and ``x_2`` its rate [N/s]; the
    coefficients come from the plant's ``state_form`` at a force operating point (any object
    with attributes ``a1, a2, d, g_intake, g_exhaust`` can be converted with
    :meth:`from_state_form`).
    """

    a1: float = 0.0  # stiffness-like coefficient [1/s^2]
    a2: float = 0.0  # damping-like coefficient [1/s]
    d: float = 0.0  # drift [N/s^2] (output units per s^2)
    g_intake: float = 1.0  # input gain for u >= 0 (supply to chamber) [N/(s^2 V)]
    g_exhaust: float = 1.0  # input gain for u < 0 (chamber to exhaust) [N/(s^2 V)]

    def validate(self) -> str | None:
        return first_reason(
            check_finite('a1', self.a1),
            check_finite('a2', self.a2),
            check_finite('d', self.d),
            check_positive('g_intake', self.g_intake),
            check_positive('g_exhaust', self.g_exhaust),
        )

    @classmethod
    def from_state_form(cls, sf: Any) -> "NominalModel":
        """Convert any object with attributes ``a1, a2, d, g_intake, g_exhaust``."""
        return cls(
            a1=float(sf.a1),
            a2=float(sf.a2),
            d=float(sf.d),
            g_intake=float(sf.g_intake),
            g_exhaust=float(sf.g_exhaust),
        )

    def f(self, x1, x2):
        """Nominal drift ``f_nom = -a1 x1 - a2 x2 + d`` [N/s^2] (vectorised)."""
        return -self.a1 * x1 - self.a2 * x2 + self.d

    def g(self, u):
        """Nominal input gain [N/(s^2 V)]: ``g_intake`` where ``u >= 0``, else ``g_exhaust``."""
        return np.where(np.asarray(u) >= 0.0, self.g_intake, self.g_exhaust)


# --------------------------------------------------------------------------- output record
@dataclass(frozen=True)
class ControllerOutput:
    """Result of one control update (floats in scalar mode, arrays of shape (n,) in batch mode).

    Attributes
    ----------
    command : valve voltage after dead-band compensation and limiting to [u_min, u_max] [V]
    command_raw : valve voltage after dead-band compensation, before limiting [V]
    limited : whether the command was clipped
    error : tracking error ``e = x - x_d`` [N]
    error_rate : ``de/dt`` [N/s]
    sliding_variable : ``s = c1 e + de/dt`` [N/s]; NaN for PID
    f_hat : estimate (or nominal value) of f used by the law [N/s^2]; NaN where unused
    g_hat : estimate (or nominal value) of g used by the law [N/(s^2 V)]; NaN where unused
    effort : control effort ``u`` relative to the neutral voltage, before compensation [V]
    """

    command: Any
    command_raw: Any
    limited: Any
    error: Any
    error_rate: Any
    sliding_variable: Any
    f_hat: Any
    g_hat: Any
    effort: Any

    @classmethod
    def _make(
        cls, command, command_raw, limited, error, error_rate, sliding_variable, f_hat, g_hat,
        effort,
    ):
        """Build the record positionally (hot path).

        The same record without the frozen dataclass's nine ``object.__setattr__`` calls
        (about 0.7 us of a scalar update).
        """
        out = object.__new__(cls)
        out.__dict__.update(
            command=command,
            command_raw=command_raw,
            limited=limited,
            error=error,
            error_rate=error_rate,
            sliding_variable=sliding_variable,
            f_hat=f_hat,
            g_hat=g_hat,
            effort=effort,
        )
        return out


# --------------------------------------------------------------------------- controller base
class Controller:
    """Base class of the four control laws (one interface).

    Parameters
    ----------
    deadband : DeadbandConfig or mapping, optional
        Valve dead-band compensation and command limits (defaults: 5 V neutral, 0.2 V band,
        0-10 V).
    batch : int, optional
        Number of independent plants for batch mode; None (default) for scalar mode.

    Notes
    -----
    Call :meth:`update` once per control period. :meth:`transfer` prepares a bumpless take-over
    from another controller's last command. :meth:`reset` returns to the initial state.
    """

    name = 'base'

    def __init__(self, deadband=None, batch: int | None = None):

        if batch is not None and (int(batch) != batch or int(batch) < 1):
            raise ValueError(f'batch must be a positive integer or None, got {batch!r}')
        self.batch = None if batch is None else int(batch)
        self._n = 1 if batch is None else int(batch)
        self.deadband = DeadbandCompensator(DeadbandConfig.from_dict(deadband))
        self._u_lo, self._u_hi = self.deadband.effort_limits()
        self._pending_transfer = None  # effort u_prev to take over (float or (n,) array)
        self._offset = 0.0 if self.batch is None else np.zeros(self._n)
        self._offset_elapsed = math.inf
        self._transfer_time = 0.05
        # command filter (ADRC and AFSMC set its bandwidth from their configurations; 0: off)
        self._wf = 0.0  # [rad/s]
        self._h_f = None  # period the coefficient was computed for [s]
        self._a_f = 1.0  # 1 - exp(-wf h)
        self._uf = None  # the last applied effort [V]; None: start from the law's

    # ----------------------------------------------------------------- helpers
    def _vec(self, v) -> np.ndarray:
        """Broadcast an input to a float array of shape (n,)."""
        if self.batch is None:
            if isinstance(v, float):
                return np.array((v,))
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.size != 1:
                raise ValueError(f'scalar-mode controller got an input of shape {np.shape(v)}')
            return a.copy()
        a = np.asarray(v, dtype=float)
        if a.shape == (self._n,):
            return a
        return np.broadcast_to(a, (self._n,)).astype(float)

    @staticmethod
    def _check_dt(dt) -> float:
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be a finite positive number of seconds, got {dt!r}')
        return dt

    def _finish(self, ops, u, e, de, s, fh, gh) -> tuple[ControllerOutput, Any]:
        """Command filter, dead-band compensation, limiting, packing (both modes).

        Returns (output, applied effort). ``s``, ``fh``, ``gh`` may be None (reported as NaN).
        With a command filter (``self._wf > 0``) the effort first moves from the last applied
        effort by ``1 - exp(-wf h)`` towards the law's ``u``; it starts (after :meth:`reset` and
        :meth:`transfer`) from the law's first effort.
        """
        if self._wf > 0.0 and self._uf is not None:
            u = self._uf + self._a_f * (u - self._uf)
        cfg = self.deadband.config
        raw = self.deadband.apply(ops, u)
        u_applied = ops.clip(u, self._u_lo, self._u_hi)
        if ops.scalar and u_applied == u:  # nothing clipped: the compensated voltage is raw
            cmd = ops.clip(raw, cfg.command_min, cfg.command_max)
        else:
            cmd = ops.clip(self.deadband.apply(ops, u_applied), cfg.command_min, cfg.command_max)
        limited = (u_applied != u) | (cmd != raw)
        if ops.scalar:
            nan = math.nan
            out = ControllerOutput._make(
                cmd,
                raw,
                limited,
                e,
                de,
                nan if s is None else s,
                nan if fh is None else fh,
                nan if gh is None else gh,
                u,
            )
        else:
            nan = np.full(self._n, np.nan)
            out = ControllerOutput._make(
                cmd,
                raw,
                limited,
                e.copy(),
                de.copy(),
                nan if s is None else s.copy(),
                nan if fh is None else fh.copy(),
                nan if gh is None else gh.copy(),
                u.copy(),
            )
        if self._wf > 0.0:
            self._uf = u_applied
        return out, u_applied

    def _blend(self, u_law, dt: float):
        """Apply the decaying bumpless-transfer offset (SMC, AFSMC; both modes).

        At the first update after :meth:`transfer` the effort is the previous controller's
        ``u_prev`` and the offset ``delta = u_prev - u_law`` is stored; afterwards
        ``u = u_law + delta * (1 - t / T_transfer)`` while positive, ``t`` the time since
        take-over, so the offset is blended out linearly over ``T_transfer``.
        """
        if self._pending_transfer is not None:
            prev = self._pending_transfer
            self._offset = prev - u_law
            self._offset_elapsed = 0.0
            self._pending_transfer = None
            return prev
        if self._offset_elapsed < self._transfer_time:
            self._offset_elapsed += dt
            w = 1.0 - self._offset_elapsed / self._transfer_time
            if w > 0.0:
                return u_law + w * self._offset
        return u_law

    # ----------------------------------------------------------------- public API
    def transfer(self, previous_command, transfer_time: float | None = None) -> None:
        """Prepare a bumpless take-over from the last command of another controller.

        Parameters
        ----------
        previous_command : float or array_like
            Valve voltage [V] the previous controller commanded last (after compensation).
        transfer_time : float, optional
            Time over which the take-over offset is blended out [s] (SMC and AFSMC; PID
            initialises its integrator instead). Default: the value from the configuration
            or 0.05 s.
        """
        v = self._vec(previous_command)
        if not np.all(np.isfinite(v)):
            raise ValueError('previous_command must be finite')
        if transfer_time is not None:
            if not (math.isfinite(transfer_time) and transfer_time > 0):
                raise ValueError('transfer_time must be a finite positive number of seconds')
            self._transfer_time = float(transfer_time)
        u_prev = np.clip(self.deadband.inverse(v), self._u_lo, self._u_hi)
        self._pending_transfer = float(u_prev[0]) if self.batch is None else u_prev
        self._uf = None  # the command filter starts afresh from the take-over

    def reset(self) -> None:
        """Return to the initial state (clears any pending transfer)."""
        self._pending_transfer = None
        self._offset = 0.0 if self.batch is None else np.zeros(self._n)
        self._offset_elapsed = math.inf
        self._uf = None

    def update(self, measured, measured_rate, reference, reference_rate, reference_accel, dt):
        """One control period of the law (see the subclass docstring).

        Parameters
        ----------
        measured : float or array_like
            Measured output x [N].
        measured_rate : float or array_like
            Its (filtered) rate x' [N/s].
        reference, reference_rate, reference_accel : float or array_like
            Reference x_d [N] and its derivatives x_d' [N/s], x_d'' [N/s^2].
        dt : float
            Control period [s], > 0.

        Returns
        -------
        ControllerOutput
            Floats in scalar mode, arrays of shape (n,) in batch mode.
        """
        h = self._check_dt(dt)
        if self._wf > 0.0 and h != self._h_f:  # the command filter's coefficient at this period
            self._h_f = h
            self._a_f = 1.0 - math.exp(-self._wf * h)
        if self.batch is None:
            return self._step(
                SCALAR,
                float(measured),
                float(measured_rate),
                float(reference),
                float(reference_rate),
                float(reference_accel),
                h,
            )
        return self._step(
            ARRAY,
            self._vec(measured),
            self._vec(measured_rate),
            self._vec(reference),
            self._vec(reference_rate),
            self._vec(reference_accel),
            h,
        )

    def _step(self, ops, x, dx, xd, dxd, ddxd, h):  # pragma: no cover - overridden
        """Run the law, written once, on floats (``ops=SCALAR``) or (n,) arrays (``ARRAY``)."""
        raise NotImplementedError
