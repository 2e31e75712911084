"""The curvature the wheel feels over its Hertz contact patch (ROS-free).

Must hold: a constant or linear curvature is unchanged by the patch (the Hertz weights are
symmetric); a jump of the curvature is felt as a ramp across the patch, half-way at the jump; a
zero half-width is the point contact; the path's ends are clipped as the path's own lookups are;
bad arrays are refused with a reason. With the contact model, the half-width is the model's own
``sqrt(R_bg d)`` and no contact gives the point curvature. On the sample blade path the patch turns
the leading edge's jump into a change over millimetres.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flap_force_sim.contact import ContactModel
from flap_force_sim.contact_patch import ContactPatch, patch_radius

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_PATH = ROOT / 'src/flap_force_control/paths/blade_section.csv'
S = np.linspace(0.0, 0.02, 2001)          # 20 mm every 0.01 mm


@pytest.mark.parametrize('a', [0.0, 1e-4, 1e-3, 3e-3])
def test_constant_and_linear_curvature_pass_unchanged(a):
    const = ContactPatch(S, np.full_like(S, 50.0))
    np.testing.assert_allclose(const.curvature(0.01, a), 50.0, rtol=1e-12)
    lin = ContactPatch(S, 100.0 + 5000.0 * S)
    np.testing.assert_allclose(lin.curvature(0.01, a), 100.0 + 5000.0 * 0.01, rtol=1e-9)


def test_a_jump_is_felt_across_the_patch():
    kappa = np.where(S < 0.01, 200.0, -80.0)   # 5 mm convex to 12.5 mm concave at 10 mm
    p = ContactPatch(S, kappa)
    a = 1e-3
    assert p.curvature(0.01 - 1.01 * a, a) == pytest.approx(200.0)
    assert p.curvature(0.01 + 1.01 * a, a) == pytest.approx(-80.0)
    np.testing.assert_allclose(p.curvature(0.01, a), 60.0, atol=10.0)  # half-way, within a node
    ks = [p.curvature(s, a) for s in np.linspace(0.01 - a, 0.01 + a, 21)]
    assert np.all(np.diff(ks) <= 1e-9), ks                           # a monotone ramp
    assert p.curvature(0.01 + 1e-5, 0.0) == -80.0                    # the point contact jumps
    assert p.radius(0.01 - 2 * a, a) == pytest.approx(5e-3)
    assert p.radius(0.01 + 2 * a, a) == pytest.approx(-12.5e-3)


def test_ends_are_clipped_and_flat_is_inf():
    p = ContactPatch(S, np.where(S < 0.001, 300.0, 0.0))
    assert p.curvature(-1.0, 0.0) == 300.0 and p.curvature(5.0, 2e-3) == 0.0
    assert math.isinf(p.radius(0.015, 1e-3))
    assert p.curvature(0.0, 1e-3) == pytest.approx(300.0, rel=1e-3)   # clipped at the start


@pytest.mark.parametrize('s, kappa, kw, match', [
    ([0.0], [1.0], {}, 'length >= 2'),
    ([0.0, 1.0], [1.0], {}, 'one length'),
    ([0.0, 0.0], [1.0, 1.0], {}, 'strictly increasing'),
    ([0.0, 1.0], [1.0, math.nan], {}, 'finite'),
    ([0.0, 1.0], [1.0, 1.0], {'flat_radius': 0.0}, 'flat_radius'),
    ([0.0, 1.0], [1.0, 1.0], {'n_points': 4}, 'n_points'),
])
def test_bad_profiles_are_refused(s, kappa, kw, match):
    with pytest.raises(ValueError, match=match):
        ContactPatch(s, kappa, **kw)


def test_patch_radius_takes_the_models_half_width():
    model = ContactModel()
    p = ContactPatch(S, np.full_like(S, 1.0 / 0.037))       # 37 mm convex
    r, a = patch_radius(p, 0.01, model, -1e-4)              # clear of the surface
    assert a == 0.0 and r == pytest.approx(0.037)
    d60 = float(model.deformation(60.0, 0.037))
    r, a = patch_radius(p, 0.01, model, d60, iterations=30)
    assert a == pytest.approx(float(model.contact_radius(d60, 0.037)))
    assert 0.5e-3 < a < 5e-3, a                              # millimetres, the model's own
    assert r == pytest.approx(0.037)


def test_the_sample_leading_edge_changes_over_millimetres_not_a_point():
    from flap_force_common.path import PolishPath

    path = PolishPath.from_csv(SAMPLE_PATH)
    p = ContactPatch.from_path(path)
    model = ContactModel()
    s = np.arange(0.0, path.length, 1e-5)
    k_point = np.asarray(path.curvature_at(s))
    a = float(model.contact_radius(model.deformation(10.0, 5e-3), 5e-3))   # the edge's 10 N
    k_patch = np.array([p.curvature(x, a) for x in s])
    step_point = np.max(np.abs(np.diff(k_point)))
    step_patch = np.max(np.abs(np.diff(k_patch)))
    print(f'half-width {a * 1e3:.2f} mm at 10 N on a 5 mm radius; largest curvature change per '
          f'0.01 mm: point {step_point:.1f} 1/m, patch {step_patch:.1f} 1/m')
    assert step_patch < 0.2 * step_point


@pytest.mark.parametrize('d, r', [(3e-4, 5e-3), (6e-4, -26e-3), (1e-4, math.inf), (2e-4, -9e-3),
                                  (5e-4, 0.5e-3)])
def test_the_scalar_forms_agree_with_the_contact_model(d, r):
    """patch_radius's own arithmetic is the model's contact_radius and clip_radius."""
    model = ContactModel()
    p = ContactPatch(S, np.full_like(S, 0.0 if math.isinf(r) else 1.0 / r))
    got, a = patch_radius(p, 0.01, model, d, iterations=60)
    want_r = float(model.clip_radius(r))
    assert got == pytest.approx(want_r, rel=1e-9) if math.isfinite(want_r) else math.isinf(got)
    assert a == pytest.approx(float(model.contact_radius(d, want_r)), rel=1e-9)
