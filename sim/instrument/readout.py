"""Source, detector and read-out chain: from a cone-averaged BRDF to a noisy reading.

For each reading and channel c (all SI units):

* source output s(t) = (1 - a_w exp(-(t - t_on)/τ_w)) (1 + d (t - t_on)/3600 s + a sin(2π t/P + φ0))
  (warm-up, linear ageing, slow wander), evaluated at the middle of the integration;
* optical power on the detector P = F̄ · Φ s(t) · η · cosθo · Ω, with Φ = E π r_b² the beam
  flux, η the fraction of the spot inside the field of view
  (:func:`sim.instrument.geometry.overfill_fraction`), θo the true (tilted-frame) detector
  angle and Ω = 2π(1 - cos δd); this is the BRDF definition dL = f_r dE with
  E = Φ cosθi / A_spot (Nicodemus et al., NBS Monograph 160, 1977, Eq. 3), integrated over
  the seen spot (Stover, *Optical Scattering*, 3rd ed. 2012, Eq. 1.1: P_s = f_r P_i Ω cosθs);
* current I = R_true P + I_dark; photo-electrons N ~ Poisson(I T / q) (shot noise), plus
  Gaussian amplifier noise σ_r = ε_r · FS of the range, then quantization to 2·FS / 2^bits
  and clipping at ±FS (saturation); the known dark current is subtracted;
* f_r estimate = (I - I_dark) / (R_nominal Φ cosθo_nominal Ω) with the encoder pose, so
  that responsivity error, tilt, drift and overfill show up as they would on a real
  machine; the monitor photodiode (before the shutter) reads I_m = g E s(t) with its own
  shot noise (normal approximation: its currents are > 1e-6 A) and the monitor-corrected
  value is f_r · g E / I_m.

The standard uncertainty reported is the noise model's σ evaluated at the *measured*
current: sqrt(q (I_meas + I_dark)/T + σ_r² + Δ²/12) over the conversion factor, combined in
quadrature with the monitor's relative noise for corrected values.

Auto-range picks, before integrating, the most sensitive decade range whose full scale
times the headroom exceeds the expected current (every range step costs the range-change
time), like the auto-range of a picoammeter.
"""

from __future__ import annotations

import math

from sim.instrument.geometry import overfill_fraction
from sim.instrument.rng import STREAM_DETECTOR, normal_pair, poisson
from sim.numerics import JIT, njit

#: Elementary charge (C), CODATA 2018 exact value.
ELEMENTARY_CHARGE = 1.602176634e-19

#: Flag bits of a reading.
FLAG_SATURATED, FLAG_BLIND, FLAG_UNSTABLE, FLAG_UNRESOLVED, FLAG_DARK = 1, 2, 4, 8, 16
FLAG_NAMES = {FLAG_SATURATED: "saturated", FLAG_BLIND: "blind", FLAG_UNSTABLE: "unstable",
              FLAG_UNRESOLVED: "unresolved", FLAG_DARK: "dark"}

# Indices into the packed parameter vector of :func:`readout_kernel`.
(P_TIME, P_T_ON, P_LAMP, P_SHUTTER, P_WARM_AMP, P_WARM_TAU, P_DRIFT, P_WANDER_AMP, P_WANDER_PERIOD,
 P_WANDER_PHASE, P_OMEGA, P_BEAM_R, P_FOV_R, P_DARK, P_SHOT, P_READ, P_ADC_STEP, P_FS_MAX, P_N_RANGES,
 P_INTEGRATION, P_READOUT, P_RANGE_TIME, P_HEADROOM, P_FIXED_RANGE, P_CORRECT) = range(25)
N_PARAMS = 25


@njit(inline="always", **JIT)
def source_factor(t, p):
    """Relative source output s(t) and the remaining warm-up deficit (see module docstring)."""
    age = t - p[P_T_ON]
    warm = p[P_WARM_AMP] * math.exp(-max(age, 0.0) / p[P_WARM_TAU])
    wander = p[P_WANDER_AMP] * math.sin(2.0 * math.pi * t / p[P_WANDER_PERIOD] + p[P_WANDER_PHASE])
    return (1.0 - warm) * (1.0 + p[P_DRIFT] * age / 3600.0 + wander), warm


@njit(inline="always", **JIT)
def _auto_range(current, p, full_scales):
    """Most sensitive range index whose headroom-scaled full scale reaches ``current``."""
    r = full_scales.shape[0] - 1
    while r > 0 and p[P_HEADROOM] * full_scales[r] < current:
        r -= 1
    return r


@njit(inline="always", **JIT)
def _convert(current, full_scale, p, z, seed, counter):
    """Noisy, quantized, clipped current; returns (measured, saturated).

    Above 64 expected electrons the shot and amplifier noise are one normal draw ``z`` with
    the summed variance (exact for the normal approximation); below, an exact Poisson draw
    plus ``z`` times the amplifier noise.
    """
    t_int = p[P_INTEGRATION]
    read = p[P_READ] * full_scale
    electrons = current * t_int / ELEMENTARY_CHARGE
    if p[P_SHOT] > 0.0 and electrons < 64.0:
        shot = poisson(electrons, seed, STREAM_DETECTOR, counter) * ELEMENTARY_CHARGE / t_int
        measured = shot + read * z
    else:
        shot_var = ELEMENTARY_CHARGE * current / t_int if p[P_SHOT] > 0.0 else 0.0
        measured = current + math.sqrt(shot_var + read * read) * z
    if p[P_ADC_STEP] > 0.0:
        step = p[P_ADC_STEP] * full_scale
        measured = step * math.floor(measured / step + 0.5)
    saturated = measured > full_scale or measured < -full_scale
    return min(max(measured, -full_scale), full_scale), saturated


