"""Joint temperature and refractive index per vertex from its multi-view Stokes.

Model of one observation (vertex at zenith θ in a view, plane-of-incidence frame,
p first; :func:`tpmvs.physics.opaque_body_stokes` plus a self-reflection term):

    s0 = (1 − R₊) L + R₊ (E + X),      s1 = ½ (R_s − R_p) (L − E − X),

with ``L = B(T)`` the vertex's black-body band radiance, ``E`` the environment's
(background pixels), ``R₊ = ½(R_s + R_p)`` the Fresnel reflectances at (θ, η),
and ``X = ε₊(θ', η') (L' − E)`` where the mirror ray of the view ray meets the
object itself, at zenith θ' on a vertex of radiance ``L'`` and index η' (which
sends ``ε₊ L' + R₊ E`` back; X = 0 otherwise; updated at every iteration).
So s1 / (s0 − E) is the emission DoLP at (θ, η): the DoLP, corrected for the
reflected environment, gives η, and η with θ gives the emissivity, hence T.

Unknowns ``(L_i, η_i)`` per vertex, solved together by Gauss–Newton
(Levenberg-damped) on the weighted residuals of ``s0`` and ``s1`` over every view
that sees the vertex, with an optional graph-Laplacian smoothness prior over the
mesh edges on ``T`` and on ``η`` (a sparse solve). The weights are
``1/(σ² + (∂m/∂θ)² σ_θ²)``: the image noise of ``s0``/``s1`` and the zenith
uncertainty of the mesh normals (it down-weights grazing views, where a small
normal error moves the emissivity most). Uncertainty: the inverse of each
vertex's 2×2 block of the Gauss–Newton matrix, scaled by the reduced χ² of the
fit when it exceeds 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tpmvs.errors import InputError
from tpmvs.physics import LWIR_BAND, band_radiance_dT, fresnel_rp, fresnel_rs
from tpmvs.physics.planck import band_temperature
from tpmvs.thermography.observe import Observations

ETA_BOUNDS = (1.05, 6.0)
GRAZING_DEG = 60.0
"""Views beyond this zenith angle count as near the silhouette (the benchmark's split)."""


@dataclass(frozen=True)
class ThermographyConfig:
    """Settings of :func:`estimate_temperature_eta`."""

    iterations: int = 15
    """Gauss–Newton iterations at most (the self-reflected radiance is updated in each)."""
    eta_init: float = 1.5
    """Starting refractive index (also the naive answer's)."""
    theta_max_deg: float = 85.0
    """Observations more grazing than this are not used."""
    normal_std_deg: float | None = None
    """Zenith uncertainty of the mesh normals, degrees; None: measured from the AoLP
    residual against the mesh's normal azimuth (:func:`normal_std_from_aolp`)."""
    smooth_T_K: float | None = 0.5
    """Prior standard deviation of the temperature difference across one mesh edge,
    kelvin (None: no smoothness prior on T)."""
    smooth_eta: float | None = 0.01
    """Prior standard deviation of the η difference across one mesh edge (None: none)."""
    self_reflection: bool = True
    """Model the object's reflection of itself (mirror rays that hit the mesh)."""
    node_px: float = 1.5
    """Size of the cells that group vertices into one unknown, in pixel footprints on
    the object (0: one unknown per vertex)."""
    sampling: str = "pixel"
    """``"pixel"`` or ``"vertex"``: how views are sampled (:func:`tpmvs.thermography.observe`)."""
    naive_emissivity: float = 0.96
    """Emissivity of the naive 2D answer (normal incidence of η = 1.5)."""
    band_m: tuple[float, float] = LWIR_BAND
    """Sensor band, metres (set from the scene's radiometry)."""
    tol: float = 1e-6
    """Stop once no η moves by more than this and no radiance by more than this
    fraction (≈ 0.1 mK) in an iteration."""
    damping: float = 1e-3
    """Levenberg damping, relative to each vertex's Gauss–Newton diagonal."""


@dataclass
class ThermographyResult:
    """Per-vertex estimate.

    Attributes:
        radiance: ``(V,)`` black-body band radiance ``B(T)`` (NaN: no view).
        temperature_K: ``(V,)`` (NaN: no view; relative only without radiometry).
        eta: ``(V,)`` refractive index.
        temperature_std_K, eta_std: ``(V,)`` one-sigma uncertainties.
        n_views: ``(V,)`` views used.
        temperature_naive_K: ``(V,)`` mean over views of the naive 2D answer.
        temperature_naive_grazing_K: ``(V,)`` the same over the views at θ > 60° only
            (NaN: none), where a constant emissivity is most wrong.
        n_views_grazing: ``(V,)`` views at θ > 60°.
        naive_obs_K: ``(O,)`` naive answer of each used observation.
        obs: the observations used.
        env_radiance: environment radiance ``E``.
        sigma_s0, sigma_s1: noise of s0 and s1 used in the weights.
        normal_std_deg: zenith uncertainty used.
        chi2_red: reduced χ² of the fit.
        info: anything else worth reporting (timings, iterations).
    """

    radiance: np.ndarray
    temperature_K: np.ndarray
    eta: np.ndarray
    temperature_std_K: np.ndarray
    eta_std: np.ndarray
    n_views: np.ndarray
    temperature_naive_K: np.ndarray
    temperature_naive_grazing_K: np.ndarray
    n_views_grazing: np.ndarray
    naive_obs_K: np.ndarray
    obs: Observations
    env_radiance: float
    sigma_s0: float
    sigma_s1: float
    normal_std_deg: float
    chi2_red: float
    info: dict = field(default_factory=dict)


def fresnel_terms(theta: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R₊, R₋)`` = ``(½(R_s + R_p), ½(R_s − R_p))`` at ``(θ, η)``."""
    rs, rp = fresnel_rs(theta, eta), fresnel_rp(theta, eta)
    return 0.5 * (rs + rp), 0.5 * (rs - rp)


def model(theta, eta, L, E, X=0.0) -> tuple[np.ndarray, np.ndarray]:
    """Predicted ``(s0, s1)`` (plane-of-incidence frame) — the module docstring."""
    rplus, rminus = fresnel_terms(theta, eta)
    return (1 - rplus) * L + rplus * (E + X), rminus * (L - E - X)


def _jacobian(theta, eta, L, E, X, h=1e-6):
    """Model and its derivatives in L, η and θ (central differences in η and θ)."""
    m0, m1 = model(theta, eta, L, E, X)
    rplus, rminus = fresnel_terms(theta, eta)
    a0, a1 = model(theta, eta + h, L, E, X)
    b0, b1 = model(theta, eta - h, L, E, X)
    th_hi = np.minimum(theta + h, np.pi / 2)
    th_lo = theta - h
    c0, c1 = model(th_hi, eta, L, E, X)
    d0, d1 = model(th_lo, eta, L, E, X)
    dth = th_hi - th_lo
    return (
        (m0, m1),
        (1 - rplus, rminus),
        ((a0 - b0) / (2 * h), (a1 - b1) / (2 * h)),
        ((c0 - d0) / dth, (c1 - d1) / dth),
    )


def naive_temperature(s0: np.ndarray, E: float, emissivity: float, band) -> np.ndarray:
    """A 2D thermographer's answer: ``B⁻¹((s0 − (1 − ε) E) / ε)`` at constant ``ε``."""
    L = (np.asarray(s0, dtype=np.float64) - (1 - emissivity) * E) / emissivity
    out = np.full(L.shape, np.nan)
    ok = L > 0
    out[ok] = band_temperature(L[ok], *band)
    return out


def normal_std_from_aolp(obs: Observations, s1_poi_min: float) -> float:
    """Zenith uncertainty of the mesh normals, degrees, from the data.

    Where the polarization is well above the noise (``|s1| > s1_poi_min``), the
    measured AoLP and the azimuth φ of the mesh normal differ by the normal's
    tilt error perpendicular to the plane of incidence divided by sin θ; the
    robust spread of ``sin θ · Δφ`` estimates the tilt error in one direction,
    taken as the zenith error too.
    """
    s1, s2 = obs.stokes[:, 1], obs.stokes[:, 2]
    amp = np.hypot(s1, s2)
    good = (amp > s1_poi_min) & (obs.theta > np.deg2rad(20))
    if good.sum() < 20:
        return 0.0
    aolp = 0.5 * np.arctan2(s2[good], s1[good])
    d = (aolp - obs.phi[good] + np.pi / 2) % np.pi - np.pi / 2
    # colder-than-environment objects polarize at φ + 90°: fold that in
    d = np.where(np.abs(d) > np.pi / 4, d - np.sign(d) * np.pi / 2, d)
    e = np.sin(obs.theta[good]) * d
    return float(np.rad2deg(1.4826 * np.median(np.abs(e - np.median(e)))))


def _edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = np.unique(e, axis=0)
    return e[(e[:, 0] != e[:, 1]) & (e.max(1) < n_vertices)]


def _laplacian(edges: np.ndarray, n: int) -> sp.csr_matrix:
    i, j = edges[:, 0], edges[:, 1]
    ones = np.ones(len(edges))
    A = sp.coo_matrix((ones, (i, j)), shape=(n, n))
    A = A + A.T
    return (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()


def estimate_temperature_eta(
    obs: Observations,
    faces: np.ndarray,
    env_radiance: float,
    sigma_s0: float,
    sigma_s1: float,
    config: ThermographyConfig | None = None,
) -> ThermographyResult:
    """Per-vertex ``(T, η)`` and their uncertainties (module docstring).

    Args:
        obs: observations in radiance units (:func:`tpmvs.thermography.observe`).
        faces: ``(F, 3)`` mesh faces (for the smoothness prior).
        env_radiance: environment band radiance ``E``.
        sigma_s0, sigma_s1: noise standard deviations of s0 and of s1, s2 (> 0).
        config: :class:`ThermographyConfig`.
    """
    cfg = config or ThermographyConfig()
    if not (sigma_s0 > 0 and sigma_s1 > 0):
        raise InputError("sigma", f"noise levels must be > 0, got {sigma_s0}, {sigma_s1}")
    if not env_radiance > 0:
        raise InputError("env_radiance", f"must be > 0, got {env_radiance}")
    obs = obs.subset(obs.theta <= np.deg2rad(cfg.theta_max_deg))
    V, E, band = obs.n_vertices, float(env_radiance), cfg.band_m
    vi, th = obs.vertex, obs.theta
    s0, s1 = obs.stokes[:, 0], obs.stokes_poi()[:, 0]
    n_views = obs.views_per_vertex()
    seen = n_views > 0
    if cfg.normal_std_deg is None:
        sig_th_deg = normal_std_from_aolp(obs, 10 * sigma_s1)
    else:
        sig_th_deg = float(cfg.normal_std_deg)
    sig_th = np.deg2rad(sig_th_deg)

    # start: emissivity of the initial η at each view's θ, median over views
    eta = np.full(V, cfg.eta_init)
    rp0, _ = fresnel_terms(th, eta[vi])
    L_obs = (s0 - rp0 * E) / (1 - rp0)
    L = np.full(V, float(np.median(L_obs)) if len(L_obs) else E)
    for v_idx, val in _group_median(vi, L_obs, V):
        L[v_idx] = val
    dB = float(
        band_radiance_dT(max(float(band_temperature(max(np.median(L), 1e-6), *band)), 50), *band)
    )
    edges = _edges(np.asarray(faces), V)
    lap = _laplacian(edges, V)
    wL = 0.0 if cfg.smooth_T_K is None else 1.0 / (cfg.smooth_T_K * dB) ** 2
    wE = 0.0 if cfg.smooth_eta is None else 1.0 / cfg.smooth_eta**2
    use_prior = wL > 0 or wE > 0
    X = np.zeros(len(vi))
    iters_done = 0
    hit = obs.self_hit >= 0
    C, W = obs.corners, obs.bary
    single = obs.single

    def at_obs(x):
        return x[vi] if single else (W * x[C]).sum(1)

    def linearise():
        (m0, m1), (j0L, j1L), (j0e, j1e), (j0t, j1t) = _jacobian(th, at_obs(eta), at_obs(L), E, X)
        w0 = 1.0 / (sigma_s0**2 + (j0t * sig_th) ** 2)
        w1 = 1.0 / (sigma_s1**2 + (j1t * sig_th) ** 2)
        return (w0, w1, m0 - s0, m1 - s1, j0L, j1L, j0e, j1e)

    for _ in range(cfg.iterations):
        iters_done += 1
        if cfg.self_reflection:  # lagged: what the hit point sends back, as it stands
            j = np.clip(obs.self_hit, 0, None)
            rp_hit, _ = fresnel_terms(obs.self_hit_theta, eta[j])
            X = np.where(hit, (1 - rp_hit) * (L[j] - E), 0.0)
        lin = linearise()
        if single and not use_prior:
            H, g = _blocks(vi, V, *lin)
            H[:, 0, 0] *= 1 + cfg.damping
            H[:, 1, 1] *= 1 + cfg.damping
            dL, de = _solve_blocks(H, g, seen)
        else:
            A, g = _assemble(obs, V, *lin)
            dL, de = _solve_sparse(A, g, lap, wL, wE, L, eta, seen, cfg.damping)
        L = np.maximum(np.where(seen, L + dL, L), 1e-6)
        eta = np.clip(np.where(seen, eta + de, eta), *ETA_BOUNDS)
        step = max(np.abs(de[seen]).max(initial=0), (np.abs(dL[seen]) / L[seen]).max(initial=0))
        if step < cfg.tol:
            break

    # final residuals, uncertainty (each vertex's 2x2 block, prior included), naive
    lin = linearise()
    w0, w1, r0, r1 = lin[:4]
    if single:
        H, _ = _blocks(vi, V, *lin)
    else:
        A, _ = _assemble(obs, V, *lin)
        H = _diag_blocks(A, V)
    deg = np.asarray(lap.diagonal())
    H[:, 0, 0] += wL * deg
    H[:, 1, 1] += wE * deg
    dof = max(2 * len(vi) - 2 * int(seen.sum()), 1)
    chi2 = float((w0 * r0**2 + w1 * r1**2).sum() / dof)
    cov = _inv2(H) * max(chi2, 1.0)
    T = np.full(V, np.nan)
    T[seen] = band_temperature(L[seen], *band)
    dBdT = np.full(V, np.nan)
    dBdT[seen] = band_radiance_dT(T[seen], *band)
    T_std = np.sqrt(np.maximum(cov[:, 0, 0], 0)) / dBdT
    eta_std = np.sqrt(np.maximum(cov[:, 1, 1], 0))
    naive = naive_temperature(s0, E, cfg.naive_emissivity, band)
    naive_v = _vertex_mean(C, naive, V, W)
    grazing = th > np.deg2rad(GRAZING_DEG)
    naive_g = _vertex_mean(C[grazing], naive[grazing], V, W[grazing])
    Lout = np.where(seen, L, np.nan)
    return ThermographyResult(
        radiance=Lout,
        temperature_K=T,
        eta=np.where(seen, eta, np.nan),
        temperature_std_K=np.where(seen, T_std, np.nan),
        eta_std=np.where(seen, eta_std, np.nan),
        n_views=n_views,
        temperature_naive_K=naive_v,
        temperature_naive_grazing_K=naive_g,
        n_views_grazing=obs.subset(grazing).views_per_vertex(),
        naive_obs_K=naive,
        obs=obs,
        env_radiance=E,
        sigma_s0=float(sigma_s0),
        sigma_s1=float(sigma_s1),
        normal_std_deg=sig_th_deg,
        chi2_red=chi2,
        info={
            "iterations": iters_done,
            "self_hits": int((obs.self_hit >= 0).sum()),
            "observations": len(vi),
        },
    )


def _vertex_mean(C: np.ndarray, x: np.ndarray, V: int, W: np.ndarray) -> np.ndarray:
    """``(V,)`` mean of the finite ``x`` ``(O,)`` per vertex, each observation counting
    for the corners ``C`` ``(O, 3)`` with weights ``W`` (NaN where none)."""
    out = np.full(V, np.nan)
    ok = np.isfinite(x)[:, None] * W
    cnt = np.bincount(C.ravel(), weights=ok.ravel(), minlength=V)
    tot = np.bincount(C.ravel(), weights=(ok * np.nan_to_num(x)[:, None]).ravel(), minlength=V)
    good = cnt > 1e-9
    out[good] = tot[good] / cnt[good]
    return out


def _group_median(idx: np.ndarray, vals: np.ndarray, n: int):
    """Yield ``(indices, medians)`` of ``vals`` grouped by ``idx`` (one batch)."""
    if len(idx) == 0:
        return
    order = np.lexsort((vals, idx))
    idx_s, vals_s = idx[order], vals[order]
    starts = np.flatnonzero(np.r_[True, idx_s[1:] != idx_s[:-1]])
    counts = np.diff(np.r_[starts, len(idx_s)])
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    yield idx_s[starts], 0.5 * (vals_s[lo] + vals_s[hi])


def _blocks(vi, V, w0, w1, r0, r1, j0L, j1L, j0e, j1e):
    """Per-vertex 2×2 Gauss–Newton matrices ``JᵀWJ`` and gradients ``JᵀWr``."""
    H = np.zeros((V, 2, 2))
    g = np.zeros((V, 2))
    bc = np.bincount
    H[:, 0, 0] = bc(vi, w0 * j0L**2 + w1 * j1L**2, V)
    H[:, 1, 1] = bc(vi, w0 * j0e**2 + w1 * j1e**2, V)
    H[:, 0, 1] = H[:, 1, 0] = bc(vi, w0 * j0L * j0e + w1 * j1L * j1e, V)
    g[:, 0] = bc(vi, w0 * j0L * r0 + w1 * j1L * r1, V)
    g[:, 1] = bc(vi, w0 * j0e * r0 + w1 * j1e * r1, V)
    return H, g


def _inv2(H: np.ndarray) -> np.ndarray:
    det = H[:, 0, 0] * H[:, 1, 1] - H[:, 0, 1] * H[:, 1, 0]
    det = np.where(np.abs(det) > 0, det, np.nan)
    inv = np.empty_like(H)
    inv[:, 0, 0], inv[:, 1, 1] = H[:, 1, 1] / det, H[:, 0, 0] / det
    inv[:, 0, 1], inv[:, 1, 0] = -H[:, 0, 1] / det, -H[:, 1, 0] / det
    return inv


def _solve_blocks(H, g, seen):
    inv = _inv2(H)
    d = -np.einsum("vij,vj->vi", inv, g)
    d[~seen | ~np.isfinite(d).all(1)] = 0.0
    return d[:, 0], d[:, 1]


def _assemble(obs: Observations, V, w0, w1, r0, r1, j0L, j1L, j0e, j1e):
    """Sparse ``JᵀWJ`` ``(2V, 2V)`` (variables interleaved ``[L₀, η₀, L₁, …]``) and the
    gradient ``JᵀWr`` ``(V, 2)`` when observations mix the values of three vertices."""
    C, W = obs.corners, obs.bary
    jL = np.stack([j0L, j1L], 1)[:, :, None] * W[:, None, :]  # (O, 2 residuals, 3 corners)
    je = np.stack([j0e, j1e], 1)[:, :, None] * W[:, None, :]
    J = np.stack([jL, je], -1).reshape(len(C), 2, 6)  # columns: (corner, variable)
    idx = (2 * C[:, :, None] + np.arange(2)).reshape(len(C), 6)
    wr = np.stack([w0, w1], 1)
    blocks = np.einsum("orc,or,ord->ocd", J, wr, J)  # (O, 6, 6)
    rows = np.broadcast_to(idx[:, :, None], blocks.shape).ravel()
    cols = np.broadcast_to(idx[:, None, :], blocks.shape).ravel()
    A = sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(2 * V, 2 * V))
    grad = np.einsum("orc,or->oc", J, wr * np.stack([r0, r1], 1))
    g = np.bincount(idx.ravel(), weights=grad.ravel(), minlength=2 * V).reshape(V, 2)
    return A, g


def _diag_blocks(A: sp.csr_matrix, V: int) -> np.ndarray:
    """``(V, 2, 2)`` diagonal blocks of an interleaved ``(2V, 2V)`` matrix."""
    i = np.arange(V)
    H = np.empty((V, 2, 2))
    d = A.diagonal()
    H[:, 0, 0], H[:, 1, 1] = d[0::2], d[1::2]
    H[:, 0, 1] = H[:, 1, 0] = np.asarray(A[2 * i, 2 * i + 1]).ravel()
    return H


def _solve_sparse(A, g, lap, wL, wE, L, eta, seen, damping):
    """Solve ``(A + D + P) δ = −(g + P x)`` by preconditioned conjugate gradients:
    ``P`` the Laplacian prior, ``D`` Levenberg damping plus a tiny ridge (vertices no
    observation decides are then held by the prior or stay where they are)."""
    V = len(L)
    P = sp.kron(lap, sp.diags([wL, wE]), format="csr")
    x = np.empty(2 * V)
    x[0::2], x[1::2] = L, eta
    rhs = -(g.reshape(-1) + P @ x)
    diag = A.diagonal()
    scale = np.array([max(diag[0::2].max(initial=0), 1e-30), max(diag[1::2].max(initial=0), 1e-30)])
    ridge = damping * diag + 1e-9 * np.tile(scale, V)
    M = (A + P + sp.diags(ridge)).tocsr()
    B = _diag_blocks(M, V)
    Binv = _inv2(B)
    Binv[~np.isfinite(Binv).all((1, 2))] = 0.0

    def precond(r):
        return np.einsum("vij,vj->vi", Binv, r.reshape(V, 2)).reshape(-1)

    pre = spla.LinearOperator(M.shape, matvec=precond, dtype=np.float64)
    d, _ = spla.cg(M, rhs, M=pre, rtol=1e-8, atol=0.0, maxiter=1000)
    d = np.where(np.isfinite(d), d, 0.0)
    return d[0::2], d[1::2]
