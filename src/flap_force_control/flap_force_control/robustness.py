"""Robustness study: seeded plant sets and paired, bootstrapped controller comparisons (ROS-free).

Every controller row runs on the same batch of plants with the same sensor-noise seed, so the
comparison is *paired*: for each plant the mean |e| of AFSMC is set against that of each rival
on that very plant. The study reports, per set,

* per row: median, mean and 95th percentile of the plants' mean |e| [N] (the p95 with a
  bootstrap interval) and how many runs diverged;
* per rival: the fraction of plants where AFSMC's mean |e| is strictly smaller ("AFSMC beats")
  and the paired mean difference ``mean(e_rival - e_afsmc)`` [N] (> 0: AFSMC better), each
  with a seeded percentile-bootstrap interval (:func:`bootstrap_ci`, plants resampled with
  replacement; one resampling shared by every statistic of a set).

Plant sets (:data:`SET_NAMES`, :func:`plant_set`); each is drawn from its own seeded stream,
``numpy.random.default_rng([seed, k])``, so a set is the same for the same ``(n, seed)``:

``pneumatic``
    :func:`perturbed_plants`: independent uniform +-30 % factors on dead band, dead volume,
    valve gain, valve lag, friction, supply pressure (gauge) and leakage; fixed during a run.
``curvature``
    contact stiffness over the sample blade's curvature range (:data:`BLADE_RADII`, the
    section of ``paths/blade_section.csv``): 40 % convex with the radius log-uniform from the
    0.5 mm leading edge to 70.5 mm, 20 % flat, 40 % concave log-uniform over -24.5..-69.5 mm.
    ``C_z`` goes with ``sqrt(R_bg)``, ``1/R_bg = 1/R_b + 1/R``: from 0.24 times the flat
    value at the leading edge to 1.22 times at the tightest basin radius. Fixed per plant
    (one cell's blade region).
``wear``
    a worn wheel and wear during the run: the wheel radius ``R_b`` reduced by ``w0`` uniform
    in [0, 2] mm (8 mm new; softer contact, the surface touched ``w0`` further out, so a
    larger chamber volume) and a radius loss rate ``wear_rate`` uniform in [0, 20] um/s
    during the run (an accelerated rate, so that the ramp disturbance it makes -- up to
    about 18 N over the 4 s sine at the nominal contact stiffness -- shows within a run).
``supply``
    the mean supply pressure ramps linearly over the run from 7 bar to an end value uniform in
    [5, 6] bar (absolute), plus a slow ripple (``p_supply_ripple`` uniform in [0, 0.3] bar at
    ``p_supply_ripple_freq`` uniform in [0.1, 1] Hz).
``combined``
    all of the above at once, on the plants of ``pneumatic`` (the same factors, the same
    curvature, wear and supply draws as the single sets): the supply's start is the perturbed
    one and the ramp and ripple scale its gauge part by the same ratios as in ``supply``. This
    is the *full set* of the issue's goal.

The supply ramp is applied by :class:`DriftingPlant`, a :class:`~flap_force_sim.plant.
PneumaticPlant` that sets the mean supply pressure at the start of each control period
(``set_supply_pressure``; a staircase of 1 ms steps, at most 0.4 mbar each); the plant code
itself is unchanged. Wear and ripple are the plant's own terms.

A plant whose static force ceiling ``S_q (P_s(t) - P_atm) - F_s`` falls below the reference
at some instant is hard to follow: :func:`force_ceiling_ok` flags those and the tables count
them (``infeasible``), so that their share of the "beats" figures can be judged. That is not
proof that no law can follow them (a closed valve holds the chamber's pressure through a dip of
the supply). :func:`error_floor` is the dynamic version: per plant, the mean |e| left when the
force is at its full-supply envelope, a floor for every law, reported as each set's ``floor``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from flap_force_sim.params import PlantParams
from flap_force_sim.plant import PneumaticPlant

from .controllers import DeadbandConfig, NominalModel, RateFilterConfig, make_controller
from .harness import Experiment, nominal_model, reference, simulate

__all__ = [
    'PERTURBED',
    'SET_NAMES',
    'BLADE_RADII',
    'PlantSet',
    'DriftingPlant',
    'perturbed_plants',
    'plant_set',
    'force_ceiling_ok',
    'error_floor',
    'bootstrap_ci',
    'paired_comparison',
    'run_set',
    'summarise_set',
    'study',
]

#: Perturbed groups of the pneumatic set, in the column order of its factors.
PERTURBED = ('dead band', 'dead volume', 'valve gain', 'valve lag', 'friction', 'supply pressure',
             'leakage')
#: Plant sets in the order they are run and printed; ``combined`` is the full set.
SET_NAMES = ('pneumatic', 'curvature', 'wear', 'supply', 'combined')
#: Signed surface radii along the sample blade section [m] (``make_blade_section.blade_section``
#: defaults, the points of paths/blade_section.csv, 2 mm short of the trailing edge): convex back
#: 25.5..70.5 mm, leading edge 0.5 mm, concave basin -24.5..-69.5 mm.
BLADE_RADII = {'leading_edge': 0.5e-3, 'convex_max': 70.5e-3, 'concave_min': -24.5e-3,
               'concave_max': -69.5e-3}
#: Share of convex / flat / concave plants in the curvature draws.
CURVATURE_SHARES = (0.4, 0.2, 0.4)
#: Worn-wheel radius loss [m] and wear rate [m/s] ranges of the wear draws.
WEAR_RADIUS_LOSS = (0.0, 2.0e-3)
WEAR_RATE = (0.0, 20.0e-6)
#: Supply at the end of the run (absolute) [Pa], ripple amplitude [Pa] and frequency [Hz] ranges,
#: all on the nominal 7 bar supply (scaled by its gauge part in the combined set).
SUPPLY_END = (5.0e5, 6.0e5)
SUPPLY_RIPPLE = (0.0, 0.3e5)
SUPPLY_RIPPLE_FREQ = (0.1, 1.0)
_STREAM = {'curvature': 1, 'wear': 2, 'supply': 3}


@dataclass(frozen=True)
class PlantSet:
    """A seeded batch of plants.

    Attributes
    ----------
    name : str
        One of :data:`SET_NAMES`.
    params : tuple of PlantParams
        The plants (at the start of the run).
    factors : dict of str to ndarray
        Per-plant drawn values, each of shape (n,), with units in the key
        (``radius_m``, ``wear_rate_m_s`` ...; the pneumatic factors are unitless).
    supply_end : ndarray or None
        Mean supply pressure at the end of the run, absolute [Pa], shape (n,); the mean supply
        ramps linearly to it from ``p_supply``. None: constant.
    seed : int
        Seed the set was drawn with.
    """

    name: str
    params: tuple
    factors: dict = field(default_factory=dict)
    supply_end: np.ndarray | None = None
    seed: int = 0

    @property
    def n(self) -> int:
        """Number of plants."""
        return len(self.params)

    def ranges(self) -> dict:
        """``{factor: {"min", "max"}}`` of the drawn values (finite ones; JSON-friendly)."""
        out = {}
        for k, v in self.factors.items():
            v = np.asarray(v, dtype=float)
            fin = v[np.isfinite(v)]
            out[k] = {'min': float(fin.min()) if fin.size else None,
                      'max': float(fin.max()) if fin.size else None}
            if fin.size < v.size:
                out[k]['non_finite'] = int(v.size - fin.size)
        return out


# --------------------------------------------------------------------------- the sets
def perturbed_plants(n: int, seed: int = 0, spread: float = 0.3, base: PlantParams | None = None):
    """``n`` plants with independent uniform +-``spread`` factors on the :data:`PERTURBED` groups.

    Dead band: both edges' distance from neutral; dead volume; valve gain: ``valve_area_max``;
    valve lag: ``valve_tau``; friction: Coulomb, static and viscous together; supply
    pressure: its gauge part; leakage: ``leak_coefficient``.

    Returns
    -------
    (list of PlantParams, ndarray (n, 7) of factors)
    """
    base = base or PlantParams()
    rng = np.random.default_rng(seed)
    f = rng.uniform(1.0 - spread, 1.0 + spread, size=(n, len(PERTURBED)))
    plants = []
    for row in f:
        db, vol, gain, lag, fr, ps, leak = row
        plants.append(base.replace(
            u_deadband_low=base.u_neutral - db * (base.u_neutral - base.u_deadband_low),
            u_deadband_high=base.u_neutral + db * (base.u_deadband_high - base.u_neutral),
            dead_volume=base.dead_volume * vol,
            valve_area_max=base.valve_area_max * gain,
            valve_tau=base.valve_tau * lag,
            friction_coulomb=base.friction_coulomb * fr,
            friction_static=base.friction_static * fr,
            viscous=base.viscous * fr,
            p_supply=base.p_atm + (base.p_supply - base.p_atm) * ps,
            leak_coefficient=base.leak_coefficient * leak,
        ))
    return plants, f


def _loguniform(rng, lo: float, hi: float, size: int) -> np.ndarray:
    return np.exp(rng.uniform(math.log(lo), math.log(hi), size=size))


def _draw_curvature(n: int, seed: int) -> np.ndarray:
    """Signed radii [m]: convex / flat / concave in :data:`CURVATURE_SHARES`, log-uniform."""
    rng = np.random.default_rng([seed, _STREAM['curvature']])
    kind = rng.choice(3, size=n, p=CURVATURE_SHARES)
    convex = _loguniform(rng, BLADE_RADII['leading_edge'], BLADE_RADII['convex_max'], n)
    concave = -_loguniform(rng, -BLADE_RADII['concave_min'], -BLADE_RADII['concave_max'], n)
    return np.where(kind == 0, convex, np.where(kind == 1, np.inf, concave))


def _draw_wear(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Worn radius loss ``w0`` [m] and wear rate [m/s]."""
    rng = np.random.default_rng([seed, _STREAM['wear']])
    return rng.uniform(*WEAR_RADIUS_LOSS, size=n), rng.uniform(*WEAR_RATE, size=n)


