"""Metrics core figures (prints, asserts nothing).

Usage (from the repository root): ``python benchmarks/bench_metrics.py``
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'flap_force_control'))

from flap_force_control.metrics import MetricsAccumulator, WindowedMetrics, tracking_metrics  # noqa: E402


def timed(fn, repeat=5):
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    rng = np.random.default_rng(0)
    n = 1_000_000
    t = np.arange(n) * 1e-3
    r = 70 + 60 * np.sin(np.pi * t)
    y = r + rng.normal(0, 1, n)
    u = 5 + rng.normal(0, 0.3, n)
    lim = rng.uniform(size=n) < 0.05

    dt = timed(lambda: tracking_metrics(t, r, y, u, lim, settle_time=0.5), 3)
    print(f'tracking_metrics, {n:,} samples: {dt * 1e3:.0f} ms ({n / dt / 1e6:.1f} M samples/s)')

    def stream():
        acc = MetricsAccumulator(settle_time=0.5)
        for k in range(0, n, 4096):
            acc.add(t[k:k + 4096], r[k:k + 4096], y[k:k + 4096], u[k:k + 4096], lim[k:k + 4096])
        return acc.result()
    dt = timed(stream, 3)
    print(f'MetricsAccumulator, chunks of 4096: {dt * 1e3:.0f} ms ({n / dt / 1e6:.1f} M samples/s)')

    w = WindowedMetrics(1.0)
    m = 5000
    t0 = time.perf_counter()
    for k in range(m):
        w.add(t[k], r[k], y[k], u[k], bool(lim[k]))
    dt_add = (time.perf_counter() - t0) / m
    dt_c = timed(w.compute, 20)
    print(f'WindowedMetrics(1 s) at 1 kHz: add() {dt_add * 1e6:.1f} us per sample, '
          f'compute() over {w.compute().samples} samples {dt_c * 1e3:.2f} ms')


if __name__ == '__main__':
    main()
