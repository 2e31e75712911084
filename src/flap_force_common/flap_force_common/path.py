"""Polishing path: CSV loading, smoothing-spline geometry, progress along the path.

ROS-free, numpy/scipy only. Inside this module everything is SI (m, m/s); the CSV
file is in mm and mm/min and is converted when it is read.

Path file (see docs/setpoints.md): a header line naming the columns, then one point
per line, comma separated. Columns ``x, y, z`` [mm] are required; ``nx, ny, nz``
(surface normal pointing out of the material toward the tool, any length > 0) and
``feed`` [mm/min] are optional. Lines whose first non-blank character is ``#`` and
blank lines are ignored. Every line, the last one too, ends with a line end: a file that
stops inside a line was cut (a copy or a CAM export interrupted) and is refused, since the
digits kept would be a well-formed but wrong number. Files larger than
:data:`MAX_PATH_BYTES` are refused before they are read. Any defect raises
:class:`PathFileError` naming the file, the 1-based line number and the reason.

Geometry. The points are fitted with a parametric smoothing spline (scipy
``splprep``, chord-length parameter ``u``). Arc length is the integral of
``|C'(u)|``. With tangent ``T`` and curvature vector
``k = (C'' - (C''.T) T) / |C'|^2`` (pointing to the centre of curvature) and the
surface normal ``n`` (toward the tool), the signed normal curvature along the path
and the signed radius are::

    kappa = -k . n,    R = 1 / kappa

so ``R > 0`` where the surface is convex (centre of curvature inside the material),
``R < 0`` where it is concave, and ``R = inf`` where ``|R|`` exceeds ``flat_radius``.

Without normals the path is taken as a curve in its best-fit plane (SVD) with unit
normal ``e3`` oriented to a positive z component (or, for a plane containing the z
axis, positive y, then positive x); the tool is on the *left* of the direction of
travel seen from ``+e3``: ``n = e3 x T``. Equivalently: a path running clockwise (seen
from +e3) around the material sees it as convex.
"""

from __future__ import annotations

import bisect
import math
import os
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splprep

__all__ = ['MAX_PATH_BYTES', 'PathFileError', 'PolishPath', 'ProgressTracker', 'MM',
           'MM_PER_MIN']

MM = 1e-3                 #: one millimetre [m]
MM_PER_MIN = 1e-3 / 60.0  #: one mm/min [m/s]

_REQUIRED = ('x', 'y', 'z')
_NORMAL = ('nx', 'ny', 'nz')
_ALLOWED = _REQUIRED + _NORMAL + ('feed',)
_MIN_POINTS = 4
_DUP_TOL = 1e-9  # m, consecutive points closer than this are duplicates
#: Largest path file accepted [bytes]: 16 MiB, about 500000 points; a blade section has
#: thousands. A 4.5 MB file of 150000 points took 3.4 s to load, so larger files would stall
#: the setpoint node for tens of seconds.
MAX_PATH_BYTES = 16 * 2 ** 20


def _short(text: str, limit: int = 60) -> str:
    """``repr`` of a file's field, cut to ``limit`` characters so that a refusal stays one line."""
    r = repr(text)
    return r if len(r) <= limit else f'{r[:limit]}... ({len(text)} characters)'


class PathFileError(ValueError):
    """A malformed path file.

    Parameters
    ----------
    filename : str
        File name as given.
    lineno : int
        1-based line number the problem was found on (0 if the file is unreadable).
    reason : str
        What is wrong.
    """

    def __init__(self, filename: str, lineno: int, reason: str):
        self.filename = str(filename)
        self.lineno = int(lineno)
        self.reason = reason
        super().__init__(f'{self.filename}:{self.lineno}: {reason}')


def _interp_vec(xq, x, Y):
    """Linear interpolation of the columns of ``Y`` (shape (M, k)) at ``xq``."""
    return np.stack([np.interp(xq, x, Y[:, j]) for j in range(Y.shape[1])], axis=-1)


