"""Planck, Fresnel and emission physics against closed forms and identities."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import integrate, optimize

from tpmvs.errors import InputError
from tpmvs.physics import (
    band_radiance,
    band_radiance_dT,
    brewster_angle,
    emission_dolp,
    emission_zenith_from_dolp,
    fresnel_amplitudes,
    fresnel_rp,
    fresnel_rs,
    fresnel_tp,
    fresnel_ts,
    opaque_body_stokes,
    planck_radiance,
    rotate_stokes,
    snell,
)
from tpmvs.polarimetry import aolp, dolp

SIGMA = 5.670374419e-8  # Stefan–Boltzmann, W m^-2 K^-4
WIEN_B = 2.897771955e-3  # Wien displacement constant, m K
RNG = np.random.default_rng(7)


# --- Planck -----------------------------------------------------------------


@pytest.mark.parametrize("T", [250.0, 296.15, 318.15, 400.0])
def test_band_radiance_matches_scipy_quad(T):
    ref, _ = integrate.quad(lambda lam: planck_radiance(lam, T), 8e-6, 14e-6, epsrel=1e-13)
    assert band_radiance(T) == pytest.approx(ref, rel=1e-10)


def test_band_over_all_wavelengths_is_stefan_boltzmann():
    T = 300.0
    assert band_radiance(T, 1e-8, 1.0) == pytest.approx(SIGMA * T**4 / np.pi, rel=1e-7)


def test_planck_peak_obeys_wien():
    T = 310.0
    res = optimize.minimize_scalar(
        lambda um: -planck_radiance(um * 1e-6, T),
        bounds=(3, 20),
        method="bounded",
        options={"xatol": 1e-9},
    )
    assert res.x * 1e-6 == pytest.approx(WIEN_B / T, rel=1e-6)


def test_band_radiance_dT_matches_finite_difference_and_autograd():
    T = np.array([260.0, 300.0, 350.0])
    h = 1e-3
    fd = (band_radiance(T + h) - band_radiance(T - h)) / (2 * h)
    np.testing.assert_allclose(band_radiance_dT(T), fd, rtol=1e-8)
    Tt = torch.tensor(T, requires_grad=True)
    band_radiance(Tt).sum().backward()
    np.testing.assert_allclose(Tt.grad.numpy(), band_radiance_dT(T), rtol=1e-10)


def test_torch_in_torch_out_float32():
    out = band_radiance(torch.tensor([300.0, 310.0]))
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32
    np.testing.assert_allclose(out.numpy(), band_radiance(np.array([300.0, 310.0])), rtol=1e-5)


@pytest.mark.parametrize("T", [0.0, -3.0, float("nan")])
def test_bad_temperature_names_argument(T):
    with pytest.raises(InputError, match="T_K"):
        band_radiance(T)
    with pytest.raises(InputError, match="T_K"):
        opaque_body_stokes(0.5, 1.5, T, 296.0)


def test_bad_band_names_arguments():
    with pytest.raises(InputError, match="lam1_m"):
        band_radiance(300.0, 14e-6, 8e-6)


# --- Snell and Fresnel ---------------------------------------------------------


def test_snell_law():
    theta, eta = RNG.uniform(0, 1.5, 50), RNG.uniform(1.05, 3.0, 50)
    np.testing.assert_allclose(eta * np.sin(snell(theta, eta)), np.sin(theta), atol=1e-14)


def test_fresnel_amplitudes_match_angle_forms():
    # Hecht: r_s = −sin(θ−θt)/sin(θ+θt), r_p = tan(θ−θt)/tan(θ+θt) (signs included)
    theta, eta = RNG.uniform(0.05, 1.5, 50), RNG.uniform(1.05, 3.0, 50)
    tt = np.arcsin(np.sin(theta) / eta)
    a = fresnel_amplitudes(theta, eta)
    np.testing.assert_allclose(a.rs, -np.sin(theta - tt) / np.sin(theta + tt), atol=1e-13)
    np.testing.assert_allclose(a.rp, np.tan(theta - tt) / np.tan(theta + tt), atol=1e-13)
    # power balance from the amplitudes: R + (η cosθt / cosθ) |t|² = 1
    k = eta * np.cos(tt) / np.cos(theta)
    np.testing.assert_allclose(a.rs**2 + k * a.ts**2, 1.0, atol=1e-13)
    np.testing.assert_allclose(a.rp**2 + k * a.tp**2, 1.0, atol=1e-13)
    np.testing.assert_allclose(fresnel_ts(theta, eta), k * a.ts**2, atol=1e-13)
    np.testing.assert_allclose(fresnel_tp(theta, eta), k * a.tp**2, atol=1e-13)


def test_normal_incidence_and_brewster():
    for eta in (1.33, 1.5, 2.4, 0.8 + 1.1j):
        ref = abs((eta - 1) / (eta + 1)) ** 2
        assert fresnel_rs(0.0, eta) == pytest.approx(ref, abs=1e-14)
        assert fresnel_rp(0.0, eta) == pytest.approx(ref, abs=1e-14)
    for eta in (1.33, 1.5, 4.0):
        assert fresnel_rp(brewster_angle(eta), eta) == pytest.approx(0.0, abs=1e-28)
        assert brewster_angle(eta) == pytest.approx(np.arctan(eta))


def test_total_internal_reflection():
    eta = 1 / 1.5
    theta = np.linspace(np.arcsin(eta) + 1e-3, 1.5, 20)
    np.testing.assert_allclose(fresnel_rs(theta, eta), 1.0, atol=1e-12)
    np.testing.assert_allclose(fresnel_rp(theta, eta), 1.0, atol=1e-12)


def test_absorbing_eta_conserves_nothing_but_bounds():
    theta = RNG.uniform(0, 1.5, 100)
    eta = RNG.uniform(0.5, 3, 100) + 1j * RNG.uniform(0, 5, 100)
    for R in (fresnel_rs(theta, eta), fresnel_rp(theta, eta)):
        assert np.all((R >= 0) & (R <= 1))
    assert np.all(fresnel_rs(theta, eta) >= fresnel_rp(theta, eta) - 1e-12)


@pytest.mark.parametrize("eta", [0.0, -1.5, float("inf")])
def test_bad_eta_names_argument(eta):
    for fn in (fresnel_rs, emission_dolp, snell):
        with pytest.raises(InputError, match="eta"):
            fn(0.3, eta)
    with pytest.raises(InputError, match="eta"):
        fresnel_rs(0.3, 1.5 - 0.1j)


def test_fresnel_gradcheck():
    theta = torch.tensor([0.2, 0.7, 1.1], dtype=torch.float64, requires_grad=True)
    eta = torch.tensor([1.4, 1.6, 2.2], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t, e: fresnel_rp(t, e), (theta, eta))
    assert torch.autograd.gradcheck(lambda t, e: emission_dolp(t, e), (theta, eta))


# --- emission -----------------------------------------------------------------


def test_emission_dolp_paper_values():
    assert emission_dolp(np.radians(30), 1.5) == pytest.approx(0.0170, abs=5e-5)
    assert emission_dolp(np.radians(60), 1.5) == pytest.approx(0.0959, abs=5e-5)


def test_emission_dolp_is_kirchhoff():
    theta, eta = RNG.uniform(0, 1.55, 200), RNG.uniform(1.01, 4.0, 200)
    eps_s, eps_p = 1 - fresnel_rs(theta, eta), 1 - fresnel_rp(theta, eta)
    np.testing.assert_allclose(
        emission_dolp(theta, eta), (eps_p - eps_s) / (eps_p + eps_s), atol=1e-10
    )
    eta0 = 1.7
    assert emission_dolp(np.pi / 2, eta0) == pytest.approx((eta0**2 - 1) / (eta0**2 + 1))


def test_emission_zenith_inverts_dolp():
    theta = np.linspace(0, np.pi / 2 - 1e-3, 500)
    for eta in (1.2, 1.5, 2.4, 4.0):
        back = emission_zenith_from_dolp(emission_dolp(theta, eta), eta)
        np.testing.assert_allclose(back, theta, atol=1e-9)
    assert emission_zenith_from_dolp(0.99, 1.5) == pytest.approx(np.pi / 2)
    with pytest.raises(InputError, match="eta"):
        emission_zenith_from_dolp(0.1, 0.9)


def test_opaque_body_stokes_physics():
    theta, eta, T, Te = np.radians(60), 1.5, 318.15, 296.15
    s = opaque_body_stokes(theta, eta, T, Te)
    Rs, Rp = fresnel_rs(theta, eta), fresnel_rp(theta, eta)
    L, Le = band_radiance(T), band_radiance(Te)
    # naive reference: per-polarization emission + reflection, then Stokes
    Ip = 0.5 * ((1 - Rp) * L + Rp * Le)
    Is = 0.5 * ((1 - Rs) * L + Rs * Le)
    np.testing.assert_allclose(s, [Ip + Is, Ip - Is, 0.0], rtol=1e-12, atol=1e-12)
    assert s[1] > 0
    # a cold environment leaves pure emission
    assert dolp(opaque_body_stokes(theta, eta, T, 20.0)) == pytest.approx(
        emission_dolp(theta, eta), rel=1e-9
    )
    # thermal equilibrium: a black body, unpolarized
    eq = opaque_body_stokes(theta, eta, T, T)
    np.testing.assert_allclose(eq, [L, 0, 0], atol=1e-12)
    # DoLP shrinks towards equilibrium; a cold object flips AoLP by 90°
    d = [dolp(opaque_body_stokes(theta, eta, T, t)) for t in (250.0, 290.0, 310.0)]
    assert d[0] > d[1] > d[2] > 0
    phi = 0.4
    hot = rotate_stokes(opaque_body_stokes(theta, eta, T, Te), phi)
    cold = rotate_stokes(opaque_body_stokes(theta, eta, 280.0, Te), phi)
    assert aolp(hot) == pytest.approx(phi)
    assert aolp(cold) == pytest.approx(phi + np.pi / 2)


def test_opaque_body_stokes_torch_gradcheck():
    theta = torch.tensor([0.3, 0.9, 1.3], dtype=torch.float64, requires_grad=True)
    T = torch.tensor([300.0, 320.0, 340.0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t, k: opaque_body_stokes(t, 1.5, k, 290.0), (theta, T))
    out = opaque_body_stokes(theta.detach().float(), 1.5, 320.0, 290.0)
    assert out.shape == (3, 3) and out.dtype == torch.float32


def test_shapes_that_do_not_broadcast_name_the_arguments():
    with pytest.raises(InputError, match="theta, eta"):
        fresnel_rs(np.zeros(3), np.full(4, 1.5))
    with pytest.raises(InputError, match="T_K"):
        opaque_body_stokes(np.zeros(3), 1.5, np.full(2, 300.0), 290.0)
    with pytest.raises(InputError, match="phi"):
        rotate_stokes(np.ones((3, 3)), np.zeros(2))
    with pytest.raises(InputError, match="wavelength_m, T_K"):
        planck_radiance(np.full(3, 1e-5), np.full(2, 300.0))


def test_emission_zenith_from_dolp_torch():
    theta = torch.linspace(0.1, 1.4, 12, dtype=torch.float64)
    rho = emission_dolp(theta, 1.5).requires_grad_(True)
    back = emission_zenith_from_dolp(rho, 1.5)
    assert isinstance(back, torch.Tensor)
    torch.testing.assert_close(back, theta)
    (grad,) = torch.autograd.grad(back.sum(), rho)
    h = 1e-7  # derivative of the inverse = 1 / derivative of the forward map
    fwd = (emission_dolp(theta + h, 1.5) - emission_dolp(theta - h, 1.5)) / (2 * h)
    torch.testing.assert_close(grad, 1 / fwd, rtol=1e-5, atol=0)
