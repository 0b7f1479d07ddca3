"""The phase rule of thermal polarization (docs/conventions.md §16) in the physics layer.

Oracles: ``opaque_body_stokes`` (the model it generalises), Kirchhoff (``ε = 1 − R``),
the sign identity ``R_s ≥ R_p`` of any passive medium, the textbook normal-incidence
reflectance of a metal, and the worked example's numbers.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs import physics, polarimetry
from tpmvs.errors import InputError
from tpmvs.physics.phase import opaque_body_stokes_incident, polarized_radiance, predicted_aolp

RNG = np.random.default_rng(11)
ROOM = 296.15  # 23 °C
AL = complex(31.3, 104.1)


def B(T):
    return physics.band_radiance(T)


@pytest.mark.parametrize("eta", [1.5, 2.4, AL, complex(4.0, 0.5)])
def test_incident_form_equals_opaque_body_stokes_for_a_room(eta):
    theta = RNG.uniform(0, np.pi / 2, 50)
    T = RNG.uniform(260, 360, 50)
    ours = opaque_body_stokes_incident(theta, eta, T, B(ROOM))
    np.testing.assert_allclose(ours, physics.opaque_body_stokes(theta, eta, T, ROOM), rtol=1e-12)


def test_sign_of_the_polarization_is_the_sign_of_emission_minus_reflection():
    n = 400
    theta = RNG.uniform(0.05, np.pi / 2 - 0.01, n)
    etas = [RNG.uniform(1.05, 3.0, n), RNG.uniform(0.5, 40, n) + 1j * RNG.uniform(0.01, 120, n)]
    T = RNG.uniform(250, 400, n)
    L_in = B(RNG.uniform(250, 400, n))
    for eta in etas:
        # ε_p − ε_s = R_s − R_p ≥ 0 for every passive medium, metals included
        assert np.all(physics.fresnel_rs(theta, eta) >= physics.fresnel_rp(theta, eta))
        s1 = polarized_radiance(theta, eta, T, L_in)
        np.testing.assert_array_equal(np.sign(s1), np.sign(B(T) - L_in))
        # and the zero crossing does not depend on the angle or the material
        np.testing.assert_allclose(polarized_radiance(theta, eta, T, B(T)), 0, atol=1e-12)


def test_predicted_aolp_is_the_aolp_of_the_rotated_stokes():
    n = 200
    theta = RNG.uniform(0.2, 1.4, n)
    phi = RNG.uniform(0, np.pi, n)
    T = RNG.uniform(270, 340, n)
    L_in = B(RNG.uniform(270, 340, n))
    s = physics.rotate_stokes(opaque_body_stokes_incident(theta, 1.5, T, L_in), phi)
    d = np.mod(polarimetry.aolp(s) - predicted_aolp(phi, theta, 1.5, T, L_in), np.pi)
    assert np.minimum(d, np.pi - d).max() < 1e-9
    hot = B(T) > L_in
    np.testing.assert_allclose(predicted_aolp(phi, theta, 1.5, T, L_in)[hot], phi[hot])


def test_torch_in_torch_out_and_differentiable():
    theta = torch.tensor([0.5, 1.0], dtype=torch.float64, requires_grad=True)
    s = opaque_body_stokes_incident(theta, 1.5, torch.tensor([300.0, 280.0]), 51.76)
    assert isinstance(s, torch.Tensor) and s.shape == (2, 3)
    s[:, 1].sum().backward()
    assert torch.isfinite(theta.grad).all()
    a = predicted_aolp(
        torch.tensor([0.3, 0.3]), theta.detach(), 1.5, torch.tensor([300.0, 280.0]), 51.76
    )
    torch.testing.assert_close(a, torch.tensor([0.3, 0.3 + np.pi / 2]), rtol=0, atol=1e-6)


def test_bad_incident_radiance_is_named():
    with pytest.raises(InputError, match="L_incident"):
        polarized_radiance(0.5, 1.5, 300.0, -1.0)
    with pytest.raises(InputError, match="L_incident"):
        polarized_radiance(0.5, 1.5, 300.0, np.nan)


def test_worked_example_of_the_conventions_page():
    """docs/conventions.md §16: η 1.5, θ = 60°, 8–14 µm, a 23 °C room."""
    th = np.deg2rad(60.0)
    half = 0.5 * (physics.fresnel_rs(th, 1.5) - physics.fresnel_rp(th, 1.5))
    assert half == pytest.approx(0.08738, abs=1e-5)
    rows = {  # (T_obj, incident) -> (s0, s1) W m^-2 sr^-1
        (318.15, ROOM): (69.652, 1.716),
        (283.15, ROOM): (42.772, -0.863),
        (297.15, ROOM): (52.504, 0.071),
        (318.15, 333.15): (72.788, -1.357),
    }
    for (T, T_in), (s0, s1) in rows.items():
        s = opaque_body_stokes_incident(th, 1.5, T, B(T_in))
        assert s[0] == pytest.approx(s0, abs=1e-3) and s[1] == pytest.approx(s1, abs=1e-3)
        if T_in == ROOM:  # the room rows are opaque_body_stokes itself
            np.testing.assert_allclose(physics.opaque_body_stokes(th, 1.5, T, ROOM), s)
    assert polarized_radiance(th, 1.5, 333.15, B(333.15)) == pytest.approx(0, abs=1e-12)
    # aluminium at 10 µm: normal emissivity from the textbook metal reflectance
    n, k = AL.real, AL.imag
    r0 = ((n - 1) ** 2 + k**2) / ((n + 1) ** 2 + k**2)
    assert physics.fresnel_rs(0.0, AL) == pytest.approx(r0, rel=1e-12)
    assert 1 - r0 == pytest.approx(0.01054, abs=1e-5)
    assert physics.fresnel_rs(th, AL) == pytest.approx(0.99472, abs=1e-5)
    assert physics.fresnel_rp(th, AL) == pytest.approx(0.97904, abs=1e-5)
    s = opaque_body_stokes_incident(th, AL, 318.15, B(ROOM))
    assert s[1] == pytest.approx(0.154, abs=1e-3) and s[1] / s[0] == pytest.approx(
        0.00296, abs=1e-5
    )
