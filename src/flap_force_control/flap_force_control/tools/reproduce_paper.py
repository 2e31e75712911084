"""Reproduce Table 2 and Figs 6-13 of Hong, Zhou, Qi (Appl. Sci. 2024, 14, 2153) offline.

``reproduce_paper`` runs the paper's two simulation experiments -- a 60 N step and a 60 N,
pi rad/s sine (about a 70 N preload, since a contact force cannot go negative) -- on the
simulated pneumatic plant with sensor noise, for the four controllers of the paper (PID,
SMC with sgn, SMC with sat(0.02), AFSMC) and three rows beyond the paper, a PID tuned on the
nominal plant (``pid_tuned``), a linear ADRC tuned the same way (``adrc``) and that ADRC tuned
the same way, with a low-pass on its command, with its chattering held to SMC sat's
(``adrc_tv``, the chattering goal that AFSMC has to meet, as a constraint on the rival). The step
also gets a ``limit`` row: the smallest mean |e| any controller could reach on the same plant and
metric (:func:`step_limit`), and every row's ratio to it, and a ``bound`` row: the best 1 kHz
command sequence found with the plant known exactly (:func:`step_bound`), which, unlike the
limit, has to stop the force with the valve, and a ``bound_tv`` row: the same search held to
the valve activity AFSMC spends on its reach (the chattering goal). Every figure is the mean over
``--seeds`` noise seeds; the metrics are those of :mod:`flap_force_control.metrics` (mean |e|
over the whole run and after a settling window, RMS, max, chattering as total variation per
second and RMS above 10 Hz).

Options: ``--json FILE`` (machine-readable results), ``--plots DIR`` (PNG figures like the
paper's Figs 6-13 and a robustness plot), ``--tune-pid`` (re-run the PID optimisation instead
of using the cached gains), ``--robustness N`` (the robustness study of
:mod:`flap_force_control.robustness`: N >= 200 plants per set, every row on the same plants,
paired comparisons with bootstrap 95 % intervals), ``--robustness-sets all|NAME,...`` (which
sets: pneumatic, curvature, wear, supply, combined = the full set), ``--robustness-seed S``,
``--bootstrap B`` (resamples), ``--robustness-data FILE`` (every plant's figures and error
floor, .npz),
``--tune-afsmc`` (the same for AFSMC's adaptation gains),
``--tune-adrc`` (the same for ADRC's bandwidths and b0 scale), ``--tune-adrc-tv`` (the same
for the ``adrc_tv`` row), ``--quick`` (short runs for tests). Progress goes to stderr.

The gains are documented in docs/controllers.md; they live in :data:`GAINS`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace
from typing import Callable, Sequence

import numpy as np

from flap_force_control import robustness as rb
from flap_force_control.controllers import (
    ADRCConfig,
    AFSMCConfig,
    DeadbandConfig,
    PIDConfig,
    RateFilterConfig,
    SMCConfig,
)
from flap_force_control.harness import (
    SINE,
    STEP,
    Experiment,
    RunResult,
    nominal_model,
    reference,
    run_controller,
)
from flap_force_control.metrics import expected_abs, tracking_metrics
from flap_force_control.robustness import PERTURBED, perturbed_plants
from flap_force_sim.params import PlantParams
from flap_force_sim.plant import PneumaticPlant

__all__ = [
    'PAPER_TABLE',
    'GAINS',
    'RATE_FILTER',
    'DEADBAND',
    'ROWS',
    'METRIC_KEYS',
    'run_experiments',
    'step_limit',
    'step_bound',
    'afsmc_reach_budget',
    'REFERENCE_ROWS',
    'tune_pid',
    'tune_afsmc',
    'tune_adrc',
    'tv_penalty',
    'TV_PENALTY',
    'PERTURBED',
    'perturbed_plants',
    'robustness',
    'parse_sets',
    'main',
]

#: The paper's Table 2, mean control error [N]: simulation (experiment).
PAPER_TABLE = {
    'step': {'pid': (5.12, 5.26), 'smc_sgn': (1.97, 2.15), 'smc_sat': (3.02, 3.14),
             'afsmc': (1.12, 1.28)},
    'sine': {'pid': (5.48, 5.83), 'smc_sgn': (2.12, 2.34), 'smc_sat': (3.23, 3.46),
             'afsmc': (1.21, 1.37)},
}
PAPER_CHATTERING = {'pid': 'small', 'smc_sgn': 'large', 'smc_sat': 'moderate', 'afsmc': 'smaller'}

#: Rows of the table: the paper's four controllers, the tuned PID, the tuned ADRC and the ADRC
#: tuned within SMC sat's chattering.
ROWS = ('pid', 'smc_sgn', 'smc_sat', 'afsmc', 'pid_tuned', 'adrc', 'adrc_tv')
#: The step's reference rows (no law): :func:`step_limit`, :func:`step_bound` and the bound
#: within AFSMC's reach variation.
REFERENCE_ROWS = ('limit', 'bound', 'bound_tv')
#: Rows with a figure of their own in ``--plots`` (the paper's Figs 6-13 and the tuned PID).
PLOT_ROWS = ('pid', 'smc_sgn', 'smc_sat', 'afsmc', 'pid_tuned')
#: Metrics reported per row (keys of the JSON output).
METRIC_KEYS = (
    'mean_abs_error', 'mean_abs_error_settled', 'rms_error', 'max_abs_error', 'chattering_tv',
    'chattering_hf_rms',
)

# Defaults live in the configuration classes (PIDConfig, SMCConfig, AFSMCConfig, DeadbandConfig,
# RateFilterConfig): docs/controllers.md explains each choice. Only deliberate deviations from them
# are
# written here, each named as such; config/controller_gains.yaml is generated from these objects.

#: Measured-rate filter shared by all controllers (the class defaults).
RATE_FILTER = RateFilterConfig()
#: Dead-band compensation shared by all controllers (the class defaults: the valve's nominal +-0.2 V
#: band).
DEADBAND = DeadbandConfig()

#: Gains of every row: the class defaults, except the deviations named below.
GAINS = {
    # DELIBERATE DEVIATION: the paper's PID is evidently conservative, a low-gain PI (kp 0.02, ki
    # 0.1 instead of the tuned defaults)
    'pid': PIDConfig(kp=0.02, ki=0.1),
    # the PIDConfig defaults are the cached result of tune_pid() (Nelder-Mead on the mean |e| of
    # both experiments, seed 0: kp 0.164, ki 6.41, kd -> 0, rounded)
    'pid_tuned': PIDConfig(),
    'smc_sgn': SMCConfig(switching='sgn'),
    'smc_sat': SMCConfig(switching='sat'),
    # the AFSMCConfig defaults (r1, r2, dead_zone) are the cached result of tune_afsmc() (the
    # same Nelder-Mead and cost as pid_tuned, from r1 3e4, r2 1e4, k 5e3, dead zone 20, rounded;
    # it chose k 3.9e3); the command filter (1000 rad/s), the observer (50 rad/s), k 6.0e3 and the
    # gated composite law (3.0e-3 s) were chosen on the grids stated in docs/controllers.md ("A
    # command filter for AFSMC", "The composite gain of 2026-12-22")
    'afsmc': AFSMCConfig(),
    # the ADRCConfig defaults (wc, wo, b0_scale) are the cached result of tune_adrc() (the same
    # Nelder-Mead, budget and cost as pid_tuned, from Gao's rule wo = 5 wc at wc 40 rad/s, rounded)
    'adrc': ADRCConfig(),
    # DELIBERATE DEVIATION (a second ADRC row): the cached result of tune_adrc(tv_bound=True,
    # command_filter=True), the same tuner, start and budget with the chattering TV above SMC
    # sat's penalised on both experiments and the effort's low-pass as a fourth parameter
    # (docs/controllers.md, "ADRC within the chattering goal")
    'adrc_tv': ADRCConfig(wc=196.0, wo=245.0, b0_scale=1.27, command_filter=55.0),
}
#: Comment of each row in config/controller_gains.yaml.
GAIN_NOTES = {
    'pid': "the paper's PID: DELIBERATE DEVIATION kp 0.02, ki 0.1 (conservative PI)",
    'pid_tuned': 'PI(D) tuned by reproduce_paper --tune-pid: the PIDConfig defaults',
    'smc_sgn': 'SMC, Eq 29, relay switching',
    'smc_sat': 'SMC with sat(s/(phi S)), S = c1 * force_scale',
    'afsmc': 'adaptive fuzzy SMC, corrected laws (Eq 38 with + signs), command filter 1000 rad/s, '
             'disturbance observer 50 rad/s, gated composite adaptation: the AFSMCConfig '
             'defaults',
    'adrc': 'linear ADRC (beyond the paper), tuned by reproduce_paper --tune-adrc: the ADRCConfig '
            'defaults',
    'adrc_tv': "the same ADRC with a command filter, tuned with its chattering held to SMC sat's "
               '(reproduce_paper --tune-adrc-tv): DELIBERATE DEVIATION wc, wo, b0_scale, '
               'command_filter',
}


def _law(row: str) -> str:
    """Control law of a table row (``pid_tuned`` is a PID, ``adrc_tv`` an ADRC)."""
    return 'pid' if row.startswith('pid') else 'adrc' if row.startswith('adrc') else row


def _experiments(quick: bool) -> dict[str, Experiment]:
    if quick:
        return {'step': replace(STEP, duration=0.5, settle_time=0.25),
                'sine': replace(SINE, duration=1.0, settle_time=0.25)}
    return {'step': STEP, 'sine': SINE}


def _eprint(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def run_experiments(
    seeds: int = 5,
    quick: bool = False,
    gains: dict | None = None,
    params: PlantParams | None = None,
    rows: Sequence[str] = ROWS,
    progress: Callable[[str], None] | None = None,
    keep_runs: bool = False,
    limit: bool = True,
    bound: bool = True,
):
    """Run both experiments for every row and seed.

    Returns
    -------
    dict
        ``{"experiments": {exp: {row: {metric: mean over seeds}}}, "per_seed": {...}}`` and,
        with ``keep_runs``, ``"runs": {exp: {row: RunResult of seed 0}}``. With ``limit``, the
        step also gets ``"limit"``: :func:`step_limit` over the same seeds, with
        ``"ratio": {row: mean_abs_error / limit}``. With ``bound`` (and ``limit``), the step also
        gets ``"bound"``: :func:`step_bound` started from every row's seed-0 commands, with
        ``"ratio"`` to the limit (``quick``: 20 iterations per start instead of 200), and, with
        an ``afsmc`` row, ``"bound_tv"``: the same search held to the variation AFSMC's seed-0
        commands spend on the horizon (:func:`afsmc_reach_budget`).
    """
    gains = {**GAINS, **(gains or {})}
    params = params or PlantParams()
    nominal = nominal_model(params)
    out: dict = {'experiments': {}, 'per_seed': {}, 'runs': {}}
    exps = _experiments(quick)
    total = len(exps) * len(rows) * seeds
    done = 0
    for ename, exp in exps.items():
        out['experiments'][ename] = {}
        out['per_seed'][ename] = {}
        out['runs'][ename] = {}
        first = {}  # each row's seed-0 commands: the bound's starts
        for row in rows:
            per = []
            for seed in range(seeds):
                res = run_controller(_law(row), gains[row], params, exp, seed=seed, nominal=nominal,
                                     deadband=DEADBAND, rate_filter=RATE_FILTER)
                m = res.metrics()
                per.append({k: float(getattr(m, k))
                            for k in METRIC_KEYS + ('saturation_fraction',)})
                if seed == 0:
                    first[row] = res.command[:, 0]
                    if keep_runs:
                        out['runs'][ename][row] = res
                done += 1
                if progress:
                    progress(f'[{done}/{total}] {ename} {row} seed {seed}: '
                             f'mean|e| {m.mean_abs_error:.3f} N')
            out['per_seed'][ename][row] = per
            out['experiments'][ename][row] = {k: float(np.mean([p[k] for p in per]))
                                              for k in per[0]}
        if limit and exp.kind == 'step':
            lim = step_limit(exp, seeds=seeds, params=params)
            lim['ratio'] = {row: out['experiments'][ename][row]['mean_abs_error']
                            / lim['mean_abs_error'] for row in rows}
            out['experiments'][ename]['limit'] = lim
            if progress:
                progress(f"{ename} limit: mean|e| {lim['mean_abs_error']:.3f} N "
                         f"(rise {1e3 * lim['rise_time']:.1f} ms)")
            if bound:
                b = step_bound(first, exp, params=params, maxiter=20 if quick else 200)
                b['ratio'] = b['mean_abs_error'] / lim['mean_abs_error']
                out['experiments'][ename]['bound'] = b
                if progress:
                    progress(f"{ename} bound: mean|e| {b['mean_abs_error']:.3f} N "
                             f"({b['ratio']:.3f} x limit, from {b['start']}'s commands)")
                if 'afsmc' in first:
                    # the same search held to AFSMC's own chattering on its reach: the variation
                    # of its seed-0 commands over the horizon, into the command that holds 60 N
                    b = step_bound(first, exp, params=params, maxiter=20 if quick else 200,
                                   **afsmc_reach_budget(first['afsmc'], exp))
                    b['ratio'] = b['mean_abs_error'] / lim['mean_abs_error']
                    out['experiments'][ename]['bound_tv'] = b
                    if progress:
                        progress(f"{ename} bound within AFSMC's reach variation "
                                 f"({b['tv_budget']:.2f} V): mean|e| {b['mean_abs_error']:.3f} N "
                                 f"({b['ratio']:.3f} x limit)")
    if not keep_runs:
        del out['runs']
    return out


# --------------------------------------------------------------------------- physical limit
def afsmc_reach_budget(commands, experiment: Experiment = STEP, horizon: float = 0.06,
                       dt: float = 1e-3) -> dict:
    """Return the variation a law spent on its reach, as :func:`step_bound`'s budget.

    Parameters
    ----------
    commands : array_like
        One closed loop's valve commands of the step [V], one per control period.
    horizon : float
        The bound's horizon [s].

    Returns
    -------
    dict
        ``{"tv_budget": sum_{k<N} |u_{k+1} - u_k| [V] with ``u_N`` the hold command,
        "hold_command": the median command after the experiment's settling time [V]}``,
        ``N = horizon / dt``: keyword arguments for :func:`step_bound` (the law's own commands
        are then exactly on the budget).
    """
    u = np.asarray(commands, dtype=float).reshape(-1)
    n = int(round(horizon / dt))
    settle = int(round(experiment.settle_time / dt))
    if u.size <= max(n, settle) or not np.all(np.isfinite(u)):
        raise ValueError(f'commands must be finite and longer than the horizon ({n}) and the '
                         f'settling time ({settle} periods), got {u.size}')
    hold = float(np.median(u[settle:]))
    return {'tv_budget': _variation(u[:n], hold), 'hold_command': hold}


def _variation(u, hold_command=None) -> float:
    """Total variation of commands ``u`` [V], into ``hold_command`` if one is given."""
    ends = u if hold_command is None else np.append(u, float(hold_command))
    return float(np.sum(np.abs(np.diff(ends))))


def step_limit(experiment: Experiment = STEP, seeds: int = 5, params: PlantParams | None = None,
               dt: float = 1e-3, dt_sim: float = 5e-5) -> dict:
    """Smallest mean |e| any controller could reach on the step: a physical lower bound.

    On the same physics core, start and noise seeds as the closed loops of
    :func:`run_experiments`, the valve is held fully open (``u_max``, the fastest pressure rise
    there is) until the noise-free sensor force ``F_m`` (the anti-aliased force the samples are
    taken from) first reaches the setpoint; from then on the force is taken as held exactly at
    the setpoint, so the sample the metric sees is ``r + bias + n_k`` with the sensor's own
    noise draws ``n_k`` of that seed (recovered as ``y_k - F_m(t_k) - bias``; the plant draws
    them independently of the command, so every closed loop of that seed sees the same ones).
    The mean |e| of that ideal record, by the same :func:`~flap_force_control.metrics.
    tracking_metrics`, is the limit: the rise at full supply plus the noise floor ``E|n|``
    (``sqrt(2/pi) sigma``, 0.080 N for 0.1 N RMS). No controller of this plant can beat it: none
    raises the force faster than the open valve, and none removes the sensor noise from the
    samples the metric is computed on. (It ignores that stopping exactly at the setpoint is not
    possible against the valve lag and the slide's inertia, so it is not reachable either.)

    Returns
    -------
    dict
        ``{"mean_abs_error", "rise_time", "rise_error", "noise_floor"}`` as means over the seeds
        [N, s, N, N]: the limit, the time of the first crossing, the mean |e| of the samples before
        it (per sample of the whole run) and the mean |n| of those after it.
    """
    if experiment.kind != 'step' or experiment.start_force > 0:
        raise ValueError('step_limit needs a step experiment from a touching, exhausted start')
    params = params or PlantParams()
    steps = int(round(experiment.duration / dt))
    t = np.arange(steps) * dt
    r, _, _ = reference(experiment, t)
    per = []
    for seed in range(seeds):
        plant = PneumaticPlant(params, seed=seed, dt_sim=dt_sim)
        plant.reset(gap=0.0)  # as harness.simulate for start_force 0
        y = np.empty(steps)
        fm = np.empty(steps)
        crossed = steps
        for k in range(steps):
            y[k] = plant.measure().force[0]
            fm[k] = plant.state[0, 5]
            if crossed == steps and fm[k] >= r[k]:
                crossed = k
            # full supply until the crossing; afterwards only the noise draws matter
            plant.step(params.u_max if crossed == steps else params.u_neutral, dt)
        noise = y - fm - params.sensor_bias
        ideal = np.where(np.arange(steps) < crossed, y, r + params.sensor_bias + noise)
        command = np.where(np.arange(steps) < crossed, params.u_max, params.u_neutral)
        m = tracking_metrics(t, r, ideal, command, None, settle_time=experiment.settle_time)
        per.append({
            'mean_abs_error': float(m.mean_abs_error),
            'rise_time': float(t[crossed]) if crossed < steps else math.inf,
            'rise_error': float(np.sum(np.abs(ideal - r)[:crossed]) / steps),
            'noise_floor': float(np.mean(np.abs(noise[crossed:]))) if crossed < steps else 0.0,
        })
    return {k: float(np.mean([p[k] for p in per])) for k in per[0]}


def step_bound(starts: dict, experiment: Experiment = STEP, params: PlantParams | None = None,
               horizon: float = 0.06, dt: float = 1e-3, dt_sim: float = 5e-5,
               maxiter: int = 200, tv_budget: float = math.inf,
               hold_command: float | None = None) -> dict:
    r"""Best 1 kHz command sequence found for the step with the plant known exactly.

    The limit (:func:`step_limit`) stops the force exactly at the setpoint, which no valve
    can. This bound keeps that for the tail only: it searches the valve commands
    ``u_0 .. u_{N-1}`` of the first ``horizon`` (held for a control period each, as the
    loop's), on the same noise-free plant from the same start, for the smallest expected
    score of the same metric,

    .. math::

        J(u) = \frac{1}{K}\Big(\sum_{k=0}^{N} E|F_m(t_k; u) + b - r + n_k|
               + (K - N - 1)\,\sigma\sqrt{2/\pi}\Big),

    ``F_m`` the noise-free sensor force, ``b`` the sensor bias, ``n_k`` the sensor noise
    (:func:`~flap_force_control.metrics.expected_abs`) and the force taken as held exactly after
    the horizon. That is what an open-loop controller knowing this plant exactly would score:
    no sensor noise enters an open-loop force, and the expectation over the noise replaces the
    seeds. L-BFGS-B (scipy) within the command limits, from each of ``starts`` (the rows' own
    step commands are the natural ones), gradient by forward differences (0.01 V) on a batch
    of plants. A local search: the figure is the best sequence found, an upper estimate of the
    best that exists, not a lower bound.

    With a finite ``tv_budget`` the search is held to the chattering the sequence may spend:
    its total variation into the hold, ``TV = sum_{k<N} |u_{k+1} - u_k|`` with
    ``u_N = hold_command``, must stay within the budget (the first command's jump from the
    exhausted start is not counted, as :func:`~flap_force_control.metrics.tracking_metrics`
    does not count it). SLSQP (scipy) then replaces L-BFGS-B, on a smoothed variation
    (``sqrt(d^2 + eps^2) - eps`` per step, ``eps`` 1 mV, so the true variation exceeds the
    budget by at most ``N eps``); a start whose result breaks the budget by more than that is
    not taken.

    Parameters
    ----------
    starts : dict of str to array_like
        Initial command sequences [V], each at least ``horizon / dt`` long (longer ones are
        cut), by name.
    horizon : float
        Span of the searched commands [s]; after it the force counts as held.
    maxiter : int
        Iterations per start; 0 scores the starts without a search.
    tv_budget : float
        Largest total variation of the commands into the hold [V]; ``inf`` (default): none.
    hold_command : float, optional
        The command that holds the setpoint after the horizon [V] (the end point of the
        variation); needed with a finite ``tv_budget``. Without it the variation is counted
        within the sequence only.

    Returns
    -------
    dict
        ``{"mean_abs_error" [N], "start" (the name the best came from), "start_cost" (each
        start's own J [N]), "horizon" [s], "commands" [V], "force" (the noise-free force at
        the samples 0..N [N]), "tv" (the best sequence's variation as above [V]),
        "tv_budget" [V] (None without one)}``.

    Raises
    ------
    ValueError
        Not a step from a touching, exhausted start; no starts, or one shorter than the
        horizon; a horizon outside the run; a budget that is negative or NaN, or finite without
        a finite ``hold_command``; no start ends within the budget.
    """
    from scipy.optimize import minimize

    if experiment.kind != 'step' or experiment.start_force > 0:
        raise ValueError('step_bound needs a step experiment from a touching, exhausted start')
    if not starts:
        raise ValueError('step_bound needs at least one start sequence')
    budget = float(tv_budget)
    if not budget >= 0.0:
        raise ValueError(f'tv_budget must be >= 0 [V] (inf: none), got {tv_budget!r}')
    if hold_command is not None and not math.isfinite(float(hold_command)):
        raise ValueError(f'hold_command must be a finite voltage [V], got {hold_command!r}')
    if math.isfinite(budget) and hold_command is None:
        raise ValueError('a finite tv_budget needs the hold_command the variation ends at')
    params = params or PlantParams()
    n = int(round(horizon / dt))
    steps = int(round(experiment.duration / dt))
    if not 1 <= n < steps:
        raise ValueError(f'horizon must span 1 to {steps - 1} control periods, got {horizon!r} s')
    r, _, _ = reference(experiment, np.arange(n + 1) * dt)
    sigma = float(params.sensor_noise_rms)
    tail = (steps - n - 1) * sigma * math.sqrt(2.0 / math.pi)
    lo, hi = float(params.u_min), float(params.u_max)
    fd = 1e-2

    def forces(U):  # U (n, m) -> noise-free sensor force at samples 0..n, (n + 1, m)
        plant = PneumaticPlant([params] * U.shape[1], seed=0, dt_sim=dt_sim)
        plant.reset(gap=0.0)  # as harness.simulate for start_force 0
        out = np.empty((n + 1, U.shape[1]))
        for k in range(n):
            out[k] = plant.state[:, 5]
            plant.step(U[k], dt)
        out[n] = plant.state[:, 5]
        return out

    def cost(F):
        return (expected_abs(F + params.sensor_bias - r[:, None], sigma).sum(0) + tail) / steps

    def fun(u):
        U = np.repeat(u[:, None], n + 1, axis=1)
        U[np.arange(n), np.arange(n) + 1] += fd
        U[np.arange(n), np.arange(n) + 1] -= 2.0 * fd * (u > hi - fd)  # backward at the top
        J = cost(forces(np.clip(U, lo, hi)))
        step = np.where(u > hi - fd, -fd, fd)
        return J[0], (J[1:] - J[0]) / step

    eps = 1e-3  # [V] smoothing of |d| in the variation constraint

    def within_budget(u):
        return _variation(u, hold_command) <= budget + n * eps

    def smooth_variation(u):  # smoothed variation into the hold and its gradient
        d = np.diff(np.append(u, float(hold_command)))
        root = np.sqrt(d * d + eps * eps)
        w = d / root
        grad = -w.copy()  # d/du_k of phi(u_{k+1} - u_k) + phi(u_k - u_{k-1})
        grad[1:] += w[:-1]
        return float(np.sum(root - eps)), grad

    constraints = []
    if math.isfinite(budget):
        constraints = [{'type': 'ineq', 'fun': lambda u: budget - smooth_variation(u)[0],
                        'jac': lambda u: -smooth_variation(u)[1]}]

    found = []   # the last SLSQP iterate within the budget (it may stop outside it)

    def keep(xk):
        xk = np.clip(xk, lo, hi)
        if within_budget(xk):
            found[:] = [xk]

    best = None
    start_cost = {}
    for name, u0 in starts.items():
        u0 = np.clip(np.asarray(u0, dtype=float)[:n], lo, hi)
        if u0.shape != (n,):
            raise ValueError(f'start {name!r} must hold at least {n} commands')
        start_cost[name] = float(cost(forces(u0[:, None]))[0])
        u = u0
        if maxiter > 0:
            if constraints:
                found.clear()
                keep(u0)   # the start, if no iterate comes within the budget
                res = minimize(fun, u0, jac=True, method='SLSQP', bounds=[(lo, hi)] * n,
                               constraints=constraints, callback=keep,
                               options={'maxiter': int(maxiter), 'ftol': 1e-9})
                keep(res.x)
                if not found:
                    continue  # this start's search never came within the budget
                u = found[0]
            else:
                res = minimize(fun, u0, jac=True, method='L-BFGS-B', bounds=[(lo, hi)] * n,
                               options={'maxiter': int(maxiter)})
                u = np.clip(res.x, lo, hi)
        elif not within_budget(u):
            continue  # a start outside the budget is not a candidate
        F = forces(u[:, None])[:, 0]
        j = float(cost(F[:, None])[0])
        if best is None or j < best[0]:
            best = (j, name, u, F)
    if best is None:
        raise ValueError(f'no start ended within the variation budget of {budget:g} V')
    return {'mean_abs_error': best[0], 'start': best[1], 'start_cost': start_cost,
            'horizon': n * dt, 'commands': best[2].tolist(), 'force': best[3].tolist(),
            'tv': _variation(best[2], hold_command),
            'tv_budget': budget if math.isfinite(budget) else None}


# --------------------------------------------------------------------------- tuning
def _tuning_cost(law: str, cfg, exps, seed: int, nominal, params: PlantParams,
                 tv_bounds: dict | None = None) -> float:
    """Return the tuners' cost: sum of mean|e| over ``exps`` on ``params`` [N] (diverged: 1e6).

    With ``tv_bounds`` (``{experiment name: TV [V/s]}``) each run also adds :func:`tv_penalty`
    of its chattering TV above that experiment's bound.
    """
    total = 0.0
    for name, exp in exps.items():
        try:
            res = run_controller(law, cfg, params, exp, seed=seed, nominal=nominal,
                                 deadband=DEADBAND, rate_filter=RATE_FILTER)
            mae = float(res.mean_abs_error()[0])
            tv = res.metrics(0).chattering_tv if tv_bounds else 0.0
        except FloatingPointError:  # a diverging trial
            mae = tv = math.inf
        total += mae if math.isfinite(mae) else 1e6
        if tv_bounds:
            total += tv_penalty(tv, tv_bounds[name])
    return total


def tune_pid(seed: int = 0, quick: bool = False, maxiter: int = 60, progress=None) -> PIDConfig:
    """Tune a PI(D) on the nominal plant: minimise mean|e|(step) + mean|e|(sine).

    Nelder-Mead (scipy.optimize.minimize) over ``log10(kp, ki, kd)`` from the paper PID,
    one noise seed, back-calculation anti-windup; unstable or saturated trials simply score
    badly. The result is cached in :data:`GAINS` so ordinary runs do not re-tune.
    """
    from scipy.optimize import minimize

    exps = _experiments(quick)
    nominal = nominal_model()
    params = PlantParams()
    calls = [0]

    def cost(z):
        kp, ki, kd = 10.0 ** np.asarray(z)
        total = _tuning_cost('pid', PIDConfig(kp=kp, ki=ki, kd=kd), exps, seed, nominal, params)
        calls[0] += 1
        if progress:
            progress(f'tune-pid {calls[0]}: kp {kp:.4g} ki {ki:.4g} kd {kd:.4g} -> {total:.4f} N')
        return total

    z0 = np.log10([0.05, 0.5, 1e-4])
    r = minimize(cost, z0, method='Nelder-Mead',
                 options={'maxiter': maxiter, 'xatol': 0.02, 'fatol': 1e-3,
                          'initial_simplex': z0 + np.vstack([np.zeros(3), 0.5 * np.eye(3)])})
    kp, ki, kd = (float(v) for v in 10.0 ** r.x)
    return PIDConfig(kp=kp, ki=ki, kd=kd)


def tune_afsmc(seed: int = 0, quick: bool = False, maxfev: int = 70, progress=None,
               observer_bandwidth: float = 0.0, observer_only: bool = False,
               composite_gain: float = 0.0) -> AFSMCConfig:
    """Tune AFSMC's ``r1, r2, k, dead_zone`` like :func:`tune_pid` (same cost, same optimiser).

    Nelder-Mead over their log10 from (3e4, 1e4, 5e3, 20), at most ``maxfev`` evaluations; the
    surface (``c1``, ``tau``) and the rule base stay as in :data:`GAINS`. With
    ``observer_bandwidth > 0`` [rad/s] the disturbance observer's bandwidth is a fifth tuned
    parameter, started there (the same start for the other four, the same budget); with
    ``observer_only`` it is the only one (the other gains kept as in :data:`GAINS`). A
    ``composite_gain > 0`` [s] (with the observer) is tuned as well, started there.
    """
    from scipy.optimize import minimize

    exps = _experiments(quick)
    nominal = nominal_model()
    params = PlantParams()
    base = GAINS['afsmc']
    if composite_gain > 0 and not observer_bandwidth > 0:
        raise ValueError('composite_gain needs an observer_bandwidth > 0 to start from')
    names = ['r1', 'r2', 'k', 'dead_zone']
    start = [3.0e4, 1.0e4, 5.0e3, 20.0]
    if observer_only:
        if not observer_bandwidth > 0:
            raise ValueError('observer_only needs an observer_bandwidth > 0 to start from')
        names, start = [], []
    for name, value in (('observer_bandwidth', observer_bandwidth),
                        ('composite_gain', composite_gain)):
        if value > 0:
            names.append(name)
            start.append(value)
    calls = [0]

    def cost(z):
        vals = {n: float(v) for n, v in zip(names, 10.0 ** np.asarray(z), strict=True)}
        cfg = base.replace(**vals)
        total = _tuning_cost('afsmc', cfg, exps, seed, nominal, params)
        calls[0] += 1
        if progress:
            progress(f'tune-afsmc {calls[0]}: '
                     + ' '.join(f'{n} {v:.4g}' for n, v in vals.items()) + f' -> {total:.4f} N')
        return total

    z0 = np.log10(start)
    d = len(z0)
    r = minimize(cost, z0, method='Nelder-Mead',
                 options={'maxfev': maxfev,
                          'initial_simplex': z0 + np.vstack([np.zeros(d), 0.3 * np.eye(d)])})
    return base.replace(**{n: float(v) for n, v in zip(names, 10.0 ** r.x, strict=True)})


#: Weight of tune_adrc's valve-activity penalty (``tv_bound``) [N per unit of relative excess]:
#: 10 % above the bound costs 0.5 N, about the whole step error of the best laws.
TV_PENALTY = 5.0


def tv_penalty(tv: float, bound: float, weight: float = TV_PENALTY) -> float:
    """Exterior penalty of a run's chattering above a bound [N].

    ``weight * max(0, tv / bound - 1)``; ``tv`` and ``bound`` in V/s (``bound > 0``); a
    non-finite ``tv`` (a diverged run) costs 1e6 as in the tuners' cost.
    """
    if not bound > 0:
        raise ValueError(f'bound must be > 0 V/s, got {bound!r}')
    if not math.isfinite(tv):
        return 1e6
    return weight * max(0.0, tv / bound - 1.0)


def tune_adrc(seed: int = 0, quick: bool = False, maxiter: int = 60, progress=None,
              tv_bound: bool = False, command_filter: bool = False) -> ADRCConfig:
    """Tune ADRC's ``wc, wo, b0_scale`` with exactly :func:`tune_pid`'s effort.

    The same cost (mean|e|(step) + mean|e|(sine), nominal plant, one noise seed), the same
    Nelder-Mead over log10 of three parameters with the same options (``maxiter``, ``xatol``
    0.02, ``fatol`` 1e-3, an initial simplex of +0.5 decade per parameter) and the same kind of
    start, a conservative textbook point: Gao's rule ``wo = 5 wc`` at ``wc = 40 rad/s``, ``b0``
    from the nominal model (``b0_scale = 1``). The other fields stay as in :data:`GAINS`.

    With ``tv_bound`` (the ``adrc_tv`` row) the cost adds, per experiment, :func:`tv_penalty`
    of the run's chattering TV above SMC sat's on the same experiment and seed: the issue's
    chattering goal for AFSMC, applied to ADRC as a constraint. With ``command_filter`` the
    search also tunes the effort's low-pass (``command_filter``, log10, from 300 rad/s, about
    7.5 ``wc`` at the start; the same options, a fourth +0.5 decade in the simplex). Everything
    else is unchanged.
    """
    from scipy.optimize import minimize

    exps = _experiments(quick)
    nominal = nominal_model()
    params = PlantParams()
    base = GAINS['adrc']
    calls = [0]
    bounds = {}
    if tv_bound:
        for name, exp in exps.items():
            res = run_controller('smc_sat', GAINS['smc_sat'], params, exp, seed=seed,
                                 nominal=nominal, deadband=DEADBAND, rate_filter=RATE_FILTER)
            bounds[name] = float(res.metrics(0).chattering_tv)

    names = ('wc', 'wo', 'b0_scale') + (('command_filter',) if command_filter else ())

    def cost(z):
        vals = dict(zip(names, (float(v) for v in 10.0 ** np.asarray(z)), strict=True))
        total = _tuning_cost('adrc', base.replace(**vals), exps, seed, nominal, params,
                             tv_bounds=bounds or None)
        calls[0] += 1
        if progress:
            progress(f'tune-adrc {calls[0]}: '
                     + ' '.join(f'{n} {v:.4g}' for n, v in vals.items()) + f' -> {total:.4f} N')
        return total

    z0 = np.log10([40.0, 200.0, 1.0, 300.0][:len(names)])
    d = len(z0)
    r = minimize(cost, z0, method='Nelder-Mead',
                 options={'maxiter': maxiter, 'xatol': 0.02, 'fatol': 1e-3,
                          'initial_simplex': z0 + np.vstack([np.zeros(d), 0.5 * np.eye(d)])})
    return base.replace(**{n: float(v) for n, v in zip(names, 10.0 ** r.x, strict=True)})


# --------------------------------------------------------------------------- robustness
def robustness(n: int, seed: int = 0, experiment: Experiment = SINE, quick: bool = False,
               gains=None, progress=None, sets: Sequence[str] = ('pneumatic',),
               resamples: int = 2000):
    """Robustness study (:mod:`flap_force_control.robustness`): every row on the same plants.

    Each named set (:data:`~flap_force_control.robustness.SET_NAMES`) of ``n`` plants is drawn
    with ``seed`` and run once per row in one batch with the same noise seed (paired); the
    controllers keep the nominal model (state form of the nominal plant at 60 N) and their
    cached gains (:data:`GAINS`, or ``gains``).

    Returns
    -------
    dict
        The headline set -- ``combined`` (the full set) when run, else the first of ``sets``
        -- at the top level, as before: ``"plants"``, ``"experiment"``, ``"set"``,
        ``row: {"median", "p95", "mean"}``, ``"afsmc_beats": {row: share}`` and
        ``"afsmc_beats_ci": {row: [lo, hi]}`` over every other row, ``"adrc_beats"``
        likewise, ``"mae": {row: list}`` and ``"factors"`` (the (n, 7) list of the pneumatic
        factors for that set, else a dict of lists). Besides: ``"sets": {name: table}``
        (:func:`~flap_force_control.robustness.summarise_set`, with bootstrap intervals),
        ``"bootstrap"`` (its settings), ``"mae_by_set": {set: {row: list}}``,
        ``"factors_by_set": {set: {name: array}}``, ``"floor"`` (the headline set's
        :func:`~flap_force_control.robustness.error_floor`: median, p95, mean, above_noise) and
        ``"floor_by_set": {set: list}``.
    """
    gains = {**GAINS, **(gains or {})}
    if quick:
        experiment = replace(experiment, duration=min(experiment.duration, 0.5))
    sets = tuple(sets)
    controllers = {row: (_law(row), gains[row]) for row in ROWS}
    res = rb.study(sets, n, controllers, experiment, seed=seed, resamples=resamples,
                   nominal=nominal_model(), deadband=DEADBAND, rate_filter=RATE_FILTER,
                   progress=progress)
    head = 'combined' if 'combined' in res else sets[0]
    table = res[head]['table']
    mae = res[head]['mae']
    out: dict = {'plants': n, 'experiment': experiment.name, 'set': head, 'spread': 0.3,
                 'perturbed': list(PERTURBED)}
    for row in ROWS:
        t = table['rows'][row]
        out[row] = {'median': t['median'], 'p95': t['p95'], 'mean': t['mean']}
    paired = table['paired']
    out['afsmc_beats'] = {row: paired[row]['beats'] for row in ROWS if row != 'afsmc'}
    out['afsmc_beats_ci'] = {row: paired[row]['beats_ci'] for row in ROWS if row != 'afsmc'}
    out['adrc_beats'] = {row: float(np.mean(mae['adrc'] < mae[row]))
                         for row in ROWS if row != 'adrc'}
    out['floor'] = {k: table['floor'][k] for k in ('median', 'p95', 'mean', 'above_noise')}
    out['sets'] = {name: r['table'] for name, r in res.items()}
    out['bootstrap'] = {'resamples': int(resamples), 'confidence': 0.95,
                        'method': 'percentile; plants resampled with replacement (seeded numpy)'}
    out['mae'] = {row: mae[row].tolist() for row in ROWS}
    f = res[head]['set'].factors
    if head == 'pneumatic':
        out['factors'] = np.column_stack([f[k.replace(' ', '_')] for k in PERTURBED]).tolist()
    else:
        out['factors'] = {k: np.asarray(v).tolist() for k, v in f.items()}
    out['factors_by_set'] = {name: dict(r['set'].factors) for name, r in res.items()}
    out['mae_by_set'] = {name: {row: r['mae'][row].tolist() for row in ROWS}
                        for name, r in res.items()}
    out['floor_by_set'] = {name: r['floor'].tolist() for name, r in res.items()}
    return out


def parse_sets(text: str) -> tuple[str, ...]:
    """``"all"`` or a comma-separated list of set names -> tuple of names (ValueError if bad)."""
    if text.strip() == 'all':
        return rb.SET_NAMES
    names = tuple(s.strip() for s in text.split(',') if s.strip())
    bad = [s for s in names if s not in rb.SET_NAMES]
    if bad or not names:
        raise ValueError(f"unknown robustness set {', '.join(bad) or repr(text)}; "
                         f"choose all or from {','.join(rb.SET_NAMES)}")
    return tuple(dict.fromkeys(names))


def _ci(v) -> str:
    return f'[{v[0]:.2f}, {v[1]:.2f}]' if v[0] is not None and math.isfinite(v[0]) else '[-]'


def _robustness_report(rob: dict) -> str:
    """One table per set: rows' median/p95 [CI] and AFSMC's paired comparison with each rival."""
    lines = []
    for name, t in rob['sets'].items():
        ranges = '; '.join(f"{k} {v['min']:.4g}..{v['max']:.4g}" for k, v in t['ranges'].items()
                           if v['min'] is not None)
        lines.append(f"\nRobustness set {name!r}: {t['plants']} plants (seed {t['seed']}), "
                     f"{t['experiment']}; {t['infeasible']} with a force ceiling below the "
                     f"reference")
        lines.append(f'  drawn: {ranges}')
        head = (f"  {'row':10s} {'median':>7s} {'mean':>7s} {'p95':>7s} {'p95 95 % CI':>14s} "
                f"{'div':>4s} | {'AFSMC better':>12s} {'95 % CI':>14s} "
                f"{'mean(e_row - e_afsmc)':>22s} {'95 % CI':>16s}")
        lines.append(head)
        for row in ROWS:
            r = t['rows'][row]
            left = (f"  {row:10s} {r['median']:7.3f} {r['mean']:7.3f} {r['p95']:7.3f} "
                    f"{_ci(r['p95_ci']):>14s} {r['diverged']:4d} |")
            if row == 'afsmc':
                lines.append(left + '  (reference)')
                continue
            p = t['paired'][row]
            md = p['mean_diff']
            mds = f'{md:+.3f} N' if math.isfinite(md) else 'n/a (diverged)'
            mci = (f"[{p['mean_diff_ci'][0]:+.3f}, {p['mean_diff_ci'][1]:+.3f}]"
                   if math.isfinite(md) else '[-]')
            lines.append(left + f" {100 * p['beats']:11.1f} % {_ci(p['beats_ci']):>14s} "
                         f'{mds:>22s} {mci:>16s}')
        fl = t.get('floor')
        if fl is not None:
            lines.append(f"  {'floor':10s} {fl['median']:7.3f} {fl['mean']:7.3f} {fl['p95']:7.3f} "
                         f"{_ci(fl['p95_ci']):>14s}      |  (no law below it: the force at its "
                         f"full-supply envelope; above the noise on {fl['above_noise']} plants)")
        f = t.get('feasible')
        if f is not None:
            lines.append(f"  on the {f['plants']} plants whose ceiling clears the reference: "
                         f"AFSMC p95 {f['rows']['afsmc']['p95']:.3f} N "
                         f"{_ci(f['rows']['afsmc']['p95_ci'])}; AFSMC better than "
                         + ', '.join(f"{r} {100 * v['beats']:.1f} % {_ci(v['beats_ci'])}"
                                     for r, v in f['paired'].items()))
    return '\n'.join(lines)


# --------------------------------------------------------------------------- output
def _table(results: dict) -> str:
    lines = []
    head = (f"{'experiment':10s} {'controller':10s} {'paper sim (exp)':>16s} {'mean|e|':>8s} "
            f"{'settled':>8s} {'RMS':>7s} {'max':>7s} {'TV [V/s]':>9s} {'HF [V]':>7s} "
            f"{'sat %':>6s} {'x limit':>7s}  paper chattering")
    lines.append(head)
    lines.append('-' * len(head))
    for ename, rows in results['experiments'].items():
        lim = rows.get('limit')
        bnd = rows.get('bound')
        refs = []
        if lim is not None:
            refs.append(('limit', lim['mean_abs_error'], 1.0,
                         'full supply until the setpoint, then held; noise floor '
                         f"{lim['noise_floor']:.3f} N"))
        if bnd is not None:
            refs.append(('bound', bnd['mean_abs_error'], bnd['ratio'],
                         f"best {1e3 * bnd['horizon']:.0f} ms of 1 kHz commands found with the "
                         f"plant known exactly, then held; their variation {bnd['tv']:.1f} V"))
        btv = rows.get('bound_tv')
        if btv is not None:
            refs.append(('bound_tv', btv['mean_abs_error'], btv['ratio'],
                         f"the same within AFSMC's own variation on its reach, "
                         f"{btv['tv_budget']:.2f} V"))
        for name, mae, ratio, what in refs:  # reference rows: only mean|e| and x limit
            lines.append(f"{ename:10s} {name:10s} {'-':>16s} {mae:8.3f} "
                         f"{'-':>8s} {'-':>7s} {'-':>7s} {'-':>9s} {'-':>7s} {'-':>6s} "
                         f'{ratio:7.2f}  - ({what})')
        for row, m in rows.items():
            if row in REFERENCE_ROWS:
                continue
            ratio = f"{lim['ratio'][row]:7.2f}" if lim is not None and row in lim['ratio'] \
                else f"{'-':>7s}"
            p = PAPER_TABLE[ename].get(row)
            ps = f'{p[0]:.2f} ({p[1]:.2f})' if p else '-'
            lines.append(
                f"{ename:10s} {row:10s} {ps:>16s} {m['mean_abs_error']:8.3f} "
                f"{m['mean_abs_error_settled']:8.3f} "
                f"{m['rms_error']:7.3f} {m['max_abs_error']:7.2f} {m['chattering_tv']:9.1f} "
                f"{m['chattering_hf_rms']:7.3f} {100 * m['saturation_fraction']:6.1f} {ratio}  "
                f"{PAPER_CHATTERING.get(row, '-')}"
            )
    return '\n'.join(lines)


def _ranking_report(results: dict) -> str:
    lines = []
    for ename, rows in results['experiments'].items():
        e = {r: rows[r]['mean_abs_error']
             for r in ('pid', 'smc_sat', 'smc_sgn', 'afsmc') if r in rows}
        if len(e) < 4:
            continue
        order = sorted(e, key=e.get, reverse=True)
        ok = order == ['pid', 'smc_sat', 'smc_sgn', 'afsmc']
        gaps = [1.0 - e[b] / e[a] for a, b in zip(order, order[1:], strict=False)]
        red = {r: 100.0 * (1.0 - e['afsmc'] / e[r]) for r in ('pid', 'smc_sgn', 'smc_sat')}
        lines.append(
            f"{ename}: ranking (worst first) {' > '.join(order)} "
            f"{'(as in the paper)' if ok else '(differs from the paper)'}; "
            f"gaps {', '.join(f'{100 * g:.0f} %' for g in gaps)}; "
            f"AFSMC below PID/SMC sgn/SMC sat by "
            f"{red['pid']:.1f} / {red['smc_sgn']:.1f} / {red['smc_sat']:.1f} % "
            f"(paper sim: 78.0 / 43.0 / 62.7 %)"
        )
    return '\n'.join(lines)


def _plots(results: dict, outdir: str, rob: dict | None) -> list[str]:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    os.makedirs(outdir, exist_ok=True)
    files = []
    fig_no = {'step': 6, 'sine': 10}
    titles = {'pid': 'PID', 'smc_sgn': 'SMC (sgn)', 'smc_sat': 'SMC (sat 0.02)', 'afsmc': 'AFSMC',
              'pid_tuned': 'PID (tuned)', 'adrc': 'ADRC', 'adrc_tv': 'ADRC (TV)'}
    for ename, runs in results['runs'].items():
        for i, row in enumerate(PLOT_ROWS):
            if row not in runs:
                continue
            r: RunResult = runs[row]
            fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
            ax[0].plot(r.t, r.reference[:, 0], 'k--', lw=1, label='reference')
            ax[0].plot(r.t, r.measured[:, 0], lw=0.8, label='measured force')
            ax[0].set_ylabel('force [N]')
            ax[0].legend(loc='lower right')
            ax[1].plot(r.t, (r.measured - r.reference)[:, 0], lw=0.7)
            lim = max(1.0, 4.0 * float(np.mean(
                np.abs(r.measured - r.reference)[len(r.t) // 6:, 0])))
            ax[1].set_ylim(-lim, lim)
            ax[1].set_ylabel('error e = x - x_d [N]')
            ax[2].plot(r.t, r.command[:, 0], lw=0.7)
            ax[2].set_ylabel('valve command [V]')
            ax[2].set_xlabel('time [s]')
            n = fig_no[ename] + i if i < 4 else None
            label = f'Fig {n}: ' if n else ''
            ax[0].set_title(f'{label}{ename} response with {titles[row]} (simulation)')
            fig.tight_layout()
            name = os.path.join(outdir, f"{'fig%02d_' % n if n else ''}{ename}_{row}.png")
            fig.savefig(name, dpi=110)
            plt.close(fig)
            files.append(name)
    if rob is not None:
        names = list(rob['mae_by_set'])
        fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.6 * len(names) + 0.6),
                                 squeeze=False)
        for ax, name in zip(axes[:, 0], names, strict=True):
            data = [np.asarray(rob['mae_by_set'][name][r]) for r in ROWS]
            ax.boxplot([d[np.isfinite(d)] for d in data], whis=(5, 95), showfliers=True)
            ax.set_xticks(range(1, len(ROWS) + 1), [titles[r] for r in ROWS])
            ax.set_yscale('log')
            ax.set_ylabel('mean |e| [N]')
            ax.set_title(f"{name}: {rob['plants']} plants ({rob['experiment']})", fontsize=9)
        fig.suptitle('Robustness: mean |e| per plant (whiskers 5-95 %)')
        fig.tight_layout()
        name = os.path.join(outdir, 'robustness.png')
        fig.savefig(name, dpi=110)
        plt.close(fig)
        files.append(name)
    return files


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``reproduce_paper`` (see the module docstring)."""
    ap = argparse.ArgumentParser(prog='reproduce_paper', description=__doc__.split('\n\n')[0])
    ap.add_argument('--seeds', type=int, default=5,
                    help='noise seeds per experiment and controller (default 5)')
    ap.add_argument('--json', metavar='FILE', help='write the results as JSON')
    ap.add_argument('--plots', metavar='DIR', help='write PNG figures (Figs 6-13 style) into DIR')
    ap.add_argument('--tune-pid', action='store_true',
                    help='re-tune the pid_tuned row instead of using the cache')
    ap.add_argument('--tune-afsmc', action='store_true',
                    help="re-tune AFSMC's r1, r2, k, dead_zone instead of using the cache")
    ap.add_argument('--tune-adrc', action='store_true',
                    help="re-tune ADRC's wc, wo, b0_scale instead of using the cache")
    ap.add_argument('--tune-adrc-tv', action='store_true',
                    help="re-tune the adrc_tv row (ADRC held to SMC sat's chattering) instead of "
                         'using the cache')
    ap.add_argument('--robustness', type=int, metavar='N', default=0,
                    help='also run the robustness study: N >= 200 plants per set, one batch each')
    ap.add_argument('--robustness-sets', metavar='SETS', default='all',
                    help='plant sets of the study: all (default) or a comma-separated list of '
                         f"{','.join(rb.SET_NAMES)} (combined is the full set)")
    ap.add_argument('--robustness-seed', type=int, default=0, metavar='S',
                    help='seed of the plant draws and of the noise (default 0)')
    ap.add_argument('--bootstrap', type=int, default=2000, metavar='B',
                    help='bootstrap resamples of the 95 %% intervals (default 2000, >= 100)')
    ap.add_argument('--robustness-data', metavar='FILE',
                    help="write every plant's mean |e| per set and row, and the drawn values, "
                         'and the error floor as a numpy .npz (keys "<set>/mae/<row>", '
                         '"<set>/factor/<name>", "<set>/floor")')
    ap.add_argument('--robustness-experiment', choices=('sine', 'step'), default='sine')
    ap.add_argument('--quick', action='store_true', help='short runs (tests, smoke checks)')
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error('--seeds must be >= 1')
    if args.robustness and args.robustness < 200 and not args.quick:
        ap.error('--robustness needs N >= 200 (smaller N only with --quick)')
    if args.robustness < 0:
        ap.error('--robustness must be >= 0')
    if args.bootstrap < 100:
        ap.error('--bootstrap must be >= 100')
    try:
        sets = parse_sets(args.robustness_sets)
    except ValueError as exc:
        ap.error(str(exc))
    t0 = time.perf_counter()
    gains = dict(GAINS)
    if args.tune_pid:
        _eprint('tuning pid_tuned (Nelder-Mead on the nominal plant) ...')
        gains['pid_tuned'] = tune_pid(quick=args.quick, maxiter=10 if args.quick else 60,
                                      progress=_eprint)
        _eprint(f"pid_tuned: {gains['pid_tuned']}")
    if args.tune_afsmc:
        _eprint('tuning afsmc adaptation gains (Nelder-Mead on the nominal plant) ...')
        gains['afsmc'] = tune_afsmc(quick=args.quick, maxfev=8 if args.quick else 70,
                                    progress=_eprint)
        _eprint(f"afsmc: {gains['afsmc']}")
    if args.tune_adrc:
        _eprint('tuning adrc bandwidths (Nelder-Mead on the nominal plant, as pid_tuned) ...')
        gains['adrc'] = tune_adrc(quick=args.quick, maxiter=10 if args.quick else 60,
                                  progress=_eprint)
        _eprint(f"adrc: {gains['adrc']}")
    if args.tune_adrc_tv:
        _eprint("tuning adrc_tv (as adrc, its chattering held to SMC sat's) ...")
        gains['adrc_tv'] = tune_adrc(quick=args.quick, maxiter=10 if args.quick else 60,
                                     progress=_eprint, tv_bound=True, command_filter=True)
        _eprint(f"adrc_tv: {gains['adrc_tv']}")
    results = run_experiments(seeds=args.seeds, quick=args.quick, gains=gains, progress=_eprint,
                              keep_runs=bool(args.plots))
    print(f'Table 2 reproduction: mean over {args.seeds} seed(s), sensor noise '
          f'{PlantParams().sensor_noise_rms} N RMS, control 1 kHz; errors in N')
    print(_table(results))
    print(_ranking_report(results))
    rob = None
    if args.robustness:
        exp = SINE if args.robustness_experiment == 'sine' else STEP
        rob = robustness(args.robustness, seed=args.robustness_seed, experiment=exp,
                         quick=args.quick, gains=gains, progress=_eprint, sets=sets,
                         resamples=args.bootstrap)
        print(_robustness_report(rob))
        print(f"\nHeadline ({rob['set']} set, {rob['plants']} plants, {rob['experiment']}): "
              f"AFSMC p95 {rob['afsmc']['p95']:.3f} N; AFSMC better than "
              + ', '.join(f"{r} on {100 * v:.1f} % {_ci(rob['afsmc_beats_ci'][r])}"
                          for r, v in rob['afsmc_beats'].items()))
        print('  ADRC better than: '
              + ', '.join(f'{r} on {100 * s:.1f} %' for r, s in rob['adrc_beats'].items()))
    if rob is not None and args.robustness_data:
        arrays = {f'{name}/mae/{row}': np.asarray(e) for name, rows in rob['mae_by_set'].items()
                  for row, e in rows.items()}
        arrays.update({f'{name}/factor/{k}': np.asarray(v)
                       for name, f in rob['factors_by_set'].items() for k, v in f.items()})
        arrays.update({f'{name}/floor': np.asarray(v) for name, v in rob['floor_by_set'].items()})
        np.savez_compressed(args.robustness_data, **arrays)
        _eprint(f'wrote {args.robustness_data}')
    if args.plots:
        files = _plots(results, args.plots, rob)
        _eprint(f'wrote {len(files)} figures to {args.plots}')
    if args.json:
        doc = {
            'experiments': results['experiments'],
            'paper': {e: {r: {'simulation': v[0], 'experiment': v[1]} for r, v in rows.items()}
                      for e, rows in PAPER_TABLE.items()},
            'settings': {
                'seeds': args.seeds, 'quick': args.quick,
                'gains': {r: g.to_dict() for r, g in gains.items()},
                'rate_filter': RATE_FILTER.to_dict(), 'deadband': DEADBAND.to_dict(),
            },
        }
        if rob is not None:
            doc['robustness'] = {k: v for k, v in rob.items()
                                 if k not in ('mae', 'factors', 'mae_by_set', 'factors_by_set',
                                              'floor_by_set')}
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(_clean(doc), fh, indent=2, allow_nan=False)
        _eprint(f'wrote {args.json}')
    _eprint(f'done in {time.perf_counter() - t0:.1f} s')
    return 0


def _clean(o):
    """JSON-safe copy: non-finite floats become None (strict JSON has no inf/NaN)."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