class PolishPath:
    """A polishing path with smoothing-spline geometry (SI units).

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Contact points on the workpiece surface [m], N >= 4, no consecutive duplicates.
    normals : array_like, shape (N, 3), optional
        Surface normals toward the tool (any length > 0) [-]. Without them the
        best-fit-plane rule of the module docstring applies.
    feed : array_like, shape (N,), optional
        Feed speed at each point [m/s], > 0.
    smoothing : float
        RMS tolerance of the smoothing spline [m] (``splprep`` ``s = N smoothing^2``);
        0 interpolates.
    flat_radius : float
        Radii with ``|R|`` above this are reported as ``inf`` (flat) [m].
    degree : int
        Spline degree, 3 or 5.
    name : str
        Source name used in error messages.
    lines : array_like of int, optional
        Source line number of each point, for error messages.

    Raises
    ------
    ValueError
        :class:`PathFileError` when a point-level defect is found (with the line).
    """

    def __init__(self, points, normals=None, feed=None, *, smoothing: float = 1e-7,
                 flat_radius: float = 10.0, degree: int = 3, name: str = '<array>',
                 lines=None, subdivisions: int = 8):
        P = np.array(points, dtype=float)
        n_pts = P.shape[0] if P.ndim == 2 else 0
        self.name = name
        self._lines = (np.arange(1, n_pts + 1) if lines is None
                       else np.asarray(lines, dtype=int))
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f'{name}: points must have shape (N, 3), got {P.shape}')
        if not np.all(np.isfinite(P)):
            i = int(np.argwhere(~np.isfinite(P))[0, 0])
            self._fail(i, 'non-finite coordinate')
        if n_pts < _MIN_POINTS:
            self._fail(n_pts - 1 if n_pts else None,
                       f'too few points: {n_pts} (need at least {_MIN_POINTS})')
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        if np.any(seg < _DUP_TOL):
            i = int(np.argmax(seg < _DUP_TOL)) + 1
            self._fail(i, 'duplicate of the previous point')
        if not (smoothing >= 0 and math.isfinite(smoothing)):
            raise ValueError(f'smoothing must be >= 0, got {smoothing!r}')
        if not flat_radius > 0:
            raise ValueError(f'flat_radius must be > 0, got {flat_radius!r}')
        if degree not in (3, 5):
            raise ValueError(f'degree must be 3 or 5, got {degree!r}')
        self.points = P
        self.smoothing = float(smoothing)
        self.flat_radius = float(flat_radius)

        if feed is not None:
            v = np.array(feed, dtype=float).reshape(-1)
            if v.shape != (n_pts,):
                raise ValueError(f'{name}: feed must have one value per point')
            bad = ~(np.isfinite(v) & (v > 0))
            if np.any(bad):
                self._fail(int(np.argmax(bad)), 'non-positive or non-finite feed')
            self.feed = v
        else:
            self.feed = None

        if normals is not None:
            Nn = np.array(normals, dtype=float)
            if Nn.shape != P.shape:
                raise ValueError(f'{name}: normals must have shape {P.shape}, got {Nn.shape}')
            ln = np.linalg.norm(Nn, axis=1)
            bad = ~(np.isfinite(ln) & (ln > 0))
            if np.any(bad):
                self._fail(int(np.argmax(bad)), 'zero-length or non-finite normal')
            self.normals = Nn / ln[:, None]
        else:
            self.normals = None

        # ---- smoothing spline
        u = np.concatenate(([0.0], np.cumsum(seg)))
        k = min(degree, n_pts - 1)
        tck, _ = splprep(P.T, u=u, k=k, s=n_pts * self.smoothing ** 2)
        self._tck = tck
        nsub = int(subdivisions)
        ud = np.interp(np.arange((n_pts - 1) * nsub + 1) / nsub, np.arange(n_pts), u)
        self._u_data = u
        self._u = ud
        d1 = np.array(splev(ud, tck, der=1)).T
        d2 = np.array(splev(ud, tck, der=2)).T
        pos = np.array(splev(ud, tck)).T
        speed = np.linalg.norm(d1, axis=1)
        s = np.concatenate(([0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(ud))))
        T = d1 / speed[:, None]
        kv = (d2 - np.sum(d2 * T, axis=1)[:, None] * T) / speed[:, None] ** 2

        if self.normals is not None:
            n = _interp_vec(ud, u, self.normals)
            n = n - np.sum(n * T, axis=1)[:, None] * T
            ln = np.linalg.norm(n, axis=1)
            bad = ln < 0.1
            if np.any(bad):
                j = int(np.argmax(bad))
                i = int(np.clip(np.searchsorted(u, ud[j]), 0, n_pts - 1))
                self._fail(i, 'normal is (nearly) parallel to the path direction')
            n = n / ln[:, None]
            self.plane_normal = None
        else:
            e3 = self._plane_normal(P)
            n = np.cross(e3, T)
            n = n / np.linalg.norm(n, axis=1)[:, None]
            self.plane_normal = e3

        kappa = -np.sum(kv * n, axis=1)
        kappa[np.abs(kappa) * self.flat_radius < 1.0] = 0.0
        self._s = s
        self._s_list = s.tolist()
        self._pos = pos
        self._T = T
        self._n = n
        self._kappa = kappa
        self.s_data = np.interp(u, ud, s)  #: arc length at each input point [m]

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_csv(cls, filename, **kwargs) -> "PolishPath":
        """Load a path file (mm, mm/min) into a path (SI).

        Parameters
        ----------
        filename : str or path-like
            CSV path file (format in the module docstring).
        **kwargs
            Passed to :class:`PolishPath` (``smoothing``, ``flat_radius``, ``degree``).

        Raises
        ------
        PathFileError
            Naming file, 1-based line and reason.
        """
        fname = os.fspath(filename)
        try:
            size = os.path.getsize(fname)
            if size > MAX_PATH_BYTES:
                raise PathFileError(fname, 0, f'file too large: {size / 2 ** 20:.1f} MiB, at most '
                                    f'{MAX_PATH_BYTES / 2 ** 20:.0f} MiB (about 500000 points); '
                                    f'split the path or thin its points')
            with open(fname, 'r', encoding='utf-8') as fh:
                text = fh.read()
        except (OSError, UnicodeDecodeError) as exc:
            raise PathFileError(fname, 0, f'cannot read file: {exc}') from None
        if text and not text.endswith(('\n', '\r')):
            n = text.count('\n') + 1
            raise PathFileError(fname, n, 'the file ends inside this line (no line end after '
                                f'{text.splitlines()[-1][-20:]!r}): cut while it was written or '
                                'copied? If the file is complete, end it with a newline')
        header = None
        rows, lines = [], []
        last_line = 0
        for lineno, raw in enumerate(text.splitlines(), start=1):
            last_line = lineno
            line = raw.strip()
            if not line or line.startswith('#'):
                continue
            fields = [f.strip() for f in line.split(',')]
            if header is None:
                header = cls._parse_header(fname, lineno, fields)
                cols = header
                continue
            if len(fields) != len(cols):
                raise PathFileError(fname, lineno, f"wrong column count: expected "
                                    f"{len(cols)} values ({', '.join(cols)}), got {len(fields)}")
            vals = []
            for name, f in zip(cols, fields, strict=True):
                try:
                    v = float(f)
                except ValueError:
                    raise PathFileError(fname, lineno,
                                        f'non-numeric value {_short(f)} in column {name}') from None
                if math.isnan(v):
                    raise PathFileError(fname, lineno, f'NaN in column {name}')
                if math.isinf(v):
                    raise PathFileError(fname, lineno, f'infinite value in column {name}')
                vals.append(v)
            row = dict(zip(cols, vals, strict=True))
            if 'feed' in row and row['feed'] <= 0:
                raise PathFileError(fname, lineno, f"non-positive feed {row['feed']!r} mm/min")
            if 'nx' in row and math.hypot(row['nx'], row['ny'], row['nz']) == 0.0:
                raise PathFileError(fname, lineno, 'zero-length normal')
            if rows:
                prev = rows[-1]
                if math.dist((prev['x'], prev['y'], prev['z']),
                             (row['x'], row['y'], row['z'])) * MM < _DUP_TOL:
                    raise PathFileError(fname, lineno, f'duplicate consecutive point '
                                        f'(same as line {lines[-1]})')
            rows.append(row)
            lines.append(lineno)
        if header is None:
            raise PathFileError(fname, max(last_line, 1),
                                'missing header line (no columns named x, y, z)')
        if len(rows) < _MIN_POINTS:
            raise PathFileError(fname, max(last_line, 1), f'too few points: {len(rows)} '
                                f'(need at least {_MIN_POINTS})')
        P = np.array([[r['x'], r['y'], r['z']] for r in rows]) * MM
        Nn = (np.array([[r['nx'], r['ny'], r['nz']] for r in rows]) if 'nx' in header else None)
        feed = (np.array([r['feed'] for r in rows]) * MM_PER_MIN if 'feed' in header else None)
        return cls(P, Nn, feed, name=fname, lines=lines, **kwargs)

    @staticmethod
    def _parse_header(fname, lineno, fields):
        cols = [f.lower() for f in fields]
        numeric = True
        for f in fields:
            try:
                float(f)
            except ValueError:
                numeric = False
                break
        if numeric:
            raise PathFileError(fname, lineno, "missing header line: first line is data; "
                                "name the columns, e.g. 'x,y,z,nx,ny,nz,feed'")
        for c in cols:
            if c not in _ALLOWED:
                raise PathFileError(fname, lineno, f"unknown column {_short(c)} "
                                    f"(allowed: {', '.join(_ALLOWED)})")
        dup = sorted({c for c in cols if cols.count(c) > 1})
        if dup:
            raise PathFileError(fname, lineno, f"duplicate column(s) {', '.join(dup)}")
        missing = [c for c in _REQUIRED if c not in cols]
        if missing:
            raise PathFileError(fname, lineno,
                                f"missing header column(s) {', '.join(missing)}")
        have_n = [c for c in _NORMAL if c in cols]
        if have_n and len(have_n) != 3:
            raise PathFileError(fname, lineno, "normal columns need all of nx, ny, nz "
                                f"(got {', '.join(have_n)})")
        return cols

    def _fail(self, i, reason):
        if i is None or len(self._lines) == 0:
            line = 0
        else:
            line = int(self._lines[int(np.clip(i, 0, len(self._lines) - 1))])
        raise PathFileError(self.name, line, reason)

    @staticmethod
    def _plane_normal(P):
        c = P - P.mean(axis=0)
        _, sv, Vt = np.linalg.svd(c, full_matrices=False)
        e3 = Vt[2]
        for j in (2, 1, 0):
            if abs(e3[j]) > 1e-9:
                if e3[j] < 0:
                    e3 = -e3
                break
        return e3 / np.linalg.norm(e3)

    # ---------------------------------------------------------------- geometry
    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self._s[-1])

    @property
    def s_grid(self) -> np.ndarray:
        """Arc length of the internal dense samples [m] (read-only view)."""
        v = self._s.view()
        v.flags.writeable = False
        return v

    def _clip_s(self, s):
        if isinstance(s, float):
            return min(max(s, 0.0), self._s_list[-1])
        return np.clip(np.asarray(s, dtype=float), 0.0, self._s[-1])

    def curvature_at(self, s):
        """Signed normal curvature along the path, convex positive [1/m].

        Parameters
        ----------
        s : float or array_like
            Arc length [m], clipped to the path.
        """
        return _scalar(np.interp(self._clip_s(s), self._s, self._kappa))

    def radius_at(self, s):
        """Signed curvature radius [m]: > 0 convex, < 0 concave, ``inf`` flat.

        Parameters
        ----------
        s : float or array_like
            Arc length [m], clipped to the path.
        """
        if isinstance(s, float):
            k = float(np.interp(self._clip_s(s), self._s, self._kappa))
            return math.inf if abs(k) * self.flat_radius < 1.0 else 1.0 / k
        k = np.asarray(self.curvature_at(s), dtype=float)
        with np.errstate(divide='ignore'):
            R = np.where(np.abs(k) * self.flat_radius < 1.0, np.inf, 1.0 / k)
        return _scalar(R)

    def position_at(self, s):
        """Point on the smoothed path [m], shape (..., 3).

        Parameters
        ----------
        s : float or array_like
            Arc length [m], clipped to the path.
        """
        u = np.interp(self._clip_s(s), self._s, self._u)
        return np.moveaxis(np.array(splev(u, self._tck)), 0, -1)

    def normal_at(self, s):
        """Return the unit surface normal toward the tool, shape (..., 3).

        Parameters
        ----------
        s : float or array_like
            Arc length [m].
        """
        s = self._clip_s(s)
        n = np.moveaxis(np.array([np.interp(s, self._s, self._n[:, j]) for j in range(3)]), 0, -1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def feed_at(self, s, default=None):
        """Feed speed [m/s], linear in arc length between the points.

        Parameters
        ----------
        s : float or array_like
            Arc length [m].
        default : float, optional
            Feed used when the path has none [m/s].

        Raises
        ------
        ValueError
            If the path has no feed and no positive default is given.
        """
        if self.feed is None:
            if default is None or not default > 0:
                raise ValueError(f'{self.name}: path has no feed column; give a feed > 0')
            return _scalar(np.full(np.shape(s), float(default)))
        return _scalar(np.interp(self._clip_s(s), self.s_data, self.feed))

    def time_table(self, default_feed=None):
        """Time to reach each internal sample at the feed, ``t(s) = int ds / v(s)``.

        Parameters
        ----------
        default_feed : float, optional
            Feed where the path has none [m/s].

        Returns
        -------
        (s, t) : tuple of ndarray
            Arc length [m] and time from the start [s], both increasing.
        """
        v = np.asarray(self.feed_at(self._s, default_feed), dtype=float)
        w = 1.0 / v
        t = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(self._s))))
        return self._s.copy(), t

    def nearest(self, xyz, s_lo=0.0, s_hi=None, offset=0.0):
        """Nearest point of the path to a position, within an arc-length window.

        Parameters
        ----------
        xyz : array_like, shape (3,)
            Position [m].
        s_lo, s_hi : float
            Search window in arc length [m] (default the whole path).
        offset : float
            Search on the offset curve ``C(s) + offset n(s)`` instead [m] (e.g. the
            wheel-centre path for ``offset = R_b``).

        Returns
        -------
        (s, distance) : tuple of float
            Arc length of the nearest point [m] and its distance [m].
        """
        q = np.asarray(xyz, dtype=float).reshape(3)
        s_grid = self._s
        s_hi = float(s_grid[-1]) if s_hi is None else float(s_hi)
        last = len(s_grid) - 1
        i0 = max(bisect.bisect_right(self._s_list, s_lo) - 1, 0)
        i1 = min(bisect.bisect_left(self._s_list, s_hi), last)
        i1 = max(i1, min(i0 + 1, last))
        pts = self._pos[i0:i1 + 1]
        if offset:
            pts = pts + offset * self._n[i0:i1 + 1]
        diff = pts - q
        d2 = np.einsum('ij,ij->i', diff, diff)
        j = int(np.argmin(d2))
        best_s, best_d2 = self._s_list[i0 + j], float(d2[j])
        qx, qy, qz = q.tolist()
        # refine on the two neighbouring chords (plain floats: called at control rate)
        for a in (j - 1, j):
            if a < 0 or a + 1 > i1 - i0:
                continue
            x0, y0, z0 = pts[a].tolist()
            x1, y1, z1 = pts[a + 1].tolist()
            ex, ey, ez = x1 - x0, y1 - y0, z1 - z0
            L2 = ex * ex + ey * ey + ez * ez
            if L2 == 0.0:
                continue
            tt = ((qx - x0) * ex + (qy - y0) * ey + (qz - z0) * ez) / L2
            tt = 0.0 if tt < 0.0 else (1.0 if tt > 1.0 else tt)
            dx, dy, dz = x0 + tt * ex - qx, y0 + tt * ey - qy, z0 + tt * ez - qz
            dd = dx * dx + dy * dy + dz * dz
            if dd < best_d2:
                best_d2 = dd
                sa = self._s_list[i0 + a]
                best_s = sa + tt * (self._s_list[i0 + a + 1] - sa)
        best_s = min(max(best_s, s_lo), s_hi)
        return best_s, math.sqrt(best_d2)


