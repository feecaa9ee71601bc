"""Channel model of Sec. II-C and the SINR / rate of Sec. III, as pure functions over batch arrays (float64/complex128).

Shapes: B is the batch (independent UAVs/episodes), N = N_x N_y RIS elements.  Element n = n_x N_y + n_y (0-based),
i.e. the Kronecker order of the URA responses a_x (N_x) ⊗ a_y (N_y).  Fading arrives as standard complex Gaussian
draws so that the caller owns the randomness (one ``numpy.random.Generator`` per episode, see ``batch.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from risjam.scenario import Scenario


def ura_response(phi_a: np.ndarray, phi_b: np.ndarray, n_a: int, n_b: int, spacing: float) -> np.ndarray:
    """URA array response [1, ..., e^{-j2π(d/λ)(N_a-1)φ_a}] ⊗ [1, ..., e^{-j2π(d/λ)(N_b-1)φ_b}].

    phi_a, phi_b: (B,) spatial frequencies; returns (B, n_a*n_b) complex128, element n = i_a*n_b + i_b.
    """
    ka = np.exp(-2j * np.pi * spacing * np.arange(n_a)[None, :] * np.asarray(phi_a)[:, None])
    kb = np.exp(-2j * np.pi * spacing * np.arange(n_b)[None, :] * np.asarray(phi_b)[:, None])
    return (ka[:, :, None] * kb[:, None, :]).reshape(ka.shape[0], n_a * n_b)


def spatial_frequencies(vec: np.ndarray, geometry: str) -> tuple[np.ndarray, np.ndarray]:
    """Spatial frequencies of a (B, 3) direction vector (not necessarily unit): components along the RIS axes.

    "paper": (x, y) / ||v|| as printed in Sec. II-C; "xz": (x, z) / ||v|| for a RIS lying in the x-z plane.
    """
    norm = np.linalg.norm(vec, axis=-1)
    second = 1 if geometry == "paper" else 2
    return vec[..., 0] / norm, vec[..., second] / norm


def rician_factor(q: np.ndarray, origin: np.ndarray, sc: Scenario) -> np.ndarray:
    """ξ1 exp(ξ2 arcsin((z_t - z_o) / ||q_t - q_o||)): the K-factor at elevation seen from ``origin``; (B, 3) -> (B,).

    At q_t = q_o itself (elevation undefined) it takes the elevation +90° (straight up), as the R-U bound does; the
    paper's path loss is singular there anyway, and a bounded link (:func:`direct_distance`) is finite."""
    rel = q - origin
    d = np.linalg.norm(rel, axis=-1)
    sin_el = np.divide(rel[:, 2], d, out=np.ones_like(d), where=d > 0)
    return sc.xi1 * np.exp(sc.xi2 * np.arcsin(np.clip(sin_el, -1.0, 1.0)))


def rician_factor_bu(q: np.ndarray, sc: Scenario) -> np.ndarray:
    """β_t = ξ1 exp(ξ2 arcsin(z_t / d_BU^t)) (elevation from the BS, in radians); q: (B, 3) -> (B,)."""
    return rician_factor(q, sc.q_bs, sc)


def direct_distance(d, bound: float):
    """The distance a direct link (B-U, J-U) is evaluated at for a true distance d: max(d, ``bound``), d itself when
    the bound is 0 (the paper).  ``bound``: the scenario's ``bs_min_distance_m`` (B-U) or ``jammer_min_distance_m``
    (J-U), :func:`bs_uav_distance` / :func:`jammer_uav_distance`.  Only ``.clip``, which numpy arrays and torch
    tensors share, so the planner's surrogate (torch) calls it too.

    Why: 3GPP TR 38.901's path-loss models (Table 7.4.1-1) hold from a 2D distance of 10 m; below it ρ d^-κ1 from its
    1 m reference grows without a limit (the paper's optimum earns its rate at 1-2 m from the BS, at ground level).
    Inside the bound the link is the one at the point of the ray from the node through the UAV at distance ``bound``:
    the path loss is held at ρ bound^-κ1; the K-factor is the UAV's own (its elevation from the node is the same all
    along that ray).
    """
    return d.clip(min=bound) if bound > 0 else d


def bs_uav_distance(d, sc: Scenario):
    """d_BU as the model evaluates it: :func:`direct_distance` with ``bs_min_distance_m``."""
    return direct_distance(d, sc.bs_min_distance_m)


