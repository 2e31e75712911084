"""Compiled (numba) RK4 kernels of the pneumatic plant: the ``backend='numba'`` of
:class:`~flap_force_sim.plant.PneumaticPlant`.

Importing this module imports numba (an optional dependency); :mod:`flap_force_sim.plant`
imports it only when a plant asks for the compiled backend. The equations and their
operation order are those of the scalar Python kernel (``plant._SCALAR_RHS``), written
once as :func:`_rk4_plant` and compiled with ``cache=True`` (the machine code is kept in
numba's cache, ``__pycache__`` beside this file or the user-wide numba cache, so the
compile cost, about 10 s, is paid once per machine and source version).

No coefficient is baked into the machine code: every per-plant coefficient lives in a
row of a float64 array ``C`` of shape ``(n, len(FIELDS))`` built by :func:`pack` from the
plant's coefficient object, so the run-time setters of the plant (curvature radius, tilt,
supply pressure, waviness, wear) only rebuild that array. The three disturbance flags
(supply ripple, waviness, wear) are arguments, as in the Python paths.

State layout: ``X`` of shape ``(6, n)`` (C order), rows in ``plant.STATE_NAMES`` order,
advanced in place.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .flow import R_LAMINAR

__all__ = ["FIELDS", "pack", "rk4_one", "rk4_batch", "run_profile_one", "contact_one", "warm_up"]

#: Names of the coefficient columns of ``C`` (attributes of ``plant._Coeffs``), in order.
FIELDS = ("itv", "dsq", "xi1", "xi2", "rc", "ik", "lam_slope", "npSq", "nRT", "Sq", "Vw",
          "rho1", "P1", "im", "Fc", "dF", "ivs2", "s0", "s1", "s2", "krs", "Frs0", "kst",
          "cst", "L", "lsurf", "Cz", "cd", "mt", "its", "gcos", "Fg", "Ps0", "Psa", "ws",
          "wav_A", "wav_w", "wav_phi", "wear_rate", "wear_c")

# column index of each coefficient (compile-time constants of the kernels)
_ITV = 0
_DSQ = 1
_XI1 = 2
_XI2 = 3
_RC = 4
_IK = 5
_LAM_SLOPE = 6
_NPSQ = 7
_NRT = 8
_SQ = 9
_VW = 10
_RHO1 = 11
_P1 = 12
_IM = 13
_FC = 14
_DF = 15
_IVS2 = 16
_S0 = 17
_S1 = 18
_S2 = 19
_KRS = 20
_FRS0 = 21
_KST = 22
_CST = 23
_L = 24
_LSURF = 25
_CZ = 26
_CD = 27
_MT = 28
_ITS = 29
_GCOS = 30
_FG = 31
_PS0 = 32
_PSA = 33
_WS = 34
_WAV_A = 35
_WAV_W = 36
_WAV_PHI = 37
_WEAR_RATE = 38
_WEAR_C = 39

_RL = float(R_LAMINAR)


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


@njit(cache=True, inline="always", error_model="numpy")
def _rhs(C, i, tt, Sv, P, l, v, z, ripple, wav, wear):
    """Right-hand side of plant ``i`` (returns dP, a, dz, Fc): ``plant._SCALAR_RHS``."""
    if ripple:
        Ps = C[i, _PS0] + C[i, _PSA] * math.sin(C[i, _WS] * tt)
    else:
        Ps = C[i, _PS0]
    P1 = C[i, _P1]
    if Sv > 0.0:
        if P < Ps:
            up = Ps; r = P / Ps; sg = 1.0
        else:
            up = P; r = Ps / P; sg = -1.0
    elif Sv < 0.0:
        if P > P1:
            up = P; r = P1 / P; sg = 1.0
        else:
            up = P1; r = P / P1; sg = -1.0
    else:
        up = 0.0; r = 0.0; sg = 0.0
    if r <= C[i, _RC]:
        tau = C[i, _XI1]
    elif r <= _RL:
        ar = r ** C[i, _IK]
        tau = C[i, _XI2] * math.sqrt(ar * ar - r * ar)
    else:
        tau = C[i, _LAM_SLOPE] * (1.0 - r)
    md = sg * C[i, _DSQ] * Sv * up * tau - C[i, _RHO1] * (P - P1)
    Sq = C[i, _SQ]
    dP = (C[i, _NRT] * md - C[i, _NPSQ] * P * v) / (C[i, _VW] + Sq * l)
    lc = C[i, _LSURF]
    rate = 0.0
    if wav:
        wA = C[i, _WAV_A]
        ww = C[i, _WAV_W]
        ph = ww * tt + C[i, _WAV_PHI]
        lc += wA * math.sin(ph)
        rate = wA * ww * math.cos(ph)
    if wear:
        wr = C[i, _WEAR_RATE]
        lc += C[i, _WEAR_C] + wr * tt
        rate += wr
    d = l - lc
    if d > 0.0:
        sd = math.sqrt(d)
        Fc = C[i, _CZ] * d * sd + C[i, _CD] * math.sqrt(sd) * (v - rate)
        if Fc < 0.0:
            Fc = 0.0
    else:
        Fc = 0.0
    e = math.exp(-v * v * C[i, _IVS2])
    s0 = C[i, _S0]
    dz = v - s0 * abs(v) * z / (C[i, _FC] + C[i, _DF] * e)
    F = Sq * (P - P1) - (s0 * z + C[i, _S1] * e * dz + C[i, _S2] * v) - Fc + C[i, _FG] \
        - (C[i, _FRS0] + C[i, _KRS] * l)
    if l < 0.0:
        Fst = -C[i, _KST] * l - C[i, _CST] * v
        if Fst > 0.0:
            F += Fst
    elif l > C[i, _L]:
        Fst = C[i, _KST] * (l - C[i, _L]) + C[i, _CST] * v
        if Fst > 0.0:
            F -= Fst
    a = F * C[i, _IM]
    return dP, a, dz, Fc


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_plant(X, C, i, t, h, nsub, Scmd, ripple, wav, wear):
    """``nsub`` RK4 steps of ``h`` for column ``i`` of ``X`` in place; True if finite."""
    x0 = X[0, i]; x1 = X[1, i]; x2 = X[2, i]; x3 = X[3, i]; x4 = X[4, i]; x5 = X[5, i]
    itv = C[i, _ITV]; mt = C[i, _MT]; its = C[i, _ITS]; gcos = C[i, _GCOS]
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(nsub):
        ti = t + k * h
        tm = ti + hh
        # stage 1
        dP, a, dz, Fc = _rhs(C, i, ti, x0, x1, x2, x3, x4, ripple, wav, wear)
        a0 = (Scmd - x0) * itv; a1 = dP; a2 = x3; a3 = a; a4 = dz
        a5 = (Fc + mt * (a - gcos) - x5) * its
        # stage 2
        Sv = x0 + hh * a0; P = x1 + hh * a1; l = x2 + hh * a2; v = x3 + hh * a3
        z = x4 + hh * a4; Fs = x5 + hh * a5
        dP, a, dz, Fc = _rhs(C, i, tm, Sv, P, l, v, z, ripple, wav, wear)
        b0 = (Scmd - Sv) * itv; b1 = dP; b2 = v; b3 = a; b4 = dz
        b5 = (Fc + mt * (a - gcos) - Fs) * its
        # stage 3
        Sv = x0 + hh * b0; P = x1 + hh * b1; l = x2 + hh * b2; v = x3 + hh * b3
        z = x4 + hh * b4; Fs = x5 + hh * b5
        dP, a, dz, Fc = _rhs(C, i, tm, Sv, P, l, v, z, ripple, wav, wear)
        c0 = (Scmd - Sv) * itv; c1 = dP; c2 = v; c3 = a; c4 = dz
        c5 = (Fc + mt * (a - gcos) - Fs) * its
        # stage 4
        Sv = x0 + h * c0; P = x1 + h * c1; l = x2 + h * c2; v = x3 + h * c3
        z = x4 + h * c4; Fs = x5 + h * c5
        dP, a, dz, Fc = _rhs(C, i, ti + h, Sv, P, l, v, z, ripple, wav, wear)
        d0 = (Scmd - Sv) * itv; d1 = dP; d2 = v; d3 = a; d4 = dz
        d5 = (Fc + mt * (a - gcos) - Fs) * its
        x0 += h6 * (a0 + 2.0 * (b0 + c0) + d0)
        x1 += h6 * (a1 + 2.0 * (b1 + c1) + d1)
        x2 += h6 * (a2 + 2.0 * (b2 + c2) + d2)
        x3 += h6 * (a3 + 2.0 * (b3 + c3) + d3)
        x4 += h6 * (a4 + 2.0 * (b4 + c4) + d4)
        x5 += h6 * (a5 + 2.0 * (b5 + c5) + d5)
    X[0, i] = x0; X[1, i] = x1; X[2, i] = x2; X[3, i] = x3; X[4, i] = x4; X[5, i] = x5
    return (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)
            and math.isfinite(x3) and math.isfinite(x4) and math.isfinite(x5))


@njit(cache=True, error_model="numpy")
def rk4_one(X, C, t, h, nsub, Scmd, ripple, wav, wear):
    """Advance plant 0 of ``X`` (shape (6, n)) by ``nsub`` RK4 steps of ``h`` [s] from
    ``t`` [s] holding the valve-area command ``Scmd`` [m^2]; in place.

    Returns True when the new state is finite.
    """
    return _rk4_plant(X, C, 0, t, h, nsub, Scmd, ripple, wav, wear)


@njit(cache=True, error_model="numpy")
def rk4_batch(X, C, t, h, nsub, Scmd, ripple, wav, wear):
    """Advance every plant of ``X`` (shape (6, n)) by ``nsub`` RK4 steps of ``h`` [s] from
    ``t`` [s], plant ``i`` holding ``Scmd[i]`` [m^2]; in place, one plant after another.

    Returns True when every new state is finite.
    """
    ok = True
    for i in range(X.shape[1]):
        if not _rk4_plant(X, C, i, t, h, nsub, Scmd[i], ripple, wav, wear):
            ok = False
    return ok


@njit(cache=True, error_model="numpy")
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
                n0 = math.ceil(T / dt_sim * (1.0 - 1e-12))
                lam = sig_over_fc0 * (abs(X[3, 0]) + a_bound0 * T)
                if lam_static > lam:
                    lam = lam_static
                if not lam * T < max_substeps * stable_step:
                    return t, k, m, 2
                nsub = max(1, n0, math.ceil(T * lam / stable_step))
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


@njit(cache=True, error_model="numpy")
def contact_one(C, t, l, v, wav, wear):
    """Damped contact force (>= 0) [N] of plant 0 at position ``l`` [m], speed ``v`` [m/s]."""
    lc = C[0, _LSURF]
    rate = 0.0
    if wav:
        wA = C[0, _WAV_A]
        ww = C[0, _WAV_W]
        ph = ww * t + C[0, _WAV_PHI]
        lc += wA * math.sin(ph)
        rate = wA * ww * math.cos(ph)
    if wear:
        wr = C[0, _WEAR_RATE]
        lc += C[0, _WEAR_C] + wr * t
        rate += wr
    d = l - lc
    if d <= 0.0:
        return 0.0
    sd = math.sqrt(d)
    Fc = C[0, _CZ] * d * sd + C[0, _CD] * math.sqrt(sd) * (v - rate)
    return Fc if Fc > 0.0 else 0.0


_warm = False


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now rather than at its first use.

    Called by :class:`~flap_force_sim.plant.PneumaticPlant` when it is built with the numba
    backend, so the cost (about 10 s on a fresh cache, 0.2-0.5 s from the cache) falls at
    construction and never inside a run; later calls return at once.
    """
    global _warm
    if _warm:
        return
    C = np.ones((1, len(FIELDS)))
    X = np.ones((6, 1))
    rk4_one(X, C, 0.0, 1e-6, 1, 0.0, False, False, False)
    rk4_batch(X, C, 0.0, 1e-6, 1, np.zeros(1), False, False, False)
    contact_one(C, 0.0, 0.0, 0.0, False, False)
    out = np.zeros(2)
    run_profile_one(X, C, 0.0, 0, 1.0, 1e-6, np.zeros(1), 1e-6, 1.0, 1.0, 1.0, 2.5, 10,
                    False, False, False, out, out.copy(), out.copy())
    _warm = True
