"""Synthetic records for the resonance metrics: a damped 1D column whose modes are known exactly.

The column (0 <= x <= L, x from the servo wall, the top wall at x = L driven by d(t) into the
particles, so u(L, t) = -d(t)) is written in modal form: u = u_L(t) + sum_n q_n(t) cos(k_n x),
k_n = (2n - 1) pi / (2L), each mode a viscously damped oscillator driven by the wall's
acceleration, q_n'' + (w_n / Q) q_n' + w_n^2 q_n = -beta_n u_L'', beta_n = 2 (-1)^(n+1) / (k_n L)
(the projection of a uniform acceleration on cos(k_n x)). Its poles are exactly w_n = k_n c, so
the resonance frequencies are (2n - 1) c / (4L) and the quality factors Q: the truth the tests
compare against. The time records are integrated by exact discretisation of each mode
(scipy.signal.cont2discrete, first-order hold: exact for a piecewise-linear input) at the DEM
timestep and sampled every 20 steps, as a layer probe would.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from demxval.adapters.results import LayerSeries
from demxval.metrics.spectra import chirp_displacement

L = 12e-3          # sample height [m]
C = 360.0          # wave speed [m/s]: f1 = C / (4 L) = 7.5 kHz
DT = 8e-8          # DEM timestep [s]
EVERY = 20         # steps between samples
NMODES = 12
TRUE_F = tuple((2 * n - 1) * C / (4 * L) for n in (1, 2, 3))  # 7.5, 22.5, 37.5 kHz


def _modes(q: float, nmodes: int = NMODES):
    for n in range(1, nmodes + 1):
        k = (2 * n - 1) * math.pi / (2 * L)
        yield k, k * C, 2.0 * (-1) ** (n + 1) / (k * L), q


def displacement_amplitude(x, f: float, q: float) -> np.ndarray:
    """Complex u(x) per unit u_L at frequency f (steady state): 1 + sum beta w^2 cos(k x) / D."""
    w = 2 * math.pi * f
    x = np.asarray(x, float)
    out = np.ones_like(x, dtype=complex)
    for k, wn, beta, qq in _modes(q):
        out += beta * w * w * np.cos(k * x) / (wn * wn - w * w + 1j * w * wn / qq)
    return out


def pair_response(f, x1: float, x2: float, q: float) -> np.ndarray:
    """Exact H(f) = eps_pair / (u_L / L) of the modal column (complex)."""
    f = np.atleast_1d(np.asarray(f, float))
    return np.array([L * (displacement_amplitude(x2, fi, q) - displacement_amplitude(x1, fi, q)) / (x2 - x1)
                     for fi in f]).ravel()


def chirp_record(q: float = 6.0, x1: float = 0.2 * L, x2: float = 0.4 * L, f0: float = 3e3, f1: float = 80e3,
                 duration: float = 3e-3, ring: float = 1e-3, velocity: float = 1e-4):
    """(t, x = u_L / L, y = pair strain) of the chirp of the study, sampled every EVERY steps."""
    n = int(round((duration + ring) / DT)) + 1
    t = np.arange(n) * DT
    x = chirp_displacement(t, f0, f1, duration, velocity=velocity) / L
    y = np.zeros(n)
    for k, wn, beta, qq in _modes(q):
        shape = (np.cos(k * x2) - np.cos(k * x1)) / (x2 - x1) * L
        num, den, _ = signal.cont2discrete(([-beta * shape, 0.0, 0.0], [1.0, wn / qq, wn * wn]), DT, method="foh")
        y += signal.lfilter(np.squeeze(num), den, x)
    return t[::EVERY], x[::EVERY], y[::EVERY]


def layer_series(f: float, amplitude: float, q: float, centres, periods: float = 100.0, noise: float = 0.0,
                 drift: float = 0.0, seed: int = 0, half_width: float = 1e-4, flip: bool = False) -> LayerSeries:
    """A stepped-sine stage at frequency f: layer mean positions over `periods` drive periods.

    The top wall is driven d = amplitude sin(w t) into the particles (u_L = -d); layer j at height
    x_j moves by Im(-amplitude U(x_j) e^{i w t}), plus a slow linear drift (compaction) of
    `drift` metres over the stage (proportional to height) and white noise of `noise` metres.
    ``flip`` puts the servo wall at the top (coordinate = L - x).
    """
    centres = np.asarray(centres, float)
    steps = np.arange(0, int(round(periods / (f * DT))) + 1, EVERY)
    t = steps * DT
    u = -amplitude * displacement_amplitude(centres, f, q)
    pos = centres + np.imag(u[None, :] * np.exp(2j * math.pi * f * t)[:, None])
    pos = pos + drift * (t / t[-1])[:, None] * centres[None, :] / L
    if noise:
        pos = pos + noise * np.random.default_rng(seed).standard_normal(pos.shape)
    if flip:
        pos, centres = L - pos, L - centres
    bounds = np.column_stack([centres - half_width, centres + half_width])
    return LayerSeries(1, steps, t, bounds, np.full(len(centres), 120), pos)


def chirp_layers(q: float = 6.0, centres=None, f0: float = 3e3, f1: float = 80e3, duration: float = 3e-3,
                 ring: float = 1e-3, velocity: float = 1e-4) -> tuple[np.ndarray, np.ndarray, LayerSeries]:
    """(t, drive d(t) into the particles [m], LayerSeries of layer mean positions at ``centres``) of the
    modal column under the study's chirp, sampled every EVERY steps: u(x) = u_L + sum q_n cos(k_n x)."""
    centres = (np.arange(11) + 0.5) * L / 11 if centres is None else np.asarray(centres, float)
    n = int(round((duration + ring) / DT)) + 1
    t = np.arange(n) * DT
    d = chirp_displacement(t, f0, f1, duration, velocity=velocity)
    u = np.repeat(-d[:, None], len(centres), axis=1)
    for k, wn, beta, qq in _modes(q):
        num, den, _ = signal.cont2discrete(([-beta, 0.0, 0.0], [1.0, wn / qq, wn * wn]), DT, method="foh")
        u += signal.lfilter(np.squeeze(num), den, -d)[:, None] * np.cos(k * centres)[None, :]
    steps = np.arange(n)[::EVERY]
    pos = centres[None, :] + u[::EVERY]
    bounds = np.column_stack([centres - L / 22, centres + L / 22])
    return t[::EVERY], d[::EVERY], LayerSeries(1, steps, t[::EVERY], bounds, np.full(len(centres), 80), pos)
