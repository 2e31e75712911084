"""Offline closed loop: pneumatic plant(s) + force controller at the control rate (ROS-free).

One control period ``h`` (default 1 ms, the paper's 1 kHz) does, for every plant of a batch:

1. read the force sensor sample ``y_k`` (anti-alias filtered, noisy; held between samples);
2. estimate its rate ``y'_k`` with the measured-rate filter (:mod:`.controllers.filters`);
3. evaluate the reference ``r(t_k), r'(t_k), r''(t_k)``;
4. ``controller.update(y_k, y'_k, r, r', r'', h)`` -> valve voltage ``U_k``;
5. ``plant.step(U_k, h)``: the plant integrates with RK4 sub-steps (50 us) holding ``U_k``
   (zero-order hold).

``delay`` (default 0: the above, unchanged) models the live loop's sample-to-command latency:
``U_k``, computed from the sample taken at ``t_k``, reaches the valve at ``t_k + delay`` and is
held from then on (zero-order hold), so within a period the plant holds the command that arrived
last (before the first command arrives: ``U_0``).

A batch of ``n`` plants runs as one :class:`~flap_force_sim.plant.PneumaticPlant` with a
batch-mode controller (one independent controller state per plant); ``n = 1`` uses the
scalar fast paths of both. Measured on this project's machine the batch is several times
cheaper per plant than looping single plants (see docs/controllers.md).

The experiments are those of the paper's Section 6: a 60 N step and a 60 N, pi rad/s sine.
A contact force cannot be negative, so the sine runs about a preload (70 N by default):
``r = 70 + 60 sin(pi t)`` N.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from flap_force_common.config import (
    ConfigMixin,
    check_finite,
    check_nonnegative,
    check_positive,
    first_reason,
)
from flap_force_sim.params import PlantParams
from flap_force_sim.plant import PneumaticPlant
from flap_force_sim.state_form import state_form

from .controllers import (
    CONTROLLER_NAMES,
    Controller,
    DeadbandConfig,
    NominalModel,
    RateFilterConfig,
    make_controller,
    make_rate_filter,
)
from .metrics import process_error, tracking_metrics

__all__ = [
    'Experiment',
    'STEP',
    'SINE',
    'EXPERIMENTS',
    'RunResult',
    'reference',
    'nominal_model',
    'simulate',
    'run_controller',
    'PathRunResult',
    'simulate_path',
]


@dataclass(frozen=True)
class Experiment(ConfigMixin):
    """A reference trajectory and run length.

    ``kind = "step"``: ``r = offset + amplitude`` for ``t >= 0`` (derivatives 0);
    ``kind = "sine"``: ``r = offset + amplitude sin(omega t)``.
    """

    name: str = 'step'  # label used in tables and JSON
    kind: str = 'step'  # "step" or "sine"
    amplitude: float = 60.0  # step height or sine amplitude [N]
    offset: float = 0.0  # force before the step / sine preload [N]
    omega: float = math.pi  # sine angular frequency [rad/s]
    duration: float = 3.0  # run length [s]
    settle_time: float = 0.5  # window excluded from mean_abs_error_settled [s]
    start_force: float = 0.0  # initial contact force [N]; 0: wheel touching, chamber exhausted

    def validate(self) -> str | None:
        if self.kind not in ('step', 'sine'):
            return f"kind must be 'step' or 'sine', got {self.kind!r}"
        return first_reason(
            check_finite('amplitude', self.amplitude),
            check_nonnegative('offset', self.offset),
            check_positive('omega', self.omega),
            check_positive('duration', self.duration),
            check_nonnegative('settle_time', self.settle_time),
            check_nonnegative('start_force', self.start_force),
        )


#: The paper's step experiment: 0 -> 60 N from a touching, exhausted start, 3 s.
STEP = Experiment(
    name='step',
    kind='step',
    amplitude=60.0,
    offset=0.0,
    duration=3.0,
    settle_time=0.5,
    start_force=0.0,
)
#: The paper's sine, about a 70 N preload: 70 + 60 sin(pi t) N, two periods, started at 70 N.
SINE = Experiment(
    name='sine',
    kind='sine',
    amplitude=60.0,
    offset=70.0,
    omega=math.pi,
    duration=4.0,
    settle_time=0.5,
    start_force=70.0,
)
EXPERIMENTS = {'step': STEP, 'sine': SINE}


def reference(exp: Experiment, t):
    """Return the reference ``(r, r', r'')`` [N, N/s, N/s^2] of an experiment at times ``t``.

    Times ``t`` in [s]; vectorised.
    """
    t = np.asarray(t, dtype=float)
    if exp.kind == 'step':
        r = np.where(t >= 0.0, exp.offset + exp.amplitude, exp.offset)
        z = np.zeros_like(t)
        return r, z, z
    w = exp.omega
    a = exp.amplitude
    return exp.offset + a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t)


def nominal_model(params: PlantParams | None = None, force: float = 60.0) -> NominalModel:
    """Nominal model of the controllers: the plant's state form (Eq 17) at ``force`` [N]."""
    return NominalModel.from_state_form(state_form(params or PlantParams(), force))


@dataclass
class RunResult:
    """Recorded closed-loop run; arrays of shape (steps, n) except ``t`` (steps,)."""

    controller: str
    experiment: Experiment
    t: np.ndarray  # control instants [s]
    reference: np.ndarray  # r [N]
    measured: np.ndarray  # sensor sample the controller saw [N]
    true_force: np.ndarray  # noise-free contact force [N]
    command: np.ndarray  # valve voltage [V]
    limited: np.ndarray  # command clipped [bool]
    sliding_variable: np.ndarray  # s [N/s] (NaN for PID)
    f_hat: np.ndarray  # [N/s^2]
    g_hat: np.ndarray  # [N/(s^2 V)]
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of plants in the run."""
        return self.measured.shape[1]

    def metrics(self, i: int = 0, hf_cutoff_hz: float = 10.0):
        """:func:`~flap_force_control.metrics.tracking_metrics` of plant ``i`` (sensor force)."""
        return tracking_metrics(
            self.t,
            self.reference[:, i],
            self.measured[:, i],
            self.command[:, i],
            self.limited[:, i],
            settle_time=self.experiment.settle_time,
            hf_cutoff_hz=hf_cutoff_hz,
        )

    def mean_abs_error(self) -> np.ndarray:
        """Mean ``|y - r|`` over the run for every plant [N], shape (n,) (vectorised)."""
        return np.mean(np.abs(self.measured - self.reference), axis=0)


def simulate(
    controller: Controller,
    plant: PneumaticPlant,
    experiment: Experiment,
    *,
    dt: float = 1e-3,
    rate_filter: RateFilterConfig | Mapping | None = None,
    progress: Callable[[float], None] | None = None,
    delay: float = 0.0,
) -> RunResult:
    """Run one closed loop (module docstring) and record it.

    Parameters
    ----------
    controller : Controller
        Scalar mode for ``plant.n == 1``, otherwise batch mode with ``batch == plant.n``.
    plant : PneumaticPlant
        Reset here to the experiment's start (``start_force``, or touching at 0 N).
    experiment : Experiment
    dt : float
        Control period [s].
    rate_filter : RateFilterConfig or mapping, optional
        Measured-rate filter (default :class:`RateFilterConfig`).
    progress : callable, optional
        Called with the fraction done (0-1) about 20 times per run.
    delay : float
        Sample-to-command delay [s], >= 0: the command computed from the sample at ``t_k`` is
        applied at ``t_k + delay`` (zero-order hold; ``U_0`` until then). 0: at once, as before.
        ``command`` records the commands as computed. A controller with a loop-delay schedule
        (AFSMC's ``set_loop_delay``) is given ``delay + dt``, what the controller node measures
        on a regular loop.

    Returns
    -------
    RunResult
    """
    delay = float(delay)
    if not (delay >= 0.0 and math.isfinite(delay)):
        raise ValueError(f'delay must be a finite number of seconds >= 0, got {delay!r}')
    # delay = whole periods + a fraction of one; the fraction splits each period in two holds
    whole = int(delay // dt)
    frac = delay - whole * dt
    if frac > dt * (1.0 - 1e-9):
        whole, frac = whole + 1, 0.0
    elif frac < dt * 1e-9:
        frac = 0.0
    held = deque(maxlen=whole + 2)  # U_{k-whole-1} .. U_k
    n = plant.n
    if (controller.batch or 1) != n or (n > 1 and controller.batch is None):
        raise ValueError(f'controller batch {controller.batch} does not match {n} plant(s)')
    if experiment.start_force > 0:
        plant.reset(force=experiment.start_force)
    else:
        plant.reset(gap=0.0)
    controller.reset()
    if hasattr(controller, 'set_loop_delay'):   # AFSMC's loop-delay schedule: D = delay + dt
        controller.set_loop_delay(delay + dt)
    filt = make_rate_filter(rate_filter, n=None if n == 1 else n)
    steps = int(round(experiment.duration / dt))
    t = np.arange(steps) * dt
    r, dr, ddr = reference(experiment, t)
    rec = {k: np.empty((steps, n)) for k in ('measured', 'true', 'command', 's', 'f', 'g')}
    lim = np.empty((steps, n), dtype=bool)
    every = max(1, steps // 20)
    scalar = n == 1
    for k in range(steps):
        y = plant.measure().force
        if scalar:
            yk = float(y[0])
            dy = filt.update(yk, dt)
            out = controller.update(yk, dy, float(r[k]), float(dr[k]), float(ddr[k]), dt)
        else:
            dy = filt.update(y, dt)
            out = controller.update(y, dy, r[k], dr[k], ddr[k], dt)
        rec['measured'][k] = y
        rec['command'][k] = out.command
        lim[k] = out.limited
        rec['s'][k] = out.sliding_variable
        rec['f'][k] = out.f_hat
        rec['g'][k] = out.g_hat
        rec['true'][k] = plant.true_force
        if delay == 0.0:
            plant.step(out.command, dt)
        else:
            held.append(out.command if scalar else np.array(out.command, dtype=float))
            new = held[-1 - whole] if len(held) > whole else held[0]
            if frac > 0.0:
                plant.step(held[-2 - whole] if len(held) > whole + 1 else held[0], frac)
                plant.step(new, dt - frac)
            else:
                plant.step(new, dt)
        if progress is not None and k % every == 0:
            progress(k / steps)
    if progress is not None:
        progress(1.0)
    return RunResult(
        controller=controller.name,
        experiment=experiment,
        t=t,
        reference=np.repeat(r[:, None], n, axis=1),
        measured=rec['measured'],
        true_force=rec['true'],
        command=rec['command'],
        limited=lim,
        sliding_variable=rec['s'],
        f_hat=rec['f'],
        g_hat=rec['g'],
        extra={'delay': delay} if delay else {},
    )


def run_controller(
    name: str,
    config: Any,
    params: PlantParams | Sequence[PlantParams] | None = None,
    experiment: Experiment = STEP,
    *,
    seed: int = 0,
    nominal: NominalModel | None = None,
    deadband: DeadbandConfig | Mapping | None = None,
    rate_filter: RateFilterConfig | Mapping | None = None,
    dt: float = 1e-3,
    dt_sim: float = 5e-5,
    progress: Callable[[float], None] | None = None,
    delay: float = 0.0,
) -> RunResult:
    """Build plant(s) and controller and :func:`simulate` one experiment.

    Parameters
    ----------
    name : {"pid", "smc_sgn", "smc_sat", "afsmc"}
    config : controller configuration (dataclass or mapping)
    params : PlantParams or sequence of them, optional
        The plant(s); default one nominal plant. A sequence runs as one batch.
    experiment : Experiment
    seed : int
        Sensor-noise seed of the plant (batch: one generator for all members).
    nominal : NominalModel, optional
        Model given to the controller; default the nominal plant's state form at 60 N
        (the controller does not know a perturbed plant's parameters).
    deadband, rate_filter : optional configurations
    dt, dt_sim : control period and plant sub-step [s]
    delay : sample-to-command delay [s] (:func:`simulate`); 0: none
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f'unknown controller {name!r}')
    if params is None:
        params = PlantParams()
    plist = [params] if isinstance(params, PlantParams) else list(params)
    plant = PneumaticPlant(plist if len(plist) > 1 else plist[0], seed=seed, dt_sim=dt_sim)
    nominal = nominal or nominal_model()
    ctrl = make_controller(
        name, config, nominal, deadband=deadband, batch=None if len(plist) == 1 else len(plist)
    )
    return simulate(ctrl, plant, experiment, dt=dt, rate_filter=rate_filter, progress=progress,
                    delay=delay)


# --------------------------------------------------------------------------------------
# along the blade path
# --------------------------------------------------------------------------------------
@dataclass
class PathRunResult:
    """Recorded closed-loop run along a path (arrays of shape (steps,)).

    Attributes
    ----------
    controller : str
    t : ndarray
        Control instants [s] (0 = path start minus the start delay).
    setpoint : ndarray
        The published setpoint as the controller holds it between messages [N].
    process_target : ndarray
        The unshaped process target at the current arc length [N]
        (:meth:`~flap_force_control.setpoint.PathSetpoint.target_force`: the strategy's
        force in ``[f_min, f_max]``, before the reference filter, its rate and
        acceleration limits and the preview shaping).
    measured : ndarray
        Sensor sample the controller saw [N].
    true_force : ndarray
        Noise-free contact force [N].
    command : ndarray
        Valve voltage [V].
    limited : ndarray of bool
        Command clipped.
    arc_length : ndarray
        Progress along the path [m].
    on_path : ndarray of bool
        Samples while the path runs (after the start delay, until the path end).
    safe_state_events : int
        Times a fault put the valve in the safe state (the supervisor's ``fault_count``);
        without a supervisor, times its force checks (``force_limit``, ``force_min``) would
        have.
    feed_override : float
    shaping : str
    contact_losses : int or None
        Lift-offs the supervisor re-approached (None: run without a supervisor).
    feasibility : dict
        ``{'feasible', 'feed_override_needed', 'at_arc_length_mm', 'max_deviation'}`` of the
        shaped path (see :meth:`~flap_force_control.setpoint.PathSetpoint.feasibility`).
    """

    controller: str
    t: np.ndarray
    setpoint: np.ndarray
    process_target: np.ndarray
    measured: np.ndarray
    true_force: np.ndarray
    command: np.ndarray
    limited: np.ndarray
    arc_length: np.ndarray
    on_path: np.ndarray
    safe_state_events: int
    feed_override: float
    shaping: str
    contact_losses: int | None = None
    feasibility: dict = field(default_factory=dict)

    def metrics(self, hf_cutoff_hz: float = 10.0):
        """Tracking metrics against the published setpoint over the path span."""
        m = self.on_path
        return tracking_metrics(self.t[m], self.setpoint[m], self.measured[m], self.command[m],
                                self.limited[m], hf_cutoff_hz=hf_cutoff_hz)

    def process_error(self):
        """:func:`~flap_force_control.metrics.process_error` over the path span."""
        m = self.on_path
        return process_error(self.process_target[m], self.measured[m])

    def summary(self) -> dict:
        """JSON-ready figures: tracking (against the setpoint) and process error, events."""
        tm = self.metrics()
        return {
            'controller': self.controller,
            'feed_override': self.feed_override,
            'shaping': self.shaping,
            'rms_error': tm.rms_error,
            'max_abs_error': tm.max_abs_error,
            'mean_abs_error': tm.mean_abs_error,
            'chattering_tv': tm.chattering_tv,
            'process_error': self.process_error().to_dict(),
            'safe_state_events': self.safe_state_events,
            'contact_losses': self.contact_losses,
            **self.feasibility,
        }


def simulate_path(
    name: str = 'afsmc',
    config: Any = None,
    params: PlantParams | None = None,
    *,
    feed_override: float = 1.0,
    setpoint_values: Mapping[str, Any] | None = None,
    start_delay: float = 0.5,
    setpoint_rate: float = 200.0,
    seed: int = 0,
    dt: float = 1e-3,
    dt_sim: float = 5e-5,
    nominal: NominalModel | None = None,
    deadband: DeadbandConfig | Mapping | None = None,
    rate_filter: RateFilterConfig | Mapping | None = None,
    backend: str = 'auto',
    supervisor: Any = True,
    contact_patch: str = 'hertz',
) -> PathRunResult:
    """Run a controller along a path as the cell demo does, without ROS.

    The setpoint generator's core (:class:`~flap_force_control.setpoint_runner.SetpointRunner`,
    built by :func:`~flap_force_control.setpoint_runner.build` from the node's parameter
    defaults, path mode, the sample blade section unless ``setpoint_values`` names another)
    publishes at ``setpoint_rate``; between messages the controller carries the latest
    setpoint forward with its rate and acceleration for at most
    ``LoopConfig.setpoint_hold_max`` (:func:`~flap_force_control.supervisor.held_setpoint`), as
    the controller node does. Each
    message's curvature radius is applied to the plant's contact
    (``PneumaticPlant.set_curvature_radius``), as ``plant_sim`` does with
    ``follow_setpoint_curvature``; with ``contact_patch`` ``'hertz'`` the radius is instead the
    path's curvature averaged over the contact's Hertz patch at the message's arc length
    (:func:`flap_force_sim.contact_patch.patch_radius`), as ``plant_sim`` does with its
    ``path_file``. The plant starts touching at the path's first setpoint;
    the path starts after ``start_delay`` and the run ends at the path end.

    The controller node's supervisor (:class:`~flap_force_control.supervisor.Supervisor`) sits
    between the setpoint and the law as in the node: its faults put the valve in the safe state,
    a lift-off is re-approached (``contact_losses``) and the law tracks its reference.

    Parameters
    ----------
    name : str
        Control law (:data:`~flap_force_control.controllers.CONTROLLER_NAMES`).
    config : dataclass or mapping, optional
        Its gains; default the config class's defaults (those of the controller node).
    params : PlantParams, optional
        The plant; default nominal.
    feed_override : float
        Factor on the path's feed [-].
    setpoint_values : mapping, optional
        Setpoint-generator parameters overriding the node's defaults (e.g. ``shaping``).
    start_delay : float
        Hold of the path's first force before the path moves [s].
    setpoint_rate : float
        Publishing rate of the setpoint generator [Hz].
    seed : int
        Sensor-noise seed.
    dt, dt_sim : float
        Control period and plant sub-step [s].
    nominal, deadband, rate_filter : optional
        As for :func:`run_controller`.
    backend : {'auto', 'python', 'numba'}
        Plant backend; ``auto`` takes numba when it is installed (about 10 times faster
        than Python for one plant).
    supervisor : bool, SupervisorConfig or mapping
        True (default): the node's default supervisor; a
        :class:`~flap_force_control.supervisor.SupervisorConfig` or a mapping of its fields;
        False: none, the law tracks the held setpoint directly and ``safe_state_events``
        counts where the force checks would have tripped.
    contact_patch : {'hertz', 'point'}
        The curvature the plant's contact takes: the path's curvature over the Hertz patch (the
        default, as ``run_demo`` runs plant_sim), or the message's radius at the contact point.

    Returns
    -------
    PathRunResult
    """
    from flap_force_sim.contact_patch import PATCH_CHOICES, ContactPatch, patch_radius
    from flap_force_sim.plant import numba_available

    from .controllers import config_class
    from .setpoint_runner import SPECS, SetpointRunner, build
    from .supervisor import (
        ENGAGED_MODES,
        LoopConfig,
        Supervisor,
        SupervisorConfig,
        held_setpoint,
        loop_step,
    )

    if name not in CONTROLLER_NAMES:
        raise ValueError(f'unknown controller {name!r}')
    if contact_patch not in PATCH_CHOICES:
        raise ValueError(f'contact_patch must be one of {", ".join(PATCH_CHOICES)}, got '
                         f'{contact_patch!r}')
    values = {s.name: s.default for s in SPECS}
    values.update(mode='path', feed_override=float(feed_override), start_delay=float(start_delay))
    values.update(setpoint_values or {})
    b = build(values)
    runner = SetpointRunner(b.config, b.profiles, b.path_setpoint)
    if backend == 'auto':
        backend = 'numba' if numba_available() else 'python'
    plant = PneumaticPlant(params or PlantParams(), seed=seed, dt_sim=dt_sim, backend=backend)
    ctrl = make_controller(name, config if config is not None else config_class(name)(),
                           nominal or nominal_model(), deadband=deadband)
    filt = make_rate_filter(rate_filter, n=None)
    if isinstance(supervisor, SupervisorConfig):
        sup_cfg = supervisor
    elif isinstance(supervisor, Mapping):
        sup_cfg = SupervisorConfig(**supervisor)    # refuses a bad value with its reason
    elif isinstance(supervisor, bool):
        sup_cfg = SupervisorConfig()
    else:
        raise ValueError(f'supervisor must be a bool, SupervisorConfig or mapping, got '
                         f'{supervisor!r}')
    sup = Supervisor(sup_cfg, period=float(dt)) if supervisor is not False else None
    loop = LoopConfig()
    safe_voltage = loop.safe_voltage
    was_engaged = False
    runner.restart(0.0)
    first, _ = runner.step(0.0)
    plant.reset(force=float(first.force))
    ctrl.reset()
    period = 1.0 / float(setpoint_rate)
    hold_max = loop.setpoint_hold_max  # as the controller node carries a setpoint
    t_next, t_msg, msg = 0.0, 0.0, (float(first.force), 0.0, 0.0)
    radius = math.inf
    out = {k: [] for k in ('t', 'r', 'y', 'f', 'u', 'lim', 's', 'on')}
    k = 0
    events, tripped = 0, False
    ps = b.path_setpoint
    patch = ContactPatch.from_path(ps.path) if contact_patch == 'hertz' else None
    model = plant.contact_models[0]
    half_width = 0.0
    while True:
        tk = k * dt
        if tk >= t_next - 1e-12:
            sample, _ = runner.step(tk)
            msg = (float(sample.force), float(sample.force_rate), float(sample.force_accel))
            t_msg = tk
            t_next += period
            if patch is None:
                r_new = float(sample.curvature_radius_mm)
                r_new = math.inf if math.isinf(r_new) else r_new * 1e-3
            else:
                r_new, half_width = patch_radius(patch, runner.s, model,
                                                 float(plant.deformation[0]), half_width)
            if r_new != radius:
                try:
                    plant.set_curvature_radius(r_new)
                    radius = r_new
                except ValueError:
                    pass  # plant_sim keeps the previous radius and warns
        r, dr, ddr = held_setpoint(msg, tk - t_msg, hold_max)
        meas = plant.measure()
        y = float(meas.force[0])
        if sup is None:
            dy = filt.update(y, dt)
            o = ctrl.update(y, dy, r, dr, ddr, dt)
            command, limited = float(o.command), bool(o.limited)
            bad = abs(y) > sup_cfg.force_limit or y < sup_cfg.force_min
            events += bad and not tripped
            tripped = bad
        else:   # the controller node's period
            step = loop_step(sup, ctrl, filt, safe_voltage, was_engaged, tk, dt, y, 0.0,
                             float(meas.position[0]), (r, dr, ddr), y)
            command, limited = float(step.command), bool(step.limited)
            was_engaged = step.supervisor.mode in ENGAGED_MODES
        s = runner.s
        out['t'].append(tk)
        out['r'].append(r)
        out['y'].append(y)
        out['f'].append(float(plant.true_force[0]))
        out['u'].append(command)
        out['lim'].append(limited)
        out['s'].append(s)
        out['on'].append(tk >= start_delay and not runner.at_path_end)
        plant.step(command, dt)
        k += 1
        if runner.at_path_end:
            break
    if sup is not None:
        events = sup.fault_count
    arr = {k: np.asarray(v) for k, v in out.items()}
    arr['p'] = np.asarray(ps.target_force(arr['s']), dtype=float)
    return PathRunResult(
        controller=name, t=arr['t'], setpoint=arr['r'], process_target=arr['p'],
        measured=arr['y'], true_force=arr['f'], command=arr['u'],
        limited=arr['lim'].astype(bool), arc_length=arr['s'], on_path=arr['on'].astype(bool),
        safe_state_events=int(events), feed_override=float(feed_override),
        contact_losses=None if sup is None else int(sup.contact_losses),
        shaping=b.config.shaping,
        feasibility=ps.feasibility(float(feed_override)))
