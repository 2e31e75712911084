"""The workpiece curvature the wheel feels: averaged over its Hertz contact patch (ROS-free).

The contact model (:mod:`flap_force_sim.contact`) takes one workpiece radius ``R_jq`` at the
contact point. Along a blade path that is a point curvature, inconsistent with the model's own
contact: its half-width ``a = sqrt(R_bg d)`` is about 1.8 mm at 60 N and 1 mm at 10 N, while the
sample blade's leading edge turns from a 5.5 mm convex radius to a 13 mm concave one within
0.02 mm of path. Taken at a point, such a change throws the contact stiffness by 2.5-3.7x within
one setpoint period, faster than any valve can follow (docs/controllers.md, "Along the blade
path"). A wheel presses on the whole patch; its force balance sees the curvature over it.

:class:`ContactPatch` holds the path's signed curvature ``kappa(s)`` [1/m] on a fine grid and
returns the curvature felt at arc length ``s`` with half-width ``a``, the mean of ``kappa`` weighted
by the Hertz pressure distribution::

    kappa_eff(s, a) = int_{-a}^{a} w(x) kappa(s + x) dx / int_{-a}^{a} w(x) dx,
    w(x) = sqrt(1 - (x / a)^2)

(``a`` <= 0: ``kappa(s)``, the point contact). The path is clipped at its ends, as the path's own
lookups are. :func:`patch_radius` closes the loop with the contact model: ``a`` from the present
interference ``d`` and the radius felt over ``a``, a damped fixed-point iteration.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['ContactPatch', 'patch_radius', 'felt_radius', 'PATCH_CHOICES']

#: Values of plant_sim's ``contact_patch``: the curvature at the contact point, or over the patch.
PATCH_CHOICES = ('point', 'hertz')
#: Concave radii are clipped to at least this multiple of the wheel radius
#: (:meth:`flap_force_sim.contact.ContactModel.clip_radius`'s default).
CONCAVE_RATIO = 1.25


class ContactPatch:
    """Curvature along a path, averaged over a contact patch.

    Parameters
    ----------
    s : array_like, shape (N,)
        Arc length of the samples, strictly increasing [m].
    kappa : array_like, shape (N,)
        Signed normal curvature there, convex positive [1/m].
    flat_radius : float
        Radii larger in magnitude than this count as flat [m] (as the path's own).
    n_points : int
        Quadrature points across the patch (odd, >= 3).

    Raises
    ------
    ValueError
        Arrays of other shapes or not finite, ``s`` not increasing, a bad ``flat_radius`` or
        ``n_points``.
    """

    def __init__(self, s, kappa, flat_radius: float = 10.0, n_points: int = 41):
        s = np.asarray(s, dtype=float)
        kappa = np.asarray(kappa, dtype=float)
        if s.ndim != 1 or s.shape != kappa.shape or s.size < 2:
            raise ValueError(f's and kappa must be 1-D of one length >= 2, got {s.shape} and '
                             f'{kappa.shape}')
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(kappa))):
            raise ValueError('s and kappa must be finite')
        if not np.all(np.diff(s) > 0.0):
            raise ValueError('s must be strictly increasing')
        if not (math.isfinite(flat_radius) and flat_radius > 0.0):
            raise ValueError(f'flat_radius must be > 0 and finite, got {flat_radius!r} m')
        if not (int(n_points) == n_points and n_points >= 3 and n_points % 2 == 1):
            raise ValueError(f'n_points must be an odd integer >= 3, got {n_points!r}')
        self.s = s
        self.kappa = kappa
        self.flat_radius = float(flat_radius)
        # Gauss-Chebyshev of the second kind: nodes and weights of int sqrt(1 - u^2) f(u) du
        k = np.arange(1, int(n_points) + 1)
        theta = k * np.pi / (n_points + 1)
        self._u = np.cos(theta)
        w = np.sin(theta) ** 2
        self._w = w / w.sum()

    @classmethod
    def from_path(cls, path, ds: float = 2e-5, **kwargs) -> 'ContactPatch':
        """Sample a :class:`flap_force_common.path.PolishPath` every ``ds`` [m] (0.02 mm)."""
        if not (math.isfinite(ds) and ds > 0.0):
            raise ValueError(f'ds must be > 0, got {ds!r} m')
        n = max(int(math.ceil(path.length / ds)) + 1, 2)
        s = np.linspace(0.0, path.length, n)
        kwargs.setdefault('flat_radius', path.flat_radius)
        return cls(s, np.asarray(path.curvature_at(s), dtype=float), **kwargs)

    @property
    def length(self) -> float:
        """Arc length covered [m]."""
        return float(self.s[-1] - self.s[0])

    def curvature(self, s: float, a: float) -> float:
        """Curvature felt at arc length ``s`` [m] with patch half-width ``a`` [m] [1/m]."""
        s = min(max(float(s), self.s[0]), self.s[-1])
        if not a > 0.0:
            return float(np.interp(s, self.s, self.kappa))
        # np.interp holds the end values outside the grid: the path clipped at its ends
        return float(np.dot(self._w, np.interp(s + a * self._u, self.s, self.kappa)))

    def radius(self, s: float, a: float) -> float:
        """Signed radius felt [m]: > 0 convex, < 0 concave, ``inf`` flat (``flat_radius``)."""
        k = self.curvature(s, a)
        return math.inf if abs(k) * self.flat_radius < 1.0 else 1.0 / k


def patch_radius(patch: ContactPatch, s: float, model, deformation: float,
                 half_width: float = 0.0, iterations: int = 8) -> tuple[float, float]:
    """Return the radius felt at ``s`` and the patch half-width: ``(R [m], a [m])``.

    The half-width depends on the radius felt (``a = sqrt(R_bg d)``, ``R_bg`` from the wheel and
    that radius) and the radius on the half-width (:meth:`ContactPatch.radius`). Near a sharp
    feature the plain fixed-point step ``a -> a(R(a))`` can cycle (a 0.5 mm nose entering and
    leaving a 2.7 mm patch flips the mean between convex and concave on the sample blade), so it
    is damped: ``a <- (a + a(R(a))) / 2``, ``iterations`` times from ``half_width`` (the previous
    call's, which keeps ``a`` continuous along the run).

    Parameters
    ----------
    patch : ContactPatch
    s : float
        Arc length of the contact point [m].
    model : flap_force_sim.contact.ContactModel
        The wheel's contact model (``contact_radius``, ``clip_radius``).
    deformation : float
        Interference of wheel and surface now [m] (<= 0: no contact, the point curvature).
    half_width : float
        Start of the iteration [m], the previous call's ``a``.
    iterations : int
        Damped fixed-point steps (>= 0).

    Returns
    -------
    tuple of float
        The radius, clipped to what the contact model takes (``clip_radius``), and ``a``.
    """
    # scalar forms of model.clip_radius (default ratio) and model.contact_radius: the numpy
    # ones cost 60 % of the call (cProfile); tests/test_contact_patch.py checks they agree
    r_b = float(model.params.R_wheel)
    lim = CONCAVE_RATIO * r_b

    def clip(r):
        return -lim if r < 0.0 and -r < lim else r

    d = max(float(deformation), 0.0)
    if d == 0.0:
        return clip(patch.radius(s, 0.0)), 0.0
    a = max(float(half_width), 0.0)
    for _ in range(int(iterations)):
        r = clip(patch.radius(s, a))
        a = 0.5 * (a + math.sqrt(d / (1.0 / r_b + 1.0 / r)))    # 1/inf = 0
    return clip(patch.radius(s, a)), a


def felt_radius(patch: ContactPatch, s: float, model, deformation: float, half_width: float,
                mode: str) -> tuple[float, float]:
    """Return the radius the contact feels at ``s`` and the half-width, for ``contact_patch``.

    ``mode`` ``'hertz'``: :func:`patch_radius` (from ``half_width``, the previous call's);
    ``'point'``: the path's radius at ``s``, clipped as the contact model takes it, and 0.
    What plant_sim and virtual_io both take at each setpoint's arc length.
    """
    if mode == 'hertz':
        return patch_radius(patch, s, model, deformation, half_width)
    return model.clip_radius(patch.radius(s, 0.0)), 0.0
