"""Evaluation throughput of ``SpatialModel.predict`` against scipy, per component summed.

Target (issue 3): at least 5 million points per second. 10 million random points in the
machine's volume, evaluated in chunks of 1 million. Baseline, in the same run: the six fitted
components as ``scipy.interpolate.PPoly`` objects (exactly the same piecewise polynomials,
coefficients converted from the normalised local variable to ``(x - x_i)`` powers), each
evaluated on its axis (positions clipped to its travel, the model's 'hold') and summed per
direction. Both results are checked to agree to 1e-9 um.

    uv run python -m benchmarks.spatial [--points 10000000] [--chunk 1000000] [--method lsq] [--seed 1]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

#: Issue 3: SpatialModel.predict at no less than this many points per second.
TARGET_POINTS_PER_S = 5e6
_AX = {"X": 0, "Y": 1, "Z": 2}


def scipy_components(model) -> dict:
    """name -> (scipy PPoly, lo, hi) equivalent to each fitted component's PiecewisePoly."""
    from scipy.interpolate import PPoly

    out = {}
    for name, f in model.components.items():
        b, cu = f.shape.breaks_mm, f.shape.coef_um
        k = cu.shape[1] - 1
        h = np.diff(b)
        c = (cu / h[:, None] ** np.arange(k, -1, -1)[None, :]).T  # u^j c_j -> (x - x_i)^j c_j / h^j
        out[name] = (PPoly(c, b, extrapolate=True), b[0], b[-1])
    return out


def scipy_predict(comps, x, y, z):
    pos = (x, y, z)
    out = [np.zeros(x.size), np.zeros(x.size), np.zeros(x.size)]
    for name, (pp, lo, hi) in comps.items():
        out[_AX[name[1]]] += pp(np.clip(pos[_AX[name[0]]], lo, hi))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--chunk", type=int, default=1_000_000)
    ap.add_argument("--method", default="lsq")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)

    import fitting
    from simulator import default_plan, measure, paper_machine

    spec = paper_machine(np.random.default_rng(a.seed))
    t = measure(spec, default_plan(spec), np.random.default_rng([a.seed, 1]))
    cols = {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}
    model = fitting.fit_machine(cols, a.method).model
    comps = scipy_components(model)
    rng = np.random.default_rng([a.seed, 2])
    lo = np.array([spec.travel_mm[c][0] for c in "XYZ"])
    hi = np.array([spec.travel_mm[c][1] for c in "XYZ"])
    nb = {c: model.components[c].shape.breaks_mm.size for c in model.components}
    print(f"model: paper machine, method {a.method}, breakpoints per component {nb}; "
          f"{a.points:,} random points in chunks of {a.chunk:,}")

    chunks = []
    for s in range(0, a.points, a.chunk):
        n = min(a.chunk, a.points - s)
        chunks.append(lo + rng.random((n, 3)) * (hi - lo))
    cols3 = [(np.ascontiguousarray(P[:, 0]), np.ascontiguousarray(P[:, 1]), np.ascontiguousarray(P[:, 2]))
             for P in chunks]
    # agreement check on the first chunk (also warms both paths up)
    r1 = model.predict(*cols3[0])
    r2 = scipy_predict(comps, *cols3[0])
    err = max(float(np.max(np.abs(u - v))) for u, v in zip(r1, r2))
    if err > 1e-9:
        raise SystemExit(f"benchmark invalid: SpatialModel and scipy differ by {err:g} um")

    def bench(fn):
        t0 = time.perf_counter()
        for x, y, z in cols3:
            fn(x, y, z)
        return time.perf_counter() - t0

    t_model = bench(model.predict)
    t_scipy = bench(lambda x, y, z: scipy_predict(comps, x, y, z))
    pps_m, pps_s = a.points / t_model, a.points / t_scipy
    print(f"scipy PPoly x 6, summed    : {t_scipy:7.2f} s  {pps_s:14,.0f} points/s  (baseline)")
    print(f"SpatialModel.predict       : {t_model:7.2f} s  {pps_m:14,.0f} points/s  ratio {pps_m / pps_s:.2f}")
    print(f"max |difference| on 1st chunk: {err:.2e} um")
    print(f"target: >= {TARGET_POINTS_PER_S / 1e6:.0f} million points/s: {'met' if pps_m >= TARGET_POINTS_PER_S else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