def jammer_uav_distance(d, sc: Scenario):
    """d_JU as the model evaluates it: :func:`direct_distance` with ``jammer_min_distance_m``."""
    return direct_distance(d, sc.jammer_min_distance_m)


def _rician(q: np.ndarray, node: np.ndarray, beta: np.ndarray, sc: Scenario, w: np.ndarray,
            bound: float = 0.0) -> np.ndarray:
    """sqrt(ρ d^-κ1) (sqrt(β/(1+β)) + sqrt(1/(1+β)) w): a direct ground-to-UAV link with LoS g = 1; d is the
    UAV's distance from ``node`` bounded below by ``bound`` (:func:`direct_distance`)."""
    d = direct_distance(np.linalg.norm(q - node, axis=-1), bound)
    return np.sqrt(sc.rho * d ** (-sc.kappa1)) * (np.sqrt(beta / (1 + beta)) + np.sqrt(1 / (1 + beta)) * w)


def direct_links(q: np.ndarray, sc: Scenario, w_bu: np.ndarray, w_ju: np.ndarray,
                 q_jammer: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """h_BU^t and h_JU^t (Rician, LoS g = 1 with elevation-dependent K-factor); w_*: (B,) CSCG(0,1) -> (B,) each.

    J-U uses the paper's β_t (BS elevation) when ``ju_rician = "bs"``, its own elevation when ``"jammer"``.
    ``q_jammer``: (B, 3) jammer positions (a moving jammer), default the scenario's.  d_BU and d_JU are bounded below
    by ``bs_min_distance_m`` and ``jammer_min_distance_m`` (:func:`direct_distance`; 0 = the paper, no bound).
    """
    qj = sc.q_jammer if q_jammer is None else q_jammer
    beta_t = rician_factor_bu(q, sc)
    beta_ju = beta_t if sc.ju_rician == "bs" else rician_factor(q, qj, sc)
    return (_rician(q, sc.q_bs, beta_t, sc, w_bu, sc.bs_min_distance_m),
            _rician(q, qj, beta_ju, sc, w_ju, sc.jammer_min_distance_m))


def ris_los_responses(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """h_BR^los and h_JR^los, (N,) each.

    ``aoa_sign = "paper"``: φ_BR = (q_R - q_B)/d_BR and φ_JR = (q_J - q_R)/d_JR as printed; ``"consistent"``: both
    point away from the RIS, φ_BR = (q_B - q_R)/d_BR, like φ_JR and φ_RU.
    """
    br = ((sc.q_ris - sc.q_bs) if sc.aoa_sign == "paper" else (sc.q_bs - sc.q_ris))[None, :]
    jr = (sc.q_jammer - sc.q_ris)[None, :]
    a_br = ura_response(*spatial_frequencies(br, sc.ris_geometry), sc.n_x, sc.n_y, sc.spacing_wavelengths)[0]
    a_jr = ura_response(*spatial_frequencies(jr, sc.ris_geometry), sc.n_x, sc.n_y, sc.spacing_wavelengths)[0]
    return a_br, a_jr


class RisStatic(NamedTuple):
    """Slot-invariant parts of h_BR, h_JR: path loss x sqrt(β/(1+β)) x LoS response (N,), and the NLoS scales."""

    los_br: np.ndarray
    los_jr: np.ndarray
    nlos_br: float
    nlos_jr: float


def ris_static(sc: Scenario) -> RisStatic:
    """The parts of eqs. (eq.path1)-(eq.path2) that do not change from slot to slot (computed once per simulator)."""
    a_br, a_jr = ris_los_responses(sc)
    pl_br = np.sqrt(sc.rho * np.linalg.norm(sc.q_ris - sc.q_bs) ** (-sc.kappa2))
    pl_jr = np.sqrt(sc.rho * np.linalg.norm(sc.q_jammer - sc.q_ris) ** (-sc.kappa2))
    los, nlos = np.sqrt(sc.beta_ris / (1 + sc.beta_ris)), np.sqrt(1 / (1 + sc.beta_ris))
    return RisStatic(pl_br * los * a_br, pl_jr * los * a_jr, pl_br * nlos, pl_jr * nlos)


def ris_incident_links(sc: Scenario, w_br: np.ndarray, w_jr: np.ndarray,
                       static: RisStatic | None = None) -> tuple[np.ndarray, np.ndarray]:
    """h_BR and h_JR, eqs. (eq.path1)-(eq.path2); w_*: (B, N) CSCG(0,1) NLoS draws -> (B, N) each.

    ``static``: :func:`ris_static` of the scenario, to skip recomputing it every slot.
    """
    st = static if static is not None else ris_static(sc)
    return st.los_br + st.nlos_br * w_br, st.los_jr + st.nlos_jr * w_jr


def ris_uav_distance(d, sc: Scenario):
    """The R-U distance the model evaluates for a true distance d: max(d, ``ris_min_distance_m``) (d itself when the
    bound is 0, the paper).  The one place the bound is applied: :func:`ris_uav_geometry` (h_RU, its mean power) and
    the planner's surrogate (torch) call it, so it uses only ``.clip``, which numpy arrays and torch tensors share.

    Why: the planar-wavefront (far-field) response of eq. (eq.grut) and the ρ d^-2 path loss need d >~ 2D²/λ (20.5 λ
    for the 5 x 4 URA, 44.5 λ for 5 x 8); closer, |h_RU| grows without bound and the SINR with it.
    """
    bound = sc.ris_min_distance_m
    return d.clip(min=bound) if bound > 0 else d


def ris_uav_geometry(q: np.ndarray, sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(direction, distance) of the R-U link as the model evaluates it at UAV positions q (B, 3).

    direction (B, 3): q_t - q_R (not unit; only its direction enters φ_RU), distance (B,): :func:`ris_uav_distance`
    of ||q_t - q_R||.  Inside the bound the link is the one at the point q_R + d_min u on the ray from q_R through
    the UAV (u = (q_t - q_R)/d_RU): the direction, hence the array response, is the UAV's own and only the path loss
    is held.  At q_t = q_R itself (u undefined) a bound > 0 takes u = +z (straight up); without a bound the paper's
    model is singular there, as before.
    """
    rel = q - sc.q_ris
    d = np.linalg.norm(rel, axis=-1)
    if sc.ris_min_distance_m > 0:
        rel = np.where((d == 0)[..., None], np.array([0.0, 0.0, 1.0]), rel)
    return rel, ris_uav_distance(d, sc)


def ris_uav_link(q: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_RU^t = sqrt(ρ d_RU^-2) g_RU^t, eqs. (eq.hrut)-(eq.grut), LoS with φ_RU = (q_t - q_R)/d_RU; (B,3) -> (B,N).

    d_RU is bounded below by ``ris_min_distance_m`` (:func:`ris_uav_geometry`; 0 = the paper, no bound).
    """
    rel, d = ris_uav_geometry(q, sc)
    g = ura_response(*spatial_frequencies(rel, sc.ris_geometry), sc.n_x, sc.n_y, sc.spacing_wavelengths)
    return np.sqrt(sc.rho / d**2)[:, None] * g


LINKS = ("bu", "ju", "br", "jr")  # the links with small-scale fading; each has its own random stream


def link_widths(sc: Scenario) -> dict[str, int]:
    """CSCG draws per slot (or per episode, for B-R/J-R with ``ris_fading = "episode"``) of each fading link."""
    n = sc.n_elements if sc.ris else 0
    return {"bu": 1, "ju": 1, "br": n, "jr": n}


def channels_from_draws(q: np.ndarray, sc: Scenario, w: dict[str, np.ndarray],
                        static: RisStatic | None = None, q_jammer: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """All channels of one slot at positions q (B,3) from CSCG draws w[link] (B, link_widths[link]).

    ``static``: cached :func:`ris_static`.  ``q_jammer``: (B, 3) positions of a moving jammer (J-U and J-R then follow
    it, :func:`jammer_ris_link`); None = the scenario's fixed jammer.  Returns h_bu, h_ju (B,) and, with a RIS, h_br,
    h_jr, h_ru (B, N); without a RIS these are (B, 0).
    """
    h_bu, h_ju = direct_links(q, sc, w["bu"][:, 0], w["ju"][:, 0], q_jammer)
    if sc.ris:
        h_br, h_jr = ris_incident_links(sc, w["br"], w["jr"], static)
        if q_jammer is not None:
            h_jr = jammer_ris_link(q_jammer, sc, w["jr"])
        h_ru = ris_uav_link(q, sc)
    else:
        h_br = h_jr = h_ru = np.zeros((q.shape[0], 0), dtype=np.complex128)
    return {"h_bu": h_bu, "h_ju": h_ju, "h_br": h_br, "h_jr": h_jr, "h_ru": h_ru}


def jammer_ris_link(q_jammer: np.ndarray, sc: Scenario, w_jr: np.ndarray) -> np.ndarray:
    """h_JR of eq. (eq.path2) for jammers at q_jammer (B, 3): path loss, Rician mix and LoS response a_JR with
    φ_JR = (q_J - q_R)/d_JR per row; w_jr: (B, N) CSCG(0,1) NLoS draws -> (B, N)."""
    rel = q_jammer - sc.q_ris
    d = np.linalg.norm(rel, axis=-1)
    a_jr = ura_response(*spatial_frequencies(rel, sc.ris_geometry), sc.n_x, sc.n_y, sc.spacing_wavelengths)
    los, nlos = np.sqrt(sc.beta_ris / (1 + sc.beta_ris)), np.sqrt(1 / (1 + sc.beta_ris))
    return np.sqrt(sc.rho * d ** (-sc.kappa2))[:, None] * (los * a_jr + nlos * w_jr)


def mean_link_power(q: np.ndarray, sc: Scenario, q_jammer: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """E|h|² of every link at UAV positions q (B, 3) (and jammers at q_jammer (B, 3), default the scenario's), over
    the small-scale fading: the path loss (LoS |g| = 1 and the Rician mix have unit mean power).  Same keys and shapes
    as :func:`channels_from_draws`; real float64."""
    b = q.shape[0]
    qj = np.broadcast_to(sc.q_jammer, (b, 3)) if q_jammer is None else q_jammer
    out = {"h_bu": sc.rho * bs_uav_distance(np.linalg.norm(q - sc.q_bs, axis=-1), sc) ** (-sc.kappa1),
           "h_ju": sc.rho * jammer_uav_distance(np.linalg.norm(q - qj, axis=-1), sc) ** (-sc.kappa1)}
    n = sc.n_elements if sc.ris else 0
    ones = np.ones((b, n))
    out["h_br"] = sc.rho * np.linalg.norm(sc.q_ris - sc.q_bs) ** (-sc.kappa2) * ones
    out["h_jr"] = sc.rho * np.linalg.norm(qj - sc.q_ris, axis=-1)[:, None] ** (-sc.kappa2) * ones
    out["h_ru"] = sc.rho * ris_uav_geometry(q, sc)[1][:, None] ** (-2.0) * ones
    return out


JAMMER_MOTIONS = ("static", "gauss_markov", "patrol")


def jammer_track(sc: Scenario, gens: list[np.random.Generator], n_steps: int) -> np.ndarray:
    """Ground positions of a moving jammer at slots 0..n_steps (slot 0 = reset) for one episode per generator:
    (B, n_steps + 1, 3); z stays at the scenario's q_jammer z, slot length δ = ``sc.delta``.

    * ``gauss_markov``: ground velocity v_t = a v_{t-1} + sqrt(1 - a²) σ w_t, a = α^δ (α = ``jammer_memory`` per
      second), σ = ``jammer_speed_mps``/√2 per axis (RMS ground speed = jammer_speed_mps), v_0 ~ N(0, σ²I)
      (stationary from the start, zero mean: no drift); p_0 = q_jammer, p_t = p_{t-1} + δ v_t.
      Draws: w_0..w_{n_steps} as ``standard_normal((n_steps + 1, 2))`` of each generator.
    * ``patrol``: the circle of radius R = ``jammer_patrol_radius_m`` around q_jammer at constant speed
      v = ``jammer_speed_mps`` (arc length v δ per slot): p_t = q_J + R (cos φ_t, sin φ_t, 0), φ_t = φ_0 + s t δ v/R;
      φ_0 ~ U[0, 2π) and the direction s = ±1 (equally likely) are drawn per episode (``uniform(0, 2π)``, then
      ``uniform() < 0.5`` for s = -1).
    * ``static``: q_jammer in every slot (no draws).
    """
    b, dt = len(gens), sc.delta
    track = np.empty((b, n_steps + 1, 3))
    track[...] = sc.q_jammer
    if sc.jammer_motion == "gauss_markov":
        a = sc.jammer_memory ** dt
        sigma = sc.jammer_speed_mps / np.sqrt(2.0)
        w = np.stack([g.standard_normal((n_steps + 1, 2)) for g in gens]) if b else np.zeros((0, n_steps + 1, 2))
        v = np.empty_like(w)
        v[:, 0] = sigma * w[:, 0]
        innov = np.sqrt(max(1.0 - a * a, 0.0)) * sigma
        for t in range(1, n_steps + 1):
            v[:, t] = a * v[:, t - 1] + innov * w[:, t]
        v[:, 0] = 0.0  # p_0 = q_jammer: the first move is δ v_1
        track[:, :, :2] += dt * np.cumsum(v, axis=1)
    elif sc.jammer_motion == "patrol":
        phi0 = np.array([g.uniform(0.0, 2 * np.pi) for g in gens])
        sign = np.array([-1.0 if g.uniform() < 0.5 else 1.0 for g in gens])
        r = sc.jammer_patrol_radius_m
        phi = phi0[:, None] + sign[:, None] * (sc.jammer_speed_mps * dt / r) * np.arange(n_steps + 1)[None, :]
        track[:, :, 0] += r * np.cos(phi)
        track[:, :, 1] += r * np.sin(phi)
    return track


#: EVM ends: κ on the transmitter and on the receiver, κ_t = κ_r = κ, so the distortion factor is κ_t² + κ_r² = 2κ²
EVM_ENDS = 2.0


def sinr_from_powers(signal, jamming, noise, evm: float = 0.0):
    """γ = S / (J + σ² + 2κ² (S + J)): eq. (eq.snrsnr) with transceiver distortion noise (κ = ``evm``; 0 = the paper,
    S / (J + σ²) exactly).  The one SINR formula: :func:`sinr` (simulator), Dinkelbach's objective and the planner's
    surrogate (torch) use it, so it is plain arithmetic.

    Hardware impairments after Björnson, Hoydis, Kountouris, Debbah, "Massive MIMO systems with non-ideal hardware:
    energy efficiency, estimation, and capacity limits", IEEE Trans. Inf. Theory 60(11), 2014: transmitter distortion
    of power κ_t² x the transmit power passes the transmitter's channel (κ_t² S from the BS, κ_t² J from the jammer);
    receiver distortion has κ_r² x the received signal power (κ_r² (S + J)).  With κ_t = κ_r = κ (the same EVM at
    both ends, :data:`EVM_ENDS`) the SINR saturates at 1/(2κ²) as S grows: 18.9 dB at κ = 8 % (the 3GPP TS 38.104
    EVM limit for 64-QAM), 26.1 dB at 3.5 % (256-QAM).  Products of two distortions (κ_t² κ_r²) are dropped, as in
    the reference.
    """
    if evm == 0:
        return signal / (jamming + noise)
    return signal / (jamming + noise + EVM_ENDS * evm**2 * (signal + jamming))


def sinr(channels: dict[str, np.ndarray], theta: np.ndarray, p_bs_w: float, p_jam_w: float,
         noise_w: float, evm: float = 0.0) -> np.ndarray:
    """γ_U^t of eq. (eq.snrsnr): P_t|h_BU + h_RU^H Θ h_BR|² / (P_J|h_JU + h_RU^H Θ h_JR|² + σ²), plus the distortion
    noise of EVM κ = ``evm`` (:func:`sinr_from_powers`; pass the scenario's ``evm``, 0 = the paper).

    Computed in float64; numerator and denominator are scaled by 1/σ² first so no term is ~1e-20.
    theta: (..., N) phases (ignored where N = 0).  Returns (...,) linear SINR.
    """
    v = np.exp(1j * theta)
    ru = np.conj(channels["h_ru"]) * v
    sig = channels["h_bu"] + np.sum(ru * channels["h_br"], axis=-1)
    jam = channels["h_ju"] + np.sum(ru * channels["h_jr"], axis=-1)
    return sinr_from_powers((p_bs_w / noise_w) * np.abs(sig) ** 2, (p_jam_w / noise_w) * np.abs(jam) ** 2, 1.0, evm)


def quantise_phases(theta: np.ndarray, bits: int) -> np.ndarray:
    """The nearest of the 2^b levels 2πk/2^b (wrapped to [-π, π)) to each phase; ``bits = 0`` returns θ unchanged."""
    if bits == 0:
        return theta
    step = 2 * np.pi / 2**bits
    return (np.round(np.asarray(theta) / step) * step + np.pi) % (2 * np.pi) - np.pi


def rate(gamma: np.ndarray) -> np.ndarray:
    """R_U^t = log2(1 + γ_U^t), eq. (eq.everate), bit/s/Hz."""
    return np.log2(1.0 + gamma)
