"""Tune a controller's gains on a given plant, robustly over its uncertainty (ROS-free).

The core of ``tune_gains`` (:mod:`flap_force_control.tools.tune_gains`). Given the plant of a cell
(a :class:`~flap_force_sim.params.PlantParams` with its contact parameters, as ``plant_sim`` reads
it from a ``params_file``, e.g. the output of ``identify_plant``) and the uncertainty of its
parameters, it tunes the main gains of one law:

* **Monte Carlo set** (:func:`draw_plants`): ``samples`` plants, the first the given plant itself,
  the others drawn around it. Each uncertain parameter (or group of parameters moved together) gets
  an independent normal factor, truncated at +-2 standard deviations, with a relative standard
  deviation from a ``report.json`` (``parameters: {name: {value, uncertainty, unit}}``, the
  uncertainty one standard deviation in the parameter's unit, capped at 50 % of the value) or, by
  default, 10 % on each of the groups of :data:`DEFAULT_GROUPS` (valve gain, valve lag, dead band,
  dead volume, leakage, friction, supply pressure, contact stiffness). A draw the plant model
  refuses is drawn again. Seeded: the same seed gives the same set.
* **Cost** (:func:`evaluate`): the cost of ``reproduce_paper``'s tuning (``tune_pid``,
  ``tune_afsmc``, ``tune_adrc``) per plant: mean |e| of the 60 N step plus mean |e| of the
  70 + 60 sin(pi t) N sine (:mod:`flap_force_control.harness`, 1 kHz, 0.1 N sensor noise, one
  noise seed for every trial: common random numbers), 1e6 N for a run that diverges; over the set,
  the mean (default) or a quantile (``quantile=0.9``: the 90th percentile). The repository's tuning
  has no chattering term, and neither has this cost by default; ``chattering_weight`` adds that
  many N per V/s of the valve command's total variation. The whole set runs as one batch.
* **Search** (:func:`tune`): Nelder-Mead over log10 of the law's tuned gains (:data:`TUNED`), from
  the shipped defaults, with ``reproduce_paper``'s effort for the same number of gains (three
  gains: ``maxiter`` 60, ``xatol`` 0.02, ``fatol`` 1e-3, simplex +0.5 decade, as ``tune_pid`` and
  ``tune_adrc``; four gains: ``maxfev`` 70, simplex +0.3 decade, as ``tune_afsmc``). Each trial is
  clipped to the controller node's parameter ranges.
* **Path check** (``path_check``, on by default): the step and sine last 3 and 4 s; a gain set that
  wins there can still drift or ring over a longer run with fast force changes (seen with AFSMC's
  sigma-modification off, as it was before it became the default: a high ``r2`` and a small
  ``dead_zone`` gave 0.67 instead of 0.69 N on step + sine and 2.9 instead of 0.14 N along the
  sample blade path, ringing after the leading edge). So the best candidates, by
  cost, run along a CNC path (the sample blade section by default) on the given plant, and the
  first that tracks it at least as well as the shipped defaults is kept; if none does (or no trial
  beats the defaults), the defaults are the result.
* **Model**: with ``model='plant'`` the laws that use a model (SMC, AFSMC, ADRC) get the given
  plant's state form at 60 N (``nominal.*``, paper Eq 17) and all laws the plant's dead band
  (``valve.neutral_voltage``, ``valve.band``) instead of the simulated default cell's, and the
  gains file carries them; ``model='default'`` keeps the node's defaults; ``model='auto'`` (the
  default) takes the plant's model only if the defaults cost less with it (the shipped gains were
  tuned with the default model: on a plant 20 % off the defaults, AFSMC lost with the plant's model
  and ADRC gained).

Which gains are tuned (the same as ``reproduce_paper`` where it tunes that law): PID ``kp, ki, kd``;
AFSMC ``r1, r2, k, dead_zone``; ADRC ``wc, wo, b0_scale``; SMC sgn ``c1, k, tau``; SMC sat
``c1, k, tau, phi``.

:func:`write_gains` writes the result as a controller ``--params-file`` (``/**: ros__parameters:``,
names, units and ranges from :mod:`flap_force_control.controller_specs`); :func:`read_gains` reads
one back into the law's configuration. :func:`path_tracking` runs a law offline along a CNC path
(the sample blade section by default) as the cell demo does (:func:`~flap_force_control.harness.
simulate_path`), for the check that tuned gains track the path.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from flap_force_common.config import ConfigMixin, check_positive
from flap_force_common.params import config_from_values
from flap_force_sim.contact import ContactParams
from flap_force_sim.params import PlantParams

from .controllers import (
    ADRCConfig,
    AFSMCConfig,
    DeadbandConfig,
    NominalModel,
    PIDConfig,
    RateFilterConfig,
    SMCConfig,
)
from .harness import SINE, STEP, Experiment, nominal_model, run_controller

__all__ = [
    'LAWS',
    'TUNED',
    'DEFAULT_GROUPS',
    'DEFAULT_SPREAD',
    'Uncertainty',
    'TuneConfig',
    'TuneResult',
    'load_plant',
    'load_uncertainties',
    'default_uncertainties',
    'draw_plants',
    'default_gains',
    'plant_model',
    'evaluate',
    'tune',
    'gains_values',
    'render_gains',
    'write_gains',
    'read_gains',
    'path_tracking',
]

#: The laws ``tune_gains`` tunes (the controller node's ``controller_type`` values).
LAWS = ('afsmc', 'pid', 'smc_sgn', 'smc_sat', 'adrc')
#: Configuration fields tuned per law (log10 search), in the order of the search vector.
TUNED = {
    'pid': ('kp', 'ki', 'kd'),
    'afsmc': ('r1', 'r2', 'k', 'dead_zone'),
    'adrc': ('wc', 'wo', 'b0_scale'),
    'smc_sgn': ('c1', 'k', 'tau'),
    'smc_sat': ('c1', 'k', 'tau', 'phi'),
}
#: Parameter group of each law in the controller node (``pid.kp``, ``smc.c1``, ...).
GROUP = {'pid': 'pid', 'afsmc': 'afsmc', 'adrc': 'adrc', 'smc_sgn': 'smc', 'smc_sat': 'smc'}
#: Where the search starts a gain whose default is 0 (no log10): PID ``kd``, as tune_pid does.
ZERO_START = {'kd': 1e-4}
#: Choices of the controllers' model (:class:`TuneConfig`).
MODELS = ('auto', 'plant', 'default')
#: Default relative standard deviation of each uncertain group without a report [-].
DEFAULT_SPREAD = 0.10
#: Largest relative standard deviation taken from a report (an unidentified parameter's huge or
#: infinite uncertainty is capped here) [-].
MAX_RELATIVE_SD = 0.5
#: Draws are truncated at this many standard deviations.
TRUNCATE_SD = 2.0
#: Cost of a diverging run, per experiment [N] (as reproduce_paper's tuning).
DIVERGED = 1e6
#: Uncertain groups without a report: name -> PlantParams fields moved by one common factor
#: (``contact.`` for ContactParams fields; ``p_supply`` moves its gauge part, the dead band the
#: distance of both edges from neutral).
DEFAULT_GROUPS = {
    'valve gain': ('valve_area_max',),
    'valve lag': ('valve_tau',),
    'dead band': ('u_deadband_low', 'u_deadband_high'),
    'dead volume': ('dead_volume',),
    'leakage': ('leak_coefficient',),
    'friction': ('friction_coulomb', 'friction_static', 'viscous'),
    'supply pressure': ('p_supply',),
    'contact stiffness': ('contact.E_bundle',),
}
_PLANT_FIELDS = {f.name for f in dataclasses.fields(PlantParams)} - {'contact'}
_CONTACT_FIELDS = {f.name for f in dataclasses.fields(ContactParams)}


# --------------------------------------------------------------------------- plant and report
def _key_line(path, key: str) -> int | None:
    """1-based line of the top-level (or ``contact:``) key ``key`` in a YAML file, if found."""
    import yaml
    try:
        with open(path, encoding='utf-8') as fh:
            root = yaml.compose(fh)
    except Exception:  # noqa: BLE001 - only a hint for the message
        return None
    nodes = [root]
    while nodes:
        node = nodes.pop()
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                if getattr(k, 'value', None) == key:
                    return k.start_mark.line + 1
                nodes.append(v)
    return None


def load_plant(path) -> PlantParams:
    """Read a plant file: a ``plant_sim`` ``params_file`` (PlantParams with ``contact:``, SI units).

    Raises
    ------
    ValueError
        One line naming the file and, where it can be found, the line of the offending key
        (``plant.yaml:12: mass must be > 0, got -3.0``).
    """
    path = str(path)
    try:
        return PlantParams.from_yaml(path)
    except OSError as exc:
        raise ValueError(f'{path}: cannot read the plant file: {exc.strerror or exc}') from None
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith(path + ': '):
            msg = msg[len(path) + 2:]
        if 'line ' not in msg:
            names = sorted(_PLANT_FIELDS | _CONTACT_FIELDS | {'contact'}, key=len, reverse=True)
            unknown = msg.split('unknown key(s) ', 1)
            key = (unknown[1].split(' ', 1)[0].rstrip(',') if len(unknown) == 2 else
                   next((n for n in names if f'{n} ' in msg or f'({n}' in msg
                         or msg.startswith(n)), None))
            line = _key_line(path, key) if key else None
            if line is not None:
                if len(msg) > 200:
                    msg = msg[:200] + '...'
                raise ValueError(f'{path}:{line}: {msg}') from None
        raise ValueError(f'{path}: {msg}') from None


@dataclass(frozen=True)
class Uncertainty(ConfigMixin):
    """One uncertain parameter group of the Monte Carlo.

    Parameters
    ----------
    name : str
        Label (a report's parameter name, or a :data:`DEFAULT_GROUPS` name).
    fields : tuple of str
        PlantParams fields moved by its factor (``contact.<field>`` for contact parameters).
    relative_sd : float
        Standard deviation of the factor about 1 [-], > 0.
    """

    name: str = ''
    fields: tuple = ()
    relative_sd: float = DEFAULT_SPREAD

    def validate(self) -> str | None:
        if not self.fields:
            return f'{self.name}: no plant fields'
        bad = [f for f in self.fields if _field_kind(f) is None]
        if bad:
            return f'{self.name}: not a plant parameter: {", ".join(bad)}'
        return check_positive('relative_sd', self.relative_sd)


def _field_kind(name: str) -> str | None:
    if name in _PLANT_FIELDS:
        return 'plant'
    if name.startswith('contact.') and name[8:] in _CONTACT_FIELDS:
        return 'contact'
    return None


def _report_field(name: str) -> str | None:
    """PlantParams field (or ``contact.<field>``) a report's parameter name stands for."""
    if _field_kind(name):
        return name
    if name in _CONTACT_FIELDS:
        return 'contact.' + name
    from flap_force_sim.plant_sim_core import SPECS_BY_NAME
    spec = SPECS_BY_NAME.get(name)  # plant_sim's parameter names (supply_pressure, ...)
    if spec is not None and spec.scale == 1.0 and spec.field_name in _PLANT_FIELDS:
        return spec.field_name
    return None


def _value_of(plant: PlantParams, name: str) -> float:
    if name.startswith('contact.'):
        return float(getattr(plant.contact, name[8:]))
    return float(getattr(plant, name))


def load_uncertainties(path, plant: PlantParams,
                       min_relative_sd: float = 0.0) -> list[Uncertainty]:
    """Uncertain parameters from an ``identify_plant`` report (``report.json``).

    Reads ``parameters: {name: {value, uncertainty, unit}}`` (one standard deviation, in the
    parameter's unit; SI). ``name`` is a PlantParams field, a ContactParams field (bare or as
    ``contact.<field>``) or a ``plant_sim`` parameter name in SI units (``supply_pressure``). The
    relative standard deviation is ``uncertainty / |value of the plant|`` (the plant file is the
    centre), capped at :data:`MAX_RELATIVE_SD`; an infinite or missing uncertainty (not identified)
    is taken as that cap; zero means "not uncertain" and the entry is left out, as is
    ``sensor_bias`` (a constant offset of the reading does not change the tracking of it).
    ``friction_static`` moves with ``friction_coulomb`` unless the report has it too (as
    ``identify_plant`` fits it). ``min_relative_sd`` [-] is a floor on every relative standard
    deviation: a least-squares fit to one bag gives statistical uncertainties (0.2-2 % seen) far
    below how much a cell changes between bags (temperature, wear, supply).

    Raises
    ------
    ValueError
        The file is missing, not JSON, has no ``parameters`` mapping, or names a parameter that is
        not one of the plant model's (the message names the file and the entry).
    """
    import json
    path = str(path)
    try:
        with open(path, encoding='utf-8') as fh:
            data = json.load(fh)
    except OSError as exc:
        raise ValueError(f'{path}: cannot read the report: {exc.strerror or exc}') from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f'{path}: not a JSON report: {exc}') from None
    params = data.get('parameters') if isinstance(data, dict) else None
    if not isinstance(params, dict) or not params:
        raise ValueError(f"{path}: no 'parameters' mapping {{name: {{value, uncertainty, unit}}}}")
    out = []
    for name, entry in params.items():
        fld = _report_field(str(name))
        if fld is None:
            raise ValueError(f'{path}: parameters.{name}: not a parameter of the plant model '
                             '(a PlantParams or ContactParams field name)')
        if isinstance(entry, (int, float)) and not isinstance(entry, bool):
            entry = {'value': entry}
        if not isinstance(entry, dict):
            raise ValueError(f'{path}: parameters.{name}: expected {{value, uncertainty, unit}}')
        unc = entry.get('uncertainty', math.inf)
        if unc is None:
            unc = math.inf
        if isinstance(unc, bool) or not isinstance(unc, (int, float)) or math.isnan(unc) \
                or unc < 0:
            raise ValueError(f'{path}: parameters.{name}.uncertainty must be a number >= 0, '
                             f'got {unc!r}')
        if unc == 0 or fld == 'sensor_bias':
            continue  # not uncertain; a constant offset of the reading does not change tracking
        centre = _value_of(plant, fld)
        if fld in ('u_deadband_low', 'u_deadband_high'):
            centre = abs(centre - plant.u_neutral)  # the edge's distance from neutral moves
        elif fld == 'p_supply':
            centre = centre - plant.p_atm  # the gauge part moves
        rel = unc / abs(centre) if centre != 0 else math.inf
        rel = max(min(rel, MAX_RELATIVE_SD), min_relative_sd)
        out.append(Uncertainty(str(name), (fld,), float(rel)))
    # identify_plant scales friction_static with friction_coulomb when it fits only the latter:
    # move them together (a friction_coulomb drawn above friction_static is not a plant)
    fields = {f for u in out for f in u.fields}
    if 'friction_coulomb' in fields and 'friction_static' not in fields:
        out = [dataclasses.replace(u, fields=('friction_coulomb', 'friction_static'))
               if u.fields == ('friction_coulomb',) else u for u in out]
    return out