def _scalar(x):
    x = np.asarray(x)
    return x[()] if x.ndim == 0 else x


@dataclass
class ProgressTracker:
    """Monotone progress along a path from measured positions (e.g. CNC X, Y, Z).

    Each update searches the nearest path point in ``[s, s + window]`` only, so the
    progress never goes backwards and advances at most ``window`` per update.

    Parameters
    ----------
    path : PolishPath
        The path.
    window : float
        Forward search window [m], > 0.
    offset : float
        Distance of the tracked point from the contact point along the surface
        normal [m]: 0 when the position is the contact point, ``R_b`` when it is
        the wheel centre.
    s : float
        Initial progress [m].
    """

    path: PolishPath
    window: float = 5e-3
    offset: float = 0.0
    s: float = 0.0
    distance: float = math.nan  #: distance of the last position from the path [m]

    def __post_init__(self):
        if not self.window > 0:
            raise ValueError(f'window must be > 0, got {self.window!r}')
        if not math.isfinite(self.offset):
            raise ValueError(f'offset must be finite, got {self.offset!r}')
        self.s = float(np.clip(self.s, 0.0, self.path.length))

    def update(self, xyz) -> float:
        """Advance the progress from a new position.

        Parameters
        ----------
        xyz : array_like, shape (3,)
            Measured position [m], of the contact point (or of the point ``offset``
            away along the normal).

        Returns
        -------
        float
            Arc length [m], never smaller than the previous one.
        """
        q = np.asarray(xyz, dtype=float).reshape(3)
        if not np.all(np.isfinite(q)):
            raise ValueError(f'position must be finite, got {q!r}')
        s_new, dist = self.path.nearest(q, self.s, min(self.s + self.window, self.path.length),
                                        offset=self.offset)
        self.s = max(self.s, s_new)
        self.distance = dist
        return self.s

    def reset(self, s: float = 0.0):
        """Restart the progress at ``s`` [m]."""
        self.s = float(np.clip(s, 0.0, self.path.length))
        self.distance = math.nan