def _draw_supply(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Supply at the end [Pa abs], ripple amplitude [Pa] and frequency [Hz] (nominal supply)."""
    rng = np.random.default_rng([seed, _STREAM['supply']])
    return (rng.uniform(*SUPPLY_END, size=n), rng.uniform(*SUPPLY_RIPPLE, size=n),
            rng.uniform(*SUPPLY_RIPPLE_FREQ, size=n))


def _apply(p: PlantParams, radius=None, wear=None, supply=None, nominal=None):
    """``p`` with a curvature radius, a wear pair ``(w0, rate)`` and/or supply ratios applied.

    ``supply = (end_ratio, ripple_ratio, freq)`` scales ``p``'s gauge supply; returns the plant
    and its supply at the end of the run [Pa abs] (None without supply).
    """
    kw: dict[str, Any] = {}
    end = None
    if radius is not None:
        kw['curvature_radius'] = float(radius)
    if wear is not None:
        w0, rate = wear
        kw['contact'] = p.contact.replace(R_wheel=p.contact.R_wheel - float(w0))
        kw['surface_position'] = p.surface_position + float(w0)
        kw['wear_rate'] = float(rate)
    if supply is not None:
        end_ratio, ripple_ratio, freq = supply
        gauge = p.p_supply - p.p_atm
        kw['p_supply_ripple'] = float(ripple_ratio * gauge)
        kw['p_supply_ripple_freq'] = float(freq)
        end = p.p_atm + end_ratio * gauge
    return p.replace(**kw), end


def plant_set(name: str, n: int, seed: int = 0, base: PlantParams | None = None,
              spread: float = 0.3) -> PlantSet:
    """Draw the plant set ``name`` (module docstring) of ``n`` plants.

    Parameters
    ----------
    name : str
        One of :data:`SET_NAMES`.
    n : int
        Number of plants, >= 1.
    seed : int
        Seed; the same ``(name, n, seed)`` gives the same set, and the sets of one seed share
        their draws (``combined`` = ``pneumatic`` + the others' values).
    base : PlantParams, optional
        Nominal plant (default ``PlantParams()``).
    spread : float
        Half-width of the pneumatic factors (``pneumatic`` and ``combined``).

    Returns
    -------
    PlantSet
    """
    if name not in SET_NAMES:
        raise ValueError(f'unknown plant set {name!r}; choose from {", ".join(SET_NAMES)}')
    n = int(n)
    if n < 1:
        raise ValueError(f'a plant set needs n >= 1 plants, got {n}')
    base = base or PlantParams()
    gauge0 = base.p_supply - base.p_atm
    factors: dict[str, np.ndarray] = {}
    if name in ('pneumatic', 'combined'):
        plants, f = perturbed_plants(n, seed, spread, base)
        factors.update({k.replace(' ', '_'): f[:, i] for i, k in enumerate(PERTURBED)})
    else:
        plants = [base] * n
    radius = _draw_curvature(n, seed) if name in ('curvature', 'combined') else None
    wear = _draw_wear(n, seed) if name in ('wear', 'combined') else None
    supply = _draw_supply(n, seed) if name in ('supply', 'combined') else None
    if radius is not None:
        factors['radius_m'] = radius
    if wear is not None:
        factors['wheel_radius_loss_m'], factors['wear_rate_m_s'] = wear
    ratios = None
    if supply is not None:
        end, ripple, freq = supply
        ratios = ((end - base.p_atm) / gauge0, ripple / gauge0, freq)
        factors['supply_end_ratio'] = ratios[0]
        factors['ripple_freq_hz'] = freq
    out, ends = [], []
    for i, p in enumerate(plants):
        q, e = _apply(
            p,
            radius=None if radius is None else radius[i],
            wear=None if wear is None else (wear[0][i], wear[1][i]),
            supply=None if ratios is None else (ratios[0][i], ratios[1][i], ratios[2][i]),
        )
        out.append(q)
        ends.append(e)
    if radius is not None or wear is not None:
        factors['contact_stiffness_ratio'] = np.array([_stiffness_ratio(base, q) for q in out])
    if supply is not None:
        factors['supply_start_pa'] = np.array([p.p_supply for p in out])
        factors['supply_end_pa'] = np.array(ends, dtype=float)
        factors['ripple_pa'] = np.array([p.p_supply_ripple for p in out])
    return PlantSet(name=name, params=tuple(out), factors=factors,
                    supply_end=None if supply is None else np.array(ends, dtype=float), seed=seed)


def _stiffness_ratio(base: PlantParams, p: PlantParams) -> float:
    """``C_z`` of ``p`` (its wheel, its curvature) over that of ``base`` on a flat [-]."""
    from flap_force_sim.contact import ContactModel

    return float(ContactModel(p.contact).force_coefficient(p.curvature_radius)
                 / ContactModel(base.contact).force_coefficient(math.inf))


# --------------------------------------------------------------------------- running
class DriftingPlant(PneumaticPlant):
    """A plant batch whose mean supply pressure ramps linearly during the run.

    Parameters
    ----------
    params : sequence of PlantParams
        The plants; ``p_supply`` is the mean supply at ``t = 0``.
    supply_end : array_like
        Mean supply at ``t >= duration``, absolute [Pa], one per plant.
    duration : float
        Length of the ramp [s], > 0.
    **kwargs
        Passed to :class:`~flap_force_sim.plant.PneumaticPlant` (``seed``, ``dt_sim``).

    Notes
    -----
    :meth:`reset` puts the supply back at its start value before the plant is set at rest, and
    :meth:`step` sets ``P_s(t_k)`` for the whole of the interval that starts at ``t_k``.
    """

    def __init__(self, params, supply_end, duration: float, **kwargs):
        params = list(params)
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError(f'duration must be a finite time > 0 s, got {duration!r}')
        # set before the base class's __init__, which calls reset()
        self._p0 = np.array([p.p_supply for p in params], dtype=float)
        self._p1 = np.broadcast_to(np.asarray(supply_end, dtype=float), self._p0.shape).copy()
        self._ramp = float(duration)
        super().__init__(params if len(params) > 1 else params[0], **kwargs)

    def supply_at(self, t: float) -> np.ndarray:
        """Mean supply pressure of the ramp at time ``t`` [Pa abs], shape (n,)."""
        a = min(max(float(t) / self._ramp, 0.0), 1.0)
        return self._p0 + (self._p1 - self._p0) * a

    def reset(self, *args, **kwargs):
        """Reset as :meth:`PneumaticPlant.reset`, with the supply at its start value."""
        self.set_supply_pressure(self._p0)
        return super().reset(*args, **kwargs)

    def step(self, u_volts, dt: float):
        """Set the ramp's supply at the current time, then step as the base class."""
        self.set_supply_pressure(self.supply_at(self._t))
        return super().step(u_volts, dt)


def _make_plant(pset: PlantSet, experiment: Experiment, seed: int, dt_sim: float):
    params = list(pset.params)
    if pset.supply_end is not None:
        return DriftingPlant(params, pset.supply_end, experiment.duration, seed=seed,
                             dt_sim=dt_sim)
    return PneumaticPlant(params if len(params) > 1 else params[0], seed=seed, dt_sim=dt_sim)


def force_ceiling_ok(pset: PlantSet, experiment: Experiment, dt: float = 1e-3) -> np.ndarray:
    """Whether each plant's force ceiling stays above the reference all run (bool, shape (n,)).

    Ceiling ``S_q (P_s(t) - P_atm) - F_s + m g cos A``: the force of a chamber at full supply
    less breakaway friction. A necessary condition of tracking only (the chamber approaches
    the supply slowly, as the valve's flow vanishes there).
    """
    t = np.arange(int(round(experiment.duration / dt))) * dt
    r, _, _ = reference(experiment, t)
    ok = np.empty(pset.n, dtype=bool)
    for i, p in enumerate(pset.params):
        end = p.p_supply if pset.supply_end is None else pset.supply_end[i]
        ps = p.p_supply + (end - p.p_supply) * np.clip(t / experiment.duration, 0.0, 1.0)
        ps = ps + p.p_supply_ripple * np.sin(2.0 * math.pi * p.p_supply_ripple_freq * t)
        ceiling = (p.piston_area * (ps - p.p_atm) - p.friction_static
                   + p.mass * p.gravity * math.cos(p.tilt_angle))
        ok[i] = bool(np.all(ceiling >= r))
    return ok


def error_floor(pset: PlantSet, experiment: Experiment, *, dt: float = 1e-3,
                dt_sim: float = 5e-5) -> np.ndarray:
    r"""Mean |e| per plant that no law can go below where the force cannot reach the reference.

    The valve is held fully open (``u_max``) from the experiment's start: the chamber then
    fills as fast as it can at every instant, so its pressure, and the force, is the highest the
    plant reaches at that instant with any command (the envelope ``F_env``; the pneumatics fill
    faster the wider the valve opens). Wherever the reference lies above that envelope no law
    closes the gap; elsewhere the metric still sees the sensor noise:

    .. math::

        \mathrm{floor} = \frac{1}{K} \sum_k E\,|\max(r_k - F_{env}(t_k), 0) + n_k|

    (:func:`~flap_force_control.metrics.expected_abs`, the noise's expectation). Below the
    envelope the floor counts the noise only, as though the force were held exactly: a floor,
    not a figure any law reaches (holding the chamber full at one peak and empty at the next
    trough is not free). The same plants, supply drift and ripple as :func:`run_set` (the
    noise draws do not matter: the noise-free force is used).

    Returns
    -------
    ndarray, shape (n,)
        The floor per plant [N]; ``sigma sqrt(2/pi)`` (0.080 N for 0.1 N RMS noise) where the
        envelope clears the reference all run.
    """
    from .metrics import expected_abs

    plant = _make_plant(pset, experiment, 0, dt_sim)
    if experiment.start_force > 0:  # as harness.simulate
        plant.reset(force=experiment.start_force)
    else:
        plant.reset(gap=0.0)
    steps = int(round(experiment.duration / dt))
    r, _, _ = reference(experiment, np.arange(steps) * dt)
    u = np.array([p.u_max for p in pset.params], dtype=float)
    sigma = np.array([p.sensor_noise_rms for p in pset.params], dtype=float)
    bias = np.array([p.sensor_bias for p in pset.params], dtype=float)
    total = np.zeros(pset.n)
    for k in range(steps):
        gap = np.maximum(r[k] - plant.state[:, 5] - bias, 0.0)
        total += (expected_abs(gap, float(sigma[0])) if np.all(sigma == sigma[0])
                  else [float(expected_abs(g, s)) for g, s in zip(gap, sigma, strict=True)])
        plant.step(u, dt)
    return total / steps


def run_set(
    pset: PlantSet,
    controllers: Mapping[str, tuple[str, Any]],
    experiment: Experiment,
    *,
    seed: int = 0,
    nominal: NominalModel | None = None,
    deadband: DeadbandConfig | Mapping | None = None,
    rate_filter: RateFilterConfig | Mapping | None = None,
    dt_sim: float = 5e-5,
    progress: Callable[[str], None] | None = None,
) -> dict[str, np.ndarray]:
    """Run every controller row once on the whole set (one batch, the same noise seed).

    Parameters
    ----------
    pset : PlantSet
    controllers : mapping of row to ``(law, config)``
        ``law`` a controller name of :func:`~flap_force_control.controllers.make_controller`.
    experiment : Experiment
    seed : int
        Sensor-noise seed, the same for every row (paired runs).
    nominal : NominalModel, optional
        The controllers' model (default: the nominal plant's at 60 N; they do not know the
        perturbed plants).
    deadband, rate_filter : optional configurations shared by every row
    dt_sim : float
        Plant sub-step [s].
    progress : callable, optional
        Called with one line per row.

    Returns
    -------
    dict of str to ndarray
        Mean |e| over the run per plant [N], shape (n,), per row; a diverged run is ``inf``.
    """
    import time

    nominal = nominal or nominal_model()
    batch = None if pset.n == 1 else pset.n
    out = {}
    for row, (law, cfg) in controllers.items():
        t0 = time.perf_counter()
        plant = _make_plant(pset, experiment, seed, dt_sim)
        ctrl = make_controller(law, cfg, nominal, deadband=deadband, batch=batch)
        try:
            e = simulate(ctrl, plant, experiment, rate_filter=rate_filter).mean_abs_error()
        except FloatingPointError:  # the batch diverged as a whole
            e = np.full(pset.n, np.inf)
        out[row] = np.where(np.isfinite(e), e, np.inf)
        if progress:
            progress(f'robustness {pset.name} {row}: median {np.median(out[row]):.3f} N, '
                     f'p95 {np.percentile(out[row], 95):.3f} N '
                     f'({time.perf_counter() - t0:.0f} s)')
    return out


# --------------------------------------------------------------------------- statistics
def bootstrap_ci(x, statistic: Callable[[np.ndarray], np.ndarray], *, resamples: int = 2000,
                 confidence: float = 0.95, seed: int = 0, index: np.ndarray | None = None):
    """Percentile-bootstrap interval of a statistic of paired samples (seeded numpy).

    Parameters
    ----------
    x : array_like, shape (n,) or (n, k)
        The samples, one row per unit (a plant); rows are resampled with replacement.
    statistic : callable
        Vectorised: maps an array of shape ``(B, n)`` or ``(B, n, k)`` to one value per
        resample, shape ``(B,)`` (e.g. ``lambda a: a.mean(axis=1)``); on the original
        sample it is called with shape ``(1, n[, k])``.
    resamples : int
        Number of bootstrap resamples ``B`` (>= 100).
    confidence : float
        Two-sided level, in (0, 1).
    seed : int
        Seed of the resampling (ignored with ``index``).
    index : ndarray of int, shape (B, n), optional
        Resampling indices to use instead (one resampling shared by several statistics).

    Returns
    -------
    (float, float, float)
        Point estimate, lower and upper bound (the ``(1 -+ confidence)/2`` percentiles of the
        resampled statistic). Non-finite resampled values propagate (NaN percentiles).
    """
    x = np.asarray(x)
    n = x.shape[0]
    if n < 1:
        raise ValueError('bootstrap_ci needs at least one sample')
    if not 0.0 < confidence < 1.0:
        raise ValueError(f'confidence must be in (0, 1), got {confidence!r}')
    if index is None:
        if int(resamples) < 100:
            raise ValueError(f'resamples must be >= 100, got {resamples!r}')
        index = np.random.default_rng(seed).integers(0, n, size=(int(resamples), n))
    elif index.ndim != 2 or index.shape[1] != n:
        raise ValueError(f'index must have shape (B, {n}), got {index.shape}')
    point = float(np.asarray(statistic(x[None, ...]))[0])
    boot = np.asarray(statistic(x[index]), dtype=float)
    alpha = 0.5 * (1.0 - confidence)
    with np.errstate(invalid='ignore'):
        lo, hi = np.percentile(boot, [100.0 * alpha, 100.0 * (1.0 - alpha)])
    return point, float(lo), float(hi)


def _mean(a):
    return a.mean(axis=1)


def _p95(a):
    return np.percentile(a, 95, axis=1)


def paired_comparison(mae: Mapping[str, np.ndarray], reference_row: str = 'afsmc', *,
                      resamples: int = 2000, confidence: float = 0.95, seed: int = 0,
                      index: np.ndarray | None = None) -> dict:
    """AFSMC (``reference_row``) against every other row, paired per plant, with intervals.

    Returns
    -------
    dict
        ``{rival: {"beats", "beats_ci", "mean_diff", "mean_diff_ci"}}``: the fraction of plants
        with ``e_ref < e_rival`` and ``mean(e_rival - e_ref)`` [N] (> 0: the reference is
        better), each with its ``[lo, hi]`` bootstrap interval. A mean difference with a
        diverged run on either side is ``inf`` or NaN.
    """
    ref = np.asarray(mae[reference_row], dtype=float)
    n = ref.size
    if index is None:
        index = np.random.default_rng(seed).integers(0, n, size=(int(resamples), n))
    out = {}
    for row, e in mae.items():
        if row == reference_row:
            continue
        e = np.asarray(e, dtype=float)
        win = (ref < e).astype(float)
        with np.errstate(invalid='ignore'):
            d = e - ref
        b, blo, bhi = bootstrap_ci(win, _mean, confidence=confidence, index=index)
        with np.errstate(invalid='ignore'):
            m, mlo, mhi = bootstrap_ci(d, _mean, confidence=confidence, index=index)
        out[row] = {'beats': b, 'beats_ci': [blo, bhi], 'mean_diff': m, 'mean_diff_ci': [mlo, mhi]}
    return out


def summarise_set(pset: PlantSet, mae: Mapping[str, np.ndarray], experiment: Experiment, *,
                  reference_row: str = 'afsmc', resamples: int = 2000, confidence: float = 0.95,
                  seed: int = 0, floor: np.ndarray | None = None) -> dict:
    """Table of one set: rows' median/mean/p95 (with interval) and the paired comparison.

    ``floor`` (optional, :func:`error_floor` per plant [N]) adds ``"floor": {"median", "mean",
    "p95", "p95_ci", "above_noise"}`` (the last: plants whose floor exceeds the noise's by
    more than 1 mN, i.e. where the envelope falls below the reference).

    Returns
    -------
    dict
        ``{"set", "plants", "seed", "experiment", "ranges", "infeasible", "rows": {row:
        {"median", "mean", "p95", "p95_ci", "diverged"}}, "paired": paired_comparison(...)}``
        and, when some but not all plants fail :func:`force_ceiling_ok`, ``"feasible":
        {"plants", "rows", "paired"}``: the same figures over the plants that pass it.
    """
    n = pset.n
    index = np.random.default_rng([seed, 7]).integers(0, n, size=(int(resamples), n))
    rows = {}
    for row, e in mae.items():
        e = np.asarray(e, dtype=float)
        p, lo, hi = bootstrap_ci(e, _p95, confidence=confidence, index=index)
        rows[row] = {'median': float(np.median(e)), 'mean': float(np.mean(e)), 'p95': p,
                     'p95_ci': [lo, hi], 'diverged': int(np.sum(~np.isfinite(e)))}
    ok = force_ceiling_ok(pset, experiment)
    out = {
        'set': pset.name, 'plants': n, 'seed': pset.seed, 'experiment': experiment.name,
        'ranges': pset.ranges(), 'infeasible': int(np.sum(~ok)),
        'rows': rows,
        'paired': paired_comparison(mae, reference_row, confidence=confidence, index=index),
    }
    if floor is not None:
        fl = np.asarray(floor, dtype=float)
        if fl.shape != (n,):
            raise ValueError(f'floor must hold one value per plant ({n}), got shape {fl.shape}')
        p, lo, hi = bootstrap_ci(fl, _p95, confidence=confidence, index=index)
        noise = min(pr.sensor_noise_rms for pr in pset.params) * math.sqrt(2.0 / math.pi)
        out['floor'] = {'median': float(np.median(fl)), 'mean': float(np.mean(fl)), 'p95': p,
                        'p95_ci': [lo, hi], 'above_noise': int(np.sum(fl > noise + 1e-3))}
    if 0 < np.sum(ok) < n:  # the same statistics on the plants that can follow the reference
        sub = {row: np.asarray(e, dtype=float)[ok] for row, e in mae.items()}
        m = int(np.sum(ok))
        idx = np.random.default_rng([seed, 8]).integers(0, m, size=(int(resamples), m))
        frows = {}
        for row, e in sub.items():
            p, lo, hi = bootstrap_ci(e, _p95, confidence=confidence, index=idx)
            frows[row] = {'median': float(np.median(e)), 'mean': float(np.mean(e)), 'p95': p,
                          'p95_ci': [lo, hi]}
        out['feasible'] = {
            'plants': m, 'rows': frows,
            'paired': paired_comparison(sub, reference_row, confidence=confidence, index=idx),
        }
    return out


def study(
    sets: Sequence[str],
    n: int,
    controllers: Mapping[str, tuple[str, Any]],
    experiment: Experiment,
    *,
    seed: int = 0,
    resamples: int = 2000,
    confidence: float = 0.95,
    nominal: NominalModel | None = None,
    deadband: DeadbandConfig | Mapping | None = None,
    rate_filter: RateFilterConfig | Mapping | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Draw and run every named set; :func:`summarise_set` each.

    Returns
    -------
    dict
        ``{name: {"table": summarise_set(...), "mae": {row: ndarray}, "set": PlantSet,
        "floor": ndarray}}`` (:func:`error_floor` per plant) in the order of ``sets``.
    """
    out = {}
    for name in sets:
        pset = plant_set(name, n, seed)
        mae = run_set(pset, controllers, experiment, seed=seed, nominal=nominal,
                      deadband=deadband, rate_filter=rate_filter, progress=progress)
        floor = error_floor(pset, experiment)
        out[name] = {'table': summarise_set(pset, mae, experiment, resamples=resamples,
                                            confidence=confidence, seed=seed, floor=floor),
                     'mae': mae, 'set': pset, 'floor': floor}
    return out