def default_uncertainties(spread: float = DEFAULT_SPREAD) -> list[Uncertainty]:
    """Return the groups of :data:`DEFAULT_GROUPS`, each with relative SD ``spread`` [-]."""
    return [Uncertainty(name, fields, spread) for name, fields in DEFAULT_GROUPS.items()]


def _apply(plant: PlantParams, unc: Uncertainty, factor: float) -> dict:
    """Field changes (``contact`` as a nested dict) that move ``unc``'s fields by ``factor``."""
    out: dict = {}
    for fld in unc.fields:
        if fld.startswith('contact.'):
            out.setdefault('contact', {})[fld[8:]] = _value_of(plant, fld) * factor
        elif fld in ('u_deadband_low', 'u_deadband_high'):
            v = getattr(plant, fld)
            out[fld] = plant.u_neutral + (v - plant.u_neutral) * factor
        elif fld == 'p_supply':
            out[fld] = plant.p_atm + (plant.p_supply - plant.p_atm) * factor
        else:
            out[fld] = getattr(plant, fld) * factor
    return out


def draw_plants(plant: PlantParams, uncertainties: Sequence[Uncertainty], samples: int,
                seed: int = 0) -> tuple[list[PlantParams], np.ndarray]:
    """Draw the Monte Carlo set: ``plant`` itself and ``samples - 1`` plants drawn around it.

    Parameters
    ----------
    plant : PlantParams
        The centre (the cell's fitted plant).
    uncertainties : sequence of Uncertainty
        Independent groups; each gets a factor ``1 + sd z``, ``z`` standard normal truncated at
        +-:data:`TRUNCATE_SD` (and the factor kept above 0.05).
    samples : int
        Size of the set, >= 1.
    seed : int
        Seed of the draws.

    Returns
    -------
    (list of PlantParams, ndarray (samples, len(uncertainties)) of factors)
        Row 0 is all ones (the centre).
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f'samples must be an integer >= 1, got {samples!r}')
    rng = np.random.default_rng(seed)
    plants = [plant]
    factors = [np.ones(len(uncertainties))]
    for _ in range(1, samples):
        for _attempt in range(100):
            z = rng.standard_normal(len(uncertainties))
            z = np.clip(z, -TRUNCATE_SD, TRUNCATE_SD)
            f = np.maximum(1.0 + np.array([u.relative_sd for u in uncertainties]) * z, 0.05)
            changes: dict = {}
            for u, fi in zip(uncertainties, f, strict=True):
                ch = _apply(plant, u, float(fi))
                if 'contact' in ch:
                    changes.setdefault('contact', {}).update(ch.pop('contact'))
                changes.update(ch)
            try:
                plants.append(plant.replace(**changes))
            except ValueError:
                continue  # a draw the model refuses (e.g. crossed dead-band edges): draw again
            factors.append(f)
            break
        else:
            raise ValueError('could not draw a valid plant in 100 attempts: the uncertainties are '
                             'too large for this plant')
    return plants, np.array(factors)


# --------------------------------------------------------------------------- gains and cost
def default_gains(law: str):
    """Return the shipped defaults of ``law`` (the node's): its configuration class defaults."""
    _check_law(law)
    if law == 'pid':
        return PIDConfig()
    if law in ('smc_sgn', 'smc_sat'):
        return SMCConfig(switching=law[4:])
    return {'afsmc': AFSMCConfig, 'adrc': ADRCConfig}[law]()


def _check_law(law: str) -> str:
    if law not in LAWS:
        raise ValueError(f'unknown controller {law!r}: one of {", ".join(LAWS)}')
    return law


def plant_model(plant: PlantParams, force: float = 60.0) -> tuple[NominalModel, DeadbandConfig]:
    """Return the controllers' model of ``plant``: state form at ``force`` [N] and dead band.

    The dead band as the compensation sees it: ``neutral_voltage`` the middle of the band,
    ``band`` its half-width [V]; the other fields (smoothing, command limits) as shipped.
    """
    lo, hi = plant.u_deadband_low, plant.u_deadband_high
    return (nominal_model(plant, force),
            DeadbandConfig(neutral_voltage=0.5 * (lo + hi), band=0.5 * (hi - lo)))


@dataclass(frozen=True)
class TuneConfig(ConfigMixin):
    """Options of :func:`tune`.

    Parameters
    ----------
    samples : int
        Monte Carlo set size (the plant itself and ``samples - 1`` draws).
    seed : int
        Seed of the draws and of the sensor noise.
    quantile : float or None
        None: the cost is the mean over the set; else this quantile of the per-plant cost (0-1).
    model : str
        ``'plant'``: the controllers get the plant's state form and dead band; ``'default'``: the
        node's defaults; ``'auto'``: whichever of the two gives the defaults the lower cost.
    maxiter, maxfev : int or None
        Nelder-Mead budget; None: reproduce_paper's for the number of gains (see module).
    quick : bool
        Short experiments (step 0.5 s, sine 1 s), a budget of 12 evaluations and no path check,
        for tests and smoke checks.
    path_check : bool
        Check the result along a CNC path on the plant itself (:func:`path_tracking`, same noise
        seed): the best candidates (at most ``path_candidates``, by cost) are tried in turn and the
        first that tracks the path at least as well as the shipped defaults is kept; if none does,
        the defaults are the result.
    path_file : str
        Path CSV of that check (``''``: the sample blade section).
    path_candidates : int
        How many candidates the path check tries.
    chattering_weight : float
        Weight of the valve command's total variation in the cost [N per V/s] (:func:`evaluate`);
        0: none, as reproduce_paper's tuning.
    rate : float
        Control rate of the cost's runs [Hz], 10-5000: the rate at which samples reach the cell's
        controller (``sample_rate`` on ``daq_bridge: timing``); 1000 as reproduce_paper.
    delay : float
        Sample-to-command delay of the cost's runs [s], 0-0.1: the cell's ``latency_p50_ms`` on
        ``controller: force loop`` (in seconds); AFSMC's loop-delay schedule then sees
        ``delay + 1 / rate``, about the ``loop_delay_ms`` the node reports. 0: none.
    """

    samples: int = 16
    seed: int = 0
    quantile: float | None = None
    model: str = 'auto'
    maxiter: int | None = None
    maxfev: int | None = None
    quick: bool = False
    path_check: bool = True
    path_file: str = ''
    path_candidates: int = 3
    chattering_weight: float = 0.0
    rate: float = 1000.0
    delay: float = 0.0

    def validate(self) -> str | None:
        for name, lo, hi, unit in (('rate', 10.0, 5000.0, 'Hz'), ('delay', 0.0, 0.1, 's')):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
                return f'{name} must be a number in [{lo:g}, {hi:g}] [{unit}], got {v!r}'
        w = self.chattering_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (0.0 <= w < math.inf):
            return f'chattering_weight must be a finite number >= 0 [N per V/s], got {w!r}'
        if isinstance(self.path_candidates, bool) or not isinstance(self.path_candidates, int) \
                or self.path_candidates < 1:
            return f'path_candidates must be an integer >= 1, got {self.path_candidates!r}'
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or \
                self.samples < 1:
            return f'samples must be an integer >= 1, got {self.samples!r}'
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            return f'seed must be an integer >= 0, got {self.seed!r}'
        if self.quantile is not None and not (0.0 < self.quantile <= 1.0):
            return f'quantile must be in (0, 1], got {self.quantile!r}'
        if self.model not in MODELS:
            return f'model must be one of {", ".join(MODELS)}, got {self.model!r}'
        for name in ('maxiter', 'maxfev'):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                return f'{name} must be an integer >= 1, got {v!r}'
        return None

    @property
    def aggregate(self) -> str:
        """How the set's costs are combined, in words."""
        return 'mean' if self.quantile is None else f'{100 * self.quantile:g}th percentile'


def experiments(quick: bool = False) -> dict[str, Experiment]:
    """Return the cost's experiments: reproduce_paper's step and sine (shortened with ``quick``)."""
    if quick:
        return {'step': dataclasses.replace(STEP, duration=0.5, settle_time=0.25),
                'sine': dataclasses.replace(SINE, duration=1.0, settle_time=0.25)}
    return {'step': STEP, 'sine': SINE}


def evaluate(law: str, config, plants: Sequence[PlantParams], *, seed: int = 0,
             nominal: NominalModel | None = None, deadband: DeadbandConfig | None = None,
             quick: bool = False, chattering_weight: float = 0.0, dt: float = 1e-3,
             delay: float = 0.0) -> dict[str, np.ndarray]:
    """Mean |e| of each experiment on each plant of the set [N].

    Parameters
    ----------
    dt, delay : float
        Control period and sample-to-command delay [s] of the runs
        (:func:`~flap_force_control.harness.simulate`); 1 ms and none by default.
    chattering_weight : float
        Weight [N per V/s] of the valve command's total variation per second
        (:mod:`flap_force_control.metrics`' ``chattering_tv``) added to each experiment's cost;
        0 (the default, as reproduce_paper's tuning): none.

    Returns
    -------
    dict
        ``{experiment: ndarray (n,)}`` (mean |e| [N]), ``"chattering_tv"``:
        ``{experiment: ndarray (n,)}`` [V/s], and ``"total"``: the per-plant cost, the sum over
        the experiments of mean |e| + ``chattering_weight`` x chattering_tv; a diverging run
        counts :data:`DIVERGED` N.
    """
    out: dict = {}
    tv: dict = {}
    total = np.zeros(len(plants))
    for name, exp in experiments(quick).items():
        try:
            with np.errstate(all='ignore'):
                res = run_controller(law, config, list(plants) if len(plants) > 1 else plants[0],
                                     exp, seed=seed, nominal=nominal, deadband=deadband,
                                     rate_filter=RateFilterConfig(), dt=dt, delay=delay)
                e = res.mean_abs_error()
                span = res.t[-1] - res.t[0]
                c = np.sum(np.abs(np.diff(res.command, axis=0)), axis=0) / span
        except (FloatingPointError, ValueError, OverflowError):
            e = c = np.full(len(plants), math.inf)
        ok = np.isfinite(e) & np.isfinite(c)
        out[name] = np.where(ok, e, DIVERGED)
        tv[name] = np.where(ok, c, math.inf)
        total = total + np.where(ok, e + chattering_weight * np.where(ok, c, 0.0), DIVERGED)
    out['chattering_tv'] = tv
    out['total'] = total
    return out


def _aggregate(per_plant: np.ndarray, quantile: float | None) -> float:
    if quantile is None:
        return float(np.mean(per_plant))
    return float(np.quantile(per_plant, quantile))


@dataclass
class TuneResult:
    """What :func:`tune` found.

    Attributes
    ----------
    law : str
    before, after : config
        The shipped defaults and the tuned configuration of the law.
    cost_before, cost_after : float
        The set's cost [N] of the defaults (with the node's default model) and of the result
        (with the chosen model).
    cost_defaults_model : float or None
        The defaults with the plant's model (``model='plant'`` only) [N].
    per_plant_before, per_plant_after : dict
        :func:`evaluate` of both.
    nominal, deadband : NominalModel or None, DeadbandConfig or None
        The model written with the gains (None: the node's defaults).
    evaluations : int
        Cost evaluations of the search.
    history : list of dict
        Every trial: ``{"gains": {field: value}, "cost": N}``.
    improved : bool
        False if no trial beat the defaults (``after`` is then the defaults).
    wall_time : float
        [s].
    uncertainties : list of Uncertainty
    factors : ndarray
        The Monte Carlo factors (:func:`draw_plants`).
    config : TuneConfig
    path : dict or None
        The path check: ``{"defaults": N, "checked": [{gains, cost, path_mean_abs_error, kept}],
        "kept": N or None}`` (None: not run).
    """

    law: str
    before: Any
    after: Any
    cost_before: float
    cost_after: float
    cost_defaults_model: float | None
    per_plant_before: dict
    per_plant_after: dict
    nominal: NominalModel | None
    deadband: DeadbandConfig | None
    evaluations: int
    history: list = field(default_factory=list)
    improved: bool = True
    wall_time: float = 0.0
    uncertainties: list = field(default_factory=list)
    factors: np.ndarray | None = None
    config: TuneConfig = field(default_factory=TuneConfig)
    path: dict | None = None

    def tuned_gains(self) -> dict:
        """``{field: value}`` of the tuned gains (SI, configuration units)."""
        return {k: float(getattr(self.after, k)) for k in TUNED[self.law]}

    def to_dict(self) -> dict:
        """JSON-ready summary (costs in N, gains in configuration units)."""
        cfg = self.config
        return {
            'controller': self.law,
            'tuned': list(TUNED[self.law]),
            'samples': cfg.samples, 'seed': cfg.seed, 'aggregate': cfg.aggregate,
            'model': cfg.model, 'quick': cfg.quick,
            'cost': 'mean |e| of step + mean |e| of sine per plant [N], '
                    f'{cfg.aggregate} over the set',
            'cost_before': self.cost_before, 'cost_after': self.cost_after,
            'cost_defaults_with_plant_model': self.cost_defaults_model,
            'improved': self.improved,
            'gains_before': {k: float(getattr(self.before, k)) for k in TUNED[self.law]},
            'gains_after': self.tuned_gains(),
            'nominal': None if self.nominal is None else self.nominal.to_dict(),
            'deadband': None if self.deadband is None else self.deadband.to_dict(),
            'chattering_weight': cfg.chattering_weight,
            'rate': cfg.rate, 'delay': cfg.delay,
            'per_plant_before': _listed(self.per_plant_before),
            'per_plant_after': _listed(self.per_plant_after),
            'uncertainties': [{'name': u.name, 'fields': list(u.fields),
                               'relative_sd': u.relative_sd} for u in self.uncertainties],
            'factors': None if self.factors is None else self.factors.tolist(),
            'evaluations': self.evaluations,
            'path_check': self.path,
            'history': self.history,
            'wall_time': self.wall_time,
        }


def _listed(d: dict) -> dict:
    return {k: (_listed(v) if isinstance(v, dict) else np.asarray(v).tolist())
            for k, v in d.items()}


def _bounds(law: str) -> dict[str, tuple[float, float]]:
    """Return the node's range of each tuned gain, in configuration units (its ParamSpec)."""
    from .controller_specs import groups
    specs = {s.field_name: s for s in groups()[GROUP[law]]}
    out = {}
    for k in TUNED[law]:
        s = specs[k]
        lo = s.min if s.min is not None else 0.0
        hi = s.max if s.max is not None else math.inf
        out[k] = (s.to_field(float(lo)), s.to_field(float(hi)))
    return out


def tune(law: str, plant: PlantParams, uncertainties: Sequence[Uncertainty] | None = None,
         config: TuneConfig | None = None,
         progress: Callable[[str], None] | None = None) -> TuneResult:
    """Tune ``law``'s gains (:data:`TUNED`) on ``plant``, robustly over ``uncertainties``.

    Parameters
    ----------
    law : {"afsmc", "pid", "smc_sgn", "smc_sat", "adrc"}
    plant : PlantParams
        The cell's plant (the centre of the Monte Carlo set).
    uncertainties : sequence of Uncertainty, optional
        Default :func:`default_uncertainties` (10 %).
    config : TuneConfig, optional
    progress : callable, optional
        Called with one line per cost evaluation.

    Returns
    -------
    TuneResult
    """
    from scipy.optimize import minimize

    _check_law(law)
    cfg = config or TuneConfig()
    uncs = list(default_uncertainties() if uncertainties is None else uncertainties)
    t0 = time.perf_counter()
    plants, factors = draw_plants(plant, uncs, cfg.samples, cfg.seed)
    base = default_gains(law)
    kw = dict(seed=cfg.seed, quick=cfg.quick, chattering_weight=cfg.chattering_weight,
              dt=1.0 / cfg.rate, delay=cfg.delay)

    def say(msg):
        if progress:
            progress(msg)

    nominal = deadband = None
    before = evaluate(law, base, plants, **kw)
    cost_before = _aggregate(before['total'], cfg.quantile)
    say(f'tune {law}: {len(plants)} plants, defaults -> {cost_before:.4f} N')
    cost_dm = None
    with_model = None
    start_per, start_cost = before, cost_before
    if cfg.model in ('plant', 'auto'):
        pm, pd = plant_model(plant)
        with_model = evaluate(law, base, plants, nominal=pm, deadband=pd, **kw)
        cost_dm = _aggregate(with_model['total'], cfg.quantile)
        say(f"tune {law}: defaults with the plant's model -> {cost_dm:.4f} N")
        if cfg.model == 'plant' or cost_dm < cost_before:
            nominal, deadband = pm, pd
            start_per, start_cost = with_model, cost_dm
    names = TUNED[law]
    bounds = _bounds(law)

    history: list = []
    trials: list = []
    best = {'cost': start_cost, 'config': base, 'per': start_per}
    n = len(names)
    if cfg.quick:
        budget = {'maxfev': cfg.maxfev or 12}
        if cfg.maxiter:
            budget['maxiter'] = cfg.maxiter
    elif n == 3:
        budget = {'maxiter': cfg.maxiter or 60, 'xatol': 0.02, 'fatol': 1e-3}
        if cfg.maxfev:
            budget['maxfev'] = cfg.maxfev
    else:
        budget = {'maxfev': cfg.maxfev or 70}
        if cfg.maxiter:
            budget['maxiter'] = cfg.maxiter
    step = 0.5 if n == 3 else 0.3
    limit = budget.get('maxfev')

    def gains_of(z):
        out = {}
        for k, zi in zip(names, np.asarray(z, dtype=float), strict=True):
            lo, hi = bounds[k]
            out[k] = float(min(max(10.0 ** zi, lo), hi))
        return out

    def cost(z):
        g = gains_of(z)
        try:
            c = base.replace(**g)
        except ValueError:  # a combination the law refuses
            history.append({'gains': g, 'cost': math.inf})
            return 10.0 * DIVERGED
        per = evaluate(law, c, plants, nominal=nominal, deadband=deadband, **kw)
        value = _aggregate(per['total'], cfg.quantile)
        history.append({'gains': g, 'cost': value})
        trials.append((value, c, per))
        if value < best['cost']:
            best.update(cost=value, config=c, per=per)
        text = ' '.join(f'{k} {v:.4g}' for k, v in g.items())
        say(f'tune {law} [{len(history)}' + (f'/{limit}' if limit else '') +
            f'] {text} -> {value:.4f} N (best {best["cost"]:.4f} N, '
            f'{time.perf_counter() - t0:.0f} s)')
        return value

    z0 = np.log10([getattr(base, k) if getattr(base, k) > 0 else ZERO_START[k] for k in names])
    minimize(cost, z0, method='Nelder-Mead',
             options={**budget, 'initial_simplex': z0 + np.vstack([np.zeros(n), step * np.eye(n)])})
    # candidates better than the shipped defaults, best first (all with the chosen model)
    cands = sorted((t for t in trials if t[0] < cost_before), key=lambda t: t[0])
    if nominal is not None and cost_dm < cost_before:
        cands = sorted(cands + [(cost_dm, base, with_model)], key=lambda t: t[0])
    if cfg.model == 'plant':
        fallback = ((cost_dm, base, with_model), nominal, deadband)
    else:
        fallback = ((cost_before, base, before), None, None)
    chosen = (cands[0], nominal, deadband) if cands else fallback
    path_info = None
    if cfg.path_check and not cfg.quick and cands:
        p0 = path_tracking(law, base, plant, path_file=cfg.path_file,
                           seed=cfg.seed)['mean_abs_error']
        say(f'tune {law}: path check on the plant, defaults: mean|e| {p0:.4f} N along the path')
        path_info = {'defaults': p0, 'checked': [], 'kept': None}
        chosen = fallback
        for c in cands[:cfg.path_candidates]:
            pe = path_tracking(law, c[1], plant, path_file=cfg.path_file, nominal=nominal,
                               deadband=deadband, seed=cfg.seed)['mean_abs_error']
            ok = pe <= p0
            path_info['checked'].append({'gains': {k: float(getattr(c[1], k)) for k in names},
                                         'cost': c[0], 'path_mean_abs_error': pe, 'kept': ok})
            say(f'tune {law}: path check, candidate of cost {c[0]:.4f} N: mean|e| {pe:.4f} N '
                + ('kept' if ok else 'worse than the defaults along the path: rejected'))
            if ok:
                chosen = (c, nominal, deadband)
                path_info['kept'] = pe
                break
    (c_cost, c_cfg, c_per), c_nom, c_db = chosen
    return TuneResult(
        law=law, before=base, after=c_cfg, cost_before=cost_before,
        cost_after=c_cost, cost_defaults_model=cost_dm, per_plant_before=before,
        per_plant_after=c_per, nominal=c_nom, deadband=c_db,
        evaluations=len(history), history=history, improved=bool(c_cost < cost_before),
        wall_time=time.perf_counter() - t0, uncertainties=uncs, factors=factors, config=cfg,
        path=path_info)


# --------------------------------------------------------------------------- gains file
def gains_values(law: str, gains, nominal: NominalModel | None = None,
                 deadband: DeadbandConfig | None = None, fields: Sequence[str] | None = None):
    """List the controller node's parameters for a gain set: ``[(ParamSpec, value), ...]``.

    ``controller_type``, then the law's ``fields`` (default :data:`TUNED`) under its group
    (``afsmc.r1``, ``smc.c1``, ...), then ``nominal.*`` and ``valve.neutral_voltage`` /
    ``valve.band`` when given; values in the node's units (:meth:`ParamSpec.from_field`).
    """
    from .controller_specs import groups
    _check_law(law)
    g = groups()
    by = {k: {s.field_name: s for s in specs} for k, specs in g.items()}
    loop = by['loop']['controller_type']
    out = [(loop, law)]
    for k in (fields or TUNED[law]):
        s = by[GROUP[law]][k]
        out.append((s, s.from_field(getattr(gains, k))))
    if nominal is not None:
        for s in g['nominal']:
            out.append((s, s.from_field(getattr(nominal, s.field_name))))
    if deadband is not None:
        for k in ('neutral_voltage', 'band'):
            s = by['valve'][k]
            out.append((s, s.from_field(getattr(deadband, k))))
    return out


def render_gains(law: str, gains, nominal: NominalModel | None = None,
                 deadband: DeadbandConfig | None = None, header: str = '') -> str:
    """Text of a controller ``--params-file`` with these gains (keyed ``/**``, unit comments)."""
    from .tools.param_yaml import render
    specs = [dataclasses.replace(s, default=v, read_only=False)
             for s, v in gains_values(law, gains, nominal, deadband)]
    return render('controller', specs, header)


def write_gains(path, law: str, gains, nominal: NominalModel | None = None,
                deadband: DeadbandConfig | None = None, header: str = '') -> None:
    """Write :func:`render_gains` to ``path``."""
    text = render_gains(law, gains, nominal, deadband, header)
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(text)


def read_gains(path) -> dict:
    """Read a controller params file back into configurations, as the node maps them.

    Returns
    -------
    dict
        ``{"controller_type": str, "law": config of that law (class defaults for the fields the
        file leaves out), "nominal": NominalModel, "valve": DeadbandConfig, "values": {name:
        value}}``.

    Raises
    ------
    ValueError
        Not a ``/**`` (or ``controller``) ``ros__parameters`` file, or values the specs or the
        configurations refuse.
    """
    from flap_force_common.params import check_value

    from .controller_specs import CONFIGS, default_nominal, groups
    from .tools.param_yaml import load_flat
    try:
        values = load_flat(path, 'controller')
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f'{path}: not a controller parameter file ({exc})') from None
    g = groups()
    specs = {s.name: s for ss in g.values() for s in ss}
    for name, v in values.items():
        if name not in specs:
            raise ValueError(f'{path}: {name}: not a parameter of the controller node')
        reason = check_value(specs[name], v)
        if reason:
            raise ValueError(f'{path}: {name}: {reason}')
    law = values.get('controller_type', 'afsmc')
    key, extra = ('smc', {'switching': law[4:]}) if law.startswith('smc_') else (law, {})
    defaults = {k: {s.name: s.default for s in ss} for k, ss in g.items()}
    cfg = config_from_values(CONFIGS[key], {**defaults[key], **values}, g[key], **extra)
    nominal = config_from_values(NominalModel, {**defaults['nominal'], **values}, g['nominal'],
                                 base=default_nominal())
    valve = config_from_values(DeadbandConfig, {**defaults['valve'], **values}, g['valve'])
    return {'controller_type': law, 'law': cfg, 'nominal': nominal, 'valve': valve,
            'values': values}


