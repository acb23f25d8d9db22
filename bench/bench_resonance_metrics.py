"""Benchmark (not a test): cost of the resonance analysis on records of the study's size.

    python3 bench/bench_resonance_metrics.py [--samples 100000] [--layers 60] [--repeat 3]

Synthetic records (no engine): ``--layers`` layers sampled ``--samples`` times; times the
stepped-sine lock-in of every neighbouring pair at once (:func:`strain_profile`), the broadband
H1 of every pair at once (:func:`transfer_function` with a (T, P) output), and the peak fits of a
three-mode curve on that record's frequency grid. Prints the best of ``--repeat`` wall times per step.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from demxval.adapters.results import LayerSeries
from demxval.metrics.modes import strain_profile
from demxval.metrics.peaks import find_resonances, single_mode
from demxval.metrics.spectra import transfer_function

DT, EVERY, L = 8e-8, 20, 12e-3


def records(samples: int, layers: int, f: float, seed: int = 0):
    """Layers of a column moving as sin(k x) at frequency f, with noise; and a drive record."""
    t = np.arange(samples) * DT * EVERY
    x = (np.arange(layers) + 0.5) * L / layers
    k = 3 * math.pi / (2 * L)
    rng = np.random.default_rng(seed)
    u = 1e-9 * np.cos(k * x)[None, :] * np.sin(2 * math.pi * f * t)[:, None]
    pos = x[None, :] + u + 1e-11 * rng.standard_normal((samples, layers))
    series = LayerSeries(1, np.arange(samples) * EVERY, t, np.column_stack([x - 1e-4, x + 1e-4]),
                         np.full(layers, 100), pos)
    drive = 1e-9 * np.sin(2 * math.pi * f * t) / L
    return series, drive


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--layers", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    f = 22.5e3
    series, drive = records(a.samples, a.layers, f)
    eps = np.diff(series.position, axis=1) / np.diff(series.position.mean(axis=0))
    fs = 1.0 / (DT * EVERY)
    freq = np.fft.rfftfreq(a.samples - 1, 1.0 / fs)
    band = freq[(freq >= 3e3) & (freq <= 80e3)]
    curve = sum(single_mode(band, fn, 6.0, 1.0) for fn in (7.5e3, 22.5e3, 37.5e3))
    curve = curve + 0.01 * np.random.default_rng(1).standard_normal(len(band))
    rows = [
        (f"strain_profile: lock-in of {a.layers - 1} pairs x {a.samples} samples",
         best(lambda: strain_profile(series, f, 0.0, L), a.repeat)),
        (f"transfer_function: H1 of {a.layers - 1} outputs x {a.samples} samples",
         best(lambda: transfer_function(drive, eps, fs), a.repeat)),
        (f"find_resonances on one H1 curve (3-80 kHz, {len(band)} bins, three modes)",
         best(lambda: find_resonances(band, curve), a.repeat)),
    ]
    for name, sec in rows:
        print(f"{sec * 1e3:9.1f} ms  {name}")


if __name__ == "__main__":
    main()
