"""Pitch-attitude bandwidth and phase delay from a frequency sweep, with the estimate's own scatter.

Transparency of a safety filter inside the envelope means that the pilot flies the same aircraft with and
without it.  The handling-qualities measure of that is the attitude bandwidth criterion of MIL-STD-1797A
(section 4.2.1.2, after Hoh et al.): from the frequency response ``theta / delta`` of the pitch attitude to
the pitch stick,

* ``omega_180``: the frequency where the phase is -180 deg;
* ``omega_bw_phase``: where the phase is -135 deg (45 deg of phase margin for a pilot closing the loop
  with a pure gain); ``omega_bw_gain``: where the gain is 6 dB above the gain at ``omega_180`` (6 dB of
  gain margin); ``omega_bw`` the smaller of the two;
* the phase delay ``tau_p = -(phi(2 omega_180) + 180 deg) / (2 omega_180)`` [s] (phi in rad).

Estimation (:func:`frequency_response`): a single sweep (the ``chirp`` source) is non-stationary, so the
spectra are not Welch-averaged over time segments (each would hold a different band) but computed over the
whole record (Hann-tapered) and smoothed over ``n_avg`` neighbouring frequency bins.  The coherence
``gamma^2 = |S_yu|^2 / (S_uu S_yy)`` and the number of averages give the random error of the estimate
(Bendat & Piersol, Random Data, ch. 9): ``sigma_phi = sqrt((1 - gamma^2) / (2 n_avg gamma^2))`` [rad] and
``sigma_|H| / |H|`` the same.  :func:`attitude_bandwidth` propagates them through the crossings
(``sigma_omega = sigma_phi / |d phi / d omega|``, the same for the gain crossing in dB) and ``tau_p``; two
runs agree within the estimates' scatter when their difference is below ``k`` times the combined standard
deviations (:func:`agree`).

The stick sign: a pitch stick whose negative is nose-up (JSBSim's ``fcs/elevator-cmd-norm``) is taken with
``input_sign = -1``, so that the low-frequency phase of ``theta / delta`` is that of an integrator (-90 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["BandwidthEstimate", "FrequencyResponse", "agree", "attitude_bandwidth", "frequency_response"]


@dataclass(frozen=True)
class FrequencyResponse:
    """``H(f) = Y / U`` on ``f`` [Hz] with its coherence and the standard deviations of phase [rad] and
    log-gain [relative]."""

    f: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    sigma_phase: np.ndarray
    n_avg: int

    @property
    def omega(self) -> np.ndarray:
        return 2.0 * np.pi * self.f

    @property
    def gain_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.H))

    @property
    def phase(self) -> np.ndarray:
        """Unwrapped phase [rad]."""
        return np.unwrap(np.angle(self.H))


def frequency_response(t, u, y, *, f_lo: float, f_hi: float, n_avg: int = 9, input_sign: float = 1.0,
                       detrend: bool = True) -> FrequencyResponse:
    """The frequency response of ``y`` to ``u`` on ``[f_lo, f_hi]`` Hz from one sweep (module docstring).

    ``t`` must be uniformly sampled.  The means (and, with ``detrend``, linear trends) are removed first.
    """
    t = np.asarray(t, float)
    u = input_sign * np.asarray(u, float)
    y = np.asarray(y, float)
    if t.ndim != 1 or t.size < 16 or u.shape != t.shape or y.shape != t.shape:
        raise ConfigurationError("frequency_response needs matching 1-D arrays of at least 16 samples")
    dt = np.diff(t)
    if np.ptp(dt) > 1e-6 * dt.mean():
        raise ConfigurationError("frequency_response needs uniformly sampled data")
    if not (0 < f_lo < f_hi):
        raise ConfigurationError(f"frequency_response: need 0 < f_lo < f_hi, got {f_lo}, {f_hi}")
    n_avg = int(n_avg)
    if n_avg < 1 or n_avg % 2 == 0:
        raise ConfigurationError(f"frequency_response: n_avg must be a positive odd number, got {n_avg}")

    def prep(x):
        x = x - x.mean()
        if detrend:
            x = x - np.polyval(np.polyfit(t - t[0], x, 1), t - t[0])
        return x * np.hanning(x.size)
    U = np.fft.rfft(prep(u))
    Y = np.fft.rfft(prep(y))
    f = np.fft.rfftfreq(t.size, dt.mean())
    k = np.ones(n_avg) / n_avg
    Suu = np.convolve(np.abs(U) ** 2, k, mode="same")
    Syy = np.convolve(np.abs(Y) ** 2, k, mode="same")
    Syu = np.convolve(Y * np.conj(U), k, mode="same")
    sel = (f >= f_lo) & (f <= f_hi) & (Suu > 0)
    if sel.sum() < 4:
        raise ConfigurationError(f"frequency_response: fewer than 4 frequency bins in [{f_lo}, {f_hi}] Hz")
    H = Syu[sel] / Suu[sel]
    coh = np.clip(np.abs(Syu[sel]) ** 2 / (Suu[sel] * Syy[sel]), 1e-12, 1.0)
    sig = np.sqrt((1.0 - coh) / (2.0 * n_avg * coh))
    return FrequencyResponse(f=f[sel], H=H, coherence=coh, sigma_phase=sig, n_avg=n_avg)


@dataclass(frozen=True)
class BandwidthEstimate:
    """MIL-STD-1797A attitude bandwidth figures [rad/s, s] and their standard deviations."""

    omega_180: float
    omega_bw_phase: float
    omega_bw_gain: float
    omega_bw: float
    tau_p: float
    sigma_omega_bw: float
    sigma_tau_p: float
    limited_by: str

    def as_dict(self, prefix: str = "") -> dict[str, float]:
        return {f"{prefix}{k}": float(getattr(self, k)) for k in
                ("omega_180", "omega_bw_phase", "omega_bw_gain", "omega_bw", "tau_p", "sigma_omega_bw",
                 "sigma_tau_p")}


def _crossing(w: np.ndarray, x: np.ndarray, level: float) -> tuple[float, int]:
    """First ``w`` where ``x`` falls through ``level`` (linear between bins) and the bin index before it."""
    below = np.flatnonzero((x[:-1] >= level) & (x[1:] < level))
    if below.size == 0:
        return math.nan, -1
    i = int(below[0])
    w0, w1, x0, x1 = w[i], w[i + 1], x[i], x[i + 1]
    return float(w0 + (level - x0) * (w1 - w0) / (x1 - x0)), i


def attitude_bandwidth(fr: FrequencyResponse) -> BandwidthEstimate:
    """The bandwidth criterion's figures of ``theta / delta`` (see the module docstring).

    The phase is unwrapped and shifted by a multiple of 360 deg so that its low-frequency end lies in
    (-270, 90] deg.  A figure whose crossing is outside the analysed band is nan.
    """
    w = fr.omega
    ph = np.degrees(fr.phase)
    ph = ph - 360.0 * np.round((ph[0] + 90.0) / 360.0)
    g = fr.gain_db
    sig_deg = np.degrees(fr.sigma_phase)
    w180, i180 = _crossing(w, ph, -180.0)
    w135, i135 = _crossing(w, ph, -135.0)
    if math.isfinite(w180):
        g180 = float(np.interp(w180, w, g))
        wg, ig = _crossing(w, g, g180 + 6.0)
    else:
        wg, ig = math.nan, -1
    cands = [(w135, "phase"), (wg, "gain")]
    finite = [c for c in cands if math.isfinite(c[0])]
    wbw, lim = min(finite) if finite else (math.nan, "none")

    def slope(x, i):
        return abs((x[i + 1] - x[i]) / (w[i + 1] - w[i])) if i >= 0 else math.nan
    if lim == "phase":
        s_w = float(np.interp(w135, w, sig_deg)) / max(slope(ph, i135), 1e-12)
    elif lim == "gain":
        # the gain's random error in dB: 20 log10(e) sigma_|H| / |H|
        s_w = 8.686 * float(np.interp(wg, w, fr.sigma_phase)) / max(slope(g, ig), 1e-12)
    else:
        s_w = math.nan
    if math.isfinite(w180) and 2 * w180 <= w[-1]:
        p2 = float(np.interp(2 * w180, w, ph))
        tau = -math.radians(p2 + 180.0) / (2 * w180)
        s_tau = math.radians(float(np.interp(2 * w180, w, sig_deg))) / (2 * w180)
    else:
        tau = s_tau = math.nan
    return BandwidthEstimate(omega_180=w180, omega_bw_phase=w135, omega_bw_gain=wg, omega_bw=wbw, tau_p=tau,
                             sigma_omega_bw=s_w, sigma_tau_p=s_tau, limited_by=lim)


def agree(a: BandwidthEstimate, b: BandwidthEstimate, k: float = 2.0) -> dict[str, bool]:
    """Whether two estimates' ``omega_bw`` and ``tau_p`` differ by less than ``k`` combined standard deviations.

    A difference of exactly zero agrees whatever the scatter (two identical responses).
    """
    out = {}
    for name, sname in (("omega_bw", "sigma_omega_bw"), ("tau_p", "sigma_tau_p")):
        x, y = getattr(a, name), getattr(b, name)
        s = math.hypot(getattr(a, sname), getattr(b, sname))
        out[name] = bool(x == y or (math.isfinite(x) and math.isfinite(y) and abs(x - y) <= k * s))
    return out