# --------------------------------------------------------------------------- path check
def path_tracking(law: str, gains, plant: PlantParams, *, path_file: str = '',
                  nominal: NominalModel | None = None, deadband: DeadbandConfig | None = None,
                  seed: int = 0) -> dict:
    """Run ``law`` offline along a CNC path on one plant, as the cell demo does.

    :func:`flap_force_control.harness.simulate_path` (the setpoint generator's core at 200 Hz in
    path mode, held by the controller between messages, the contact curvature following the
    setpoint as in ``plant_sim``; the run starts touching at the path's first force, so the live
    loop's soft-touch approach is not part of it), with the node's default rate filter.

    Parameters
    ----------
    path_file : str
        Path CSV; ``''`` the sample blade section.
    seed : int
        Sensor-noise seed.

    Returns
    -------
    dict
        ``mean_abs_error``, ``rms_error``, ``max_abs_error`` of the sensor force against the
        setpoint along the path [N], ``safe_state_events`` and ``result`` (the
        :class:`~flap_force_control.harness.PathRunResult`).
    """
    from .harness import simulate_path
    res = simulate_path(law, gains, plant, setpoint_values={'path_file': path_file} if path_file
                        else None, seed=seed, nominal=nominal, deadband=deadband,
                        rate_filter=RateFilterConfig())
    m = res.metrics()
    return {'mean_abs_error': float(m.mean_abs_error), 'rms_error': float(m.rms_error),
            'max_abs_error': float(m.max_abs_error),
            'safe_state_events': int(res.safe_state_events), 'result': res}
