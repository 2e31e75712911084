"""Compiled (numba) RK4 kernels of the pneumatic plant.

The ``backend='numba'`` of :class:`~flap_force_sim.plant.PneumaticPlant`.

Importing this module imports numba (an optional dependency); :mod:`flap_force_sim.plant`
imports it only when a plant asks for the compiled backend. No equation is written here:
the kernels call the plain-float functions of :mod:`flap_force_sim.equations` (RK4 and
right-hand side) and :mod:`flap_force_sim.flow` (orifice laws), which numba compiles
(``register_jitable``), so they run the operations of the Python scalar path in the same
order. Compiled with ``cache=True``: the machine code is kept in numba's cache
(``__pycache__`` beside this file or the user-wide numba cache), so the compile cost,
about 30 s, is paid once per machine and source version. numba checks only this file for
changes; :func:`warm_up` also compares a hash of ``equations.py`` and ``flow.py`` with the
one the cache was built from and recompiles when they differ.

No coefficient is baked into the machine code: every per-plant coefficient lives in a
row of a float64 array ``C`` of shape ``(n, len(FIELDS))`` built by :func:`pack` from the
plant's coefficient object, so the run-time setters of the plant (curvature radius, tilt,
supply pressure, waviness, wear) only rebuild that array. The three disturbance flags
(supply ripple, waviness, wear) are arguments, as in the Python paths.

State layout: ``X`` of shape ``(6, n)`` (C order), rows in ``plant.STATE_NAMES`` order,
advanced in place.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings

import numpy as np
from numba import njit
from numba.core.errors import NumbaIRAssumptionWarning
from numba.extending import register_jitable

from .equations import FIELDS, contact_force, rhs, rk4
from .flow import pressure_ratio, tau_s

__all__ = ['FIELDS', 'pack', 'rk4_one', 'rk4_batch', 'run_profile_one', 'run_intervals_one',
           'contact_one', 'warm_up']

# the plain-float functions of the one source, compiled where the kernels call them and inlined
# at numba's IR level (as separate functions the calls and the coefficient-row views cost about
# 4x); numba's pedantic SSA check then warns about the inlined branches' variables, harmless
for _fn in (rk4, rhs, contact_force, tau_s, pressure_ratio):
    register_jitable(inline='always', error_model='numpy')(_fn)
warnings.filterwarnings('ignore', category=NumbaIRAssumptionWarning)


def pack(c, n: int) -> np.ndarray:
    """Coefficient matrix of a plant batch for the kernels.

    Parameters
    ----------
    c : plant._Coeffs
        Per-plant coefficient arrays (shape (n,)), with the current run-time settings.
    n : int
        Number of plants.

    Returns
    -------
    ndarray
        ``C``, float64 of shape ``(n, len(FIELDS))``, C order (one row per plant).
    """
    C = np.empty((n, len(FIELDS)))
    for j, name in enumerate(FIELDS):
        C[:, j] = getattr(c, name)
    return C


@njit(cache=True, inline='always', error_model='numpy')
def _rk4_plant(X, C, i, t, h, nsub, Scmd, ripple, wav, wear):
    """``nsub`` RK4 steps of ``h`` for column ``i`` of ``X`` in place; True if finite."""
    x0, x1, x2, x3, x4, x5 = rk4(C[i], X[0, i], X[1, i], X[2, i], X[3, i], X[4, i], X[5, i],
                                 t, h, nsub, Scmd, ripple, wav, wear)
    X[0, i] = x0
    X[1, i] = x1
    X[2, i] = x2
    X[3, i] = x3
    X[4, i] = x4
    X[5, i] = x5
    return (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)
            and math.isfinite(x3) and math.isfinite(x4) and math.isfinite(x5))


@njit(cache=True, error_model='numpy')
def rk4_one(X, C, t, h, nsub, Scmd, ripple, wav, wear):
    """Advance plant 0 of ``X`` (shape (6, n)) by ``nsub`` RK4 steps of ``h`` [s], in place.

    From ``t`` [s], holding the valve-area command ``Scmd`` [m^2].

    Returns True when the new state is finite.
    """
    return _rk4_plant(X, C, 0, t, h, nsub, Scmd, ripple, wav, wear)


@njit(cache=True, error_model='numpy')
def rk4_batch(X, C, t, h, nsub, Scmd, ripple, wav, wear):
    """Advance every plant of ``X`` (shape (6, n)) by ``nsub`` RK4 steps of ``h`` [s], in place.

    From ``t`` [s], plant ``i`` holding ``Scmd[i]`` [m^2]; one plant after another.

    Returns True when every new state is finite.
    """
    ok = True
    for i in range(X.shape[1]):
        if not _rk4_plant(X, C, i, t, h, nsub, Scmd[i], ripple, wav, wear):
            ok = False
    return ok


@njit(cache=True, inline='always', error_model='numpy')
def _substeps(X, T, dt_sim, lam_static, sig_over_fc0, a_bound0, stable_step, max_substeps):
    """RK4 sub-steps for an interval of ``T`` [s] of plant 0, as ``PneumaticPlant._nsub``.

    At most ``dt_sim`` each, more where the friction's stiffness ``lam`` (the static bound or
    the bristles' at the speed the interval can reach) needs it; -1 when that would take more
    than ``max_substeps`` (too stiff).
    """
    n0 = math.ceil(T / dt_sim * (1.0 - 1e-12))
    lam = sig_over_fc0 * (abs(X[3, 0]) + a_bound0 * T)
    if lam_static > lam:
        lam = lam_static
    if not lam * T < max_substeps * stable_step:
        return -1
    return max(1, n0, math.ceil(T * lam / stable_step))


@njit(cache=True, error_model='numpy')
def run_profile_one(X, C, t, k, fs, dt, Scmd, dt_sim, lam_static, sig_over_fc0, a_bound0,
                    stable_step, max_substeps, ripple, wav, wear, out_t, out_f, out_p):
    """Plant 0 of ``X`` through a whole command profile, as repeated ``PneumaticPlant.step``.

    Period ``j`` holds the valve-area command ``Scmd[j]`` [m^2] for ``dt`` [s]; the
    interval is cut at every sensor instant ``k / fs`` [s] within it, where the sensor-filter
    state (``X[5]``, force [N]) and the chamber pressure (``X[1]``, [Pa]) are stored in
    ``out_f``, ``out_p`` with their time in ``out_t``. Sub-steps, the sample-instant
    tolerance and the end-of-interval snap follow ``PneumaticPlant.step`` and
    ``PneumaticPlant._nsub`` operation by operation, so the result is the same to the bit.

    Returns
    -------
    (t, k, samples, status)
        Plant time [s] and sample counter after the profile, number of samples stored, and
        0 (finished), 1 (state became non-finite) or 2 (too stiff: more than
        ``max_substeps`` sub-steps needed); on 1 or 2 ``t`` is where the interval began.
    """
    m = 0
    tol = 1e-6 * min(dt, 1.0 / fs)
    for j in range(Scmd.shape[0]):
        u = Scmd[j]
        t_end = t + dt
        while True:
            ts = k / fs
            last = ts <= t_end + tol
            T = (ts - t) if last else (t_end - t)
            if (last and T > 1e-15) or (not last and T > tol):
                nsub = _substeps(X, T, dt_sim, lam_static, sig_over_fc0, a_bound0, stable_step,
                                 max_substeps)
                if nsub < 0:
                    return t, k, m, 2
                if not rk4_one(X, C, t, T / nsub, nsub, u, ripple, wav, wear):
                    return t, k, m, 1
            if not last:
                break
            t = ts
            out_t[m] = ts
            out_f[m] = X[5, 0]
            out_p[m] = X[1, 0]
            m += 1
            k += 1
            if abs(t_end - ts) <= tol:
                t_end = ts
                break
        t = t_end
    return t, k, m, 0


@njit(cache=True, error_model='numpy')
def run_intervals_one(X, C, t, h, Scmd, dt_sim, lam_static, sig_over_fc0, a_bound0,
                      stable_step, max_substeps, ripple, wav, wear, out_f, out_p):
    """Plant 0 of ``X`` through intervals of their own lengths, sampled at each interval's end.

    Interval ``j`` holds the valve-area command ``Scmd[j]`` [m^2] for ``h[j]`` [s] (> 0); at
    its end the sensor-filter state (``X[5]``, force [N]) and the chamber pressure
    (``X[1]``, [Pa]) are stored in ``out_f[j]``, ``out_p[j]``. Sub-steps as in
    :func:`run_profile_one` (at most ``dt_sim``, more where the friction is stiff). For the
    replay of a recording whose valve side ran irregular periods (``identify``).

    Returns
    -------
    (t, done, status)
        Plant time [s] after the last finished interval, number of intervals finished, and
        0 (finished), 1 (state became non-finite) or 2 (too stiff).
    """
    for j in range(Scmd.shape[0]):
        T = h[j]
        if T > 1e-15:
            nsub = _substeps(X, T, dt_sim, lam_static, sig_over_fc0, a_bound0, stable_step,
                             max_substeps)
            if nsub < 0:
                return t, j, 2
            if not rk4_one(X, C, t, T / nsub, nsub, Scmd[j], ripple, wav, wear):
                return t, j, 1
            t = t + T
        out_f[j] = X[5, 0]
        out_p[j] = X[1, 0]
    return t, Scmd.shape[0], 0


@njit(cache=True, error_model='numpy')
def contact_one(C, t, lx, v, wav, wear):
    """Damped contact force (>= 0) [N] of plant 0 at position ``lx`` [m], speed ``v`` [m/s]."""
    return contact_force(C[0], t, lx, v, wav, wear)


_warm = False
#: Compiled entry points (each has its own cache entry).
_KERNELS = ('rk4_one', 'rk4_batch', 'contact_one', 'run_profile_one', 'run_intervals_one')


def _sources_hash() -> str:
    """Hash of the sources the kernels are compiled from, other than this file."""
    from . import equations, flow
    h = hashlib.sha256()
    for mod in (equations, flow):
        with open(mod.__file__, 'rb') as f:
            h.update(f.read())
    return h.hexdigest()


def _recompile_if_sources_changed() -> None:
    """Drop numba's cached machine code when equations.py or flow.py changed since it was built.

    numba only sees changes of this file; a stamp file beside the cache holds the hash.
    """
    try:
        path = os.path.join(rk4_one._cache._cache_path, '_plant_numba.sources')
    except AttributeError:  # no cache locator (caching unavailable): nothing to invalidate
        return
    digest = _sources_hash()
    try:
        with open(path) as f:
            if f.read().strip() == digest:
                return
    except OSError:
        pass
    for name in _KERNELS:
        globals()[name]._cache.flush()
    try:
        with open(path, 'w') as f:
            f.write(digest + '\n')
    except OSError:
        pass


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now rather than at its first use.

    Called by :class:`~flap_force_sim.plant.PneumaticPlant` when it is built with the numba
    backend, so the cost (about 30 s on a fresh cache, 0.2-0.6 s from the cache) falls at
    construction and never inside a run; later calls return at once.
    """
    global _warm
    if _warm:
        return
    _recompile_if_sources_changed()
    C = np.ones((1, len(FIELDS)))
    X = np.ones((6, 1))
    rk4_one(X, C, 0.0, 1e-6, 1, 0.0, False, False, False)
    rk4_batch(X, C, 0.0, 1e-6, 1, np.zeros(1), False, False, False)
    contact_one(C, 0.0, 0.0, 0.0, False, False)
    out = np.zeros(2)
    run_profile_one(X, C, 0.0, 0, 1.0, 1e-6, np.zeros(1), 1e-6, 1.0, 1.0, 1.0, 2.5, 10,
                    False, False, False, out, out.copy(), out.copy())
    run_intervals_one(X, C, 0.0, np.full(1, 1e-6), np.zeros(1), 1e-6, 1.0, 1.0, 1.0, 2.5, 10,
                      False, False, False, out, out.copy())
    _warm = True