@njit(inline="always", **JIT)
def _sigma(measured, full_scale, p):
    """Standard uncertainty (A) of a dark-subtracted current from the noise model."""
    var = 0.0
    if p[P_SHOT] > 0.0:
        var += ELEMENTARY_CHARGE * (max(measured, 0.0) + p[P_DARK]) / p[P_INTEGRATION]
    var += (p[P_READ] * full_scale) ** 2
    step = p[P_ADC_STEP] * full_scale
    var += step * step / 12.0
    return math.sqrt(var)


@njit(**JIT)
def readout_kernel(fbar, wi, wo, cos_nominal, blind, pre, flags_in, flux, resp_nom, resp_true, monitor_nom,
                   p, full_scales, ranges, seed, serial0, signal, raw, value, sigma, monitor, range_out, flags, stamp):
    """Sequential read-out of N readings (all channels); advances ``p[P_TIME]`` and ``ranges``.

    Shapes: fbar (N, C); wi, wo (N, 3) sample frame; cos_nominal, pre, stamp (N,);
    blind (N,) bool; flags_in, flags (N,) int64; flux, resp_nom, resp_true, monitor_nom,
    ranges (C,); full_scales (n_ranges,); signal, raw, value, sigma, monitor (N, C) float; range_out (N, C) int64.
    """
    n_ch = fbar.shape[1]
    lit = p[P_LAMP] > 0.0 and p[P_SHUTTER] > 0.0
    t_int = p[P_INTEGRATION]
    for k in range(fbar.shape[0]):
        flag = flags_in[k] | (0 if lit else FLAG_DARK) | (FLAG_BLIND if blind[k] else 0)
        t = p[P_TIME] + pre[k]
        lamp, warm = source_factor(t + 0.5 * t_int, p)
        fill = overfill_fraction(wi[k, 0], wi[k, 1], wi[k, 2], wo[k, 0], wo[k, 1], wo[k, 2], p[P_BEAM_R], p[P_FOV_R])
        geo = fill * max(wo[k, 2], 0.0) * p[P_OMEGA] * (0.0 if (blind[k] or not lit) else 1.0)
        steps = 0
        for c in range(n_ch):
            expected = resp_true[c] * fbar[k, c] * flux[c] * lamp * geo + p[P_DARK]
            r = _auto_range(expected, p, full_scales) if p[P_FIXED_RANGE] < 0.0 else int(p[P_FIXED_RANGE])
            steps = max(steps, abs(r - ranges[c]))
            ranges[c] = r
        if steps > 0:
            t += steps * p[P_RANGE_TIME]
            lamp, warm = source_factor(t + 0.5 * t_int, p)
        if p[P_LAMP] > 0.0 and warm > 1e-3:
            flag |= FLAG_UNSTABLE
        lamp = lamp if p[P_LAMP] > 0.0 else 0.0
        stamp[k] = t
        for c in range(n_ch):
            fs = full_scales[ranges[c]]
            counter = (serial0 + k) * n_ch + c
            z_det, z_mon = normal_pair(seed, STREAM_DETECTOR, counter)
            current = resp_true[c] * fbar[k, c] * flux[c] * lamp * geo + p[P_DARK]
            measured, saturated = _convert(current, fs, p, z_det, seed, counter)
            if saturated:
                flag |= FLAG_SATURATED
            sub = measured - p[P_DARK]
            scale = resp_nom[c] * flux[c] * cos_nominal[k] * p[P_OMEGA]
            signal[k, c] = sub
            raw[k, c] = sub / scale
            u_raw = _sigma(sub, fs, p) / scale
            mon = monitor_nom[c] * lamp
            rel_mon = 0.0
            if p[P_SHOT] > 0.0 and mon > 0.0:
                rel_mon = math.sqrt(ELEMENTARY_CHARGE / (mon * t_int))
                mon *= 1.0 + rel_mon * z_mon
            monitor[k, c] = mon
            if p[P_CORRECT] > 0.0 and mon > 0.0:
                ratio = monitor_nom[c] / mon
                value[k, c] = raw[k, c] * ratio
                sigma[k, c] = math.sqrt((u_raw * ratio) ** 2 + (value[k, c] * rel_mon) ** 2)
            else:
                value[k, c] = raw[k, c]
                sigma[k, c] = u_raw
            range_out[k, c] = ranges[c]
        flags[k] = flag
        p[P_TIME] = t + t_int + p[P_READOUT]


def flag_names(bits: int) -> frozenset[str]:
    """The names of the flags set in ``bits``."""
    return frozenset(name for bit, name in FLAG_NAMES.items() if bits & bit)
