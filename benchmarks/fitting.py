"""Fitting throughput: all six components of one machine and of a fleet, per method, against
scipy's ``make_splrep`` on the same data in the same run.

Target (issue 3): a 1 000-machine fleet refit (default method ``lsq``) in under a minute on
this machine. Measurement tables are simulated once, before any timing, for a pool of distinct
random machines (default campaign of :func:`simulator.default_plan`); the fleet cycles through the pool.

Baseline: per component, each run detrended by its own least-squares line and the points
averaged per target (FITPACK needs distinct abscissae; done before timing, whereas the
Truerail fits time their own preparation), then ``scipy.interpolate.make_splrep(p, e,
w=sqrt(count), s=G * sigma^2)`` (G targets; sigma = the component's noise estimate, computed
before timing; s = G sigma^2 is the expected weighted residual sum of squares of a fit at the
noise floor, i.e. the same error target as lsq).

BLAS threads are pinned to 1 before numpy is imported (small problems: threading only costs);
the fleet runs in 1 process and in a 2-process pool (concurrent.futures).

    uv run python -m benchmarks.fitting [--machines 1000] [--serial 200] [--pool 24] [--seed 1]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

#: Issue 3: a 1 000-machine fleet refit in under this many seconds.
TARGET_FLEET_S = 60.0
TARGET_FLEET_MACHINES = 1000
METHODS = ("lsq", "bspline", "poly7", "linear")
_COLS = ("machine_id", "run_id", "test", "axis", "direction", "x_mm", "y_mm", "z_mm", "error_um", "travel")

_POOL: list = []


def simulate_pool(n: int, seed: int) -> list[dict]:
    """Straightness columns of ``n`` distinct random machines (one default campaign each)."""
    from simulator import default_plan, measure, random_machine

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        spec = random_machine(f"B{i:03d}", rng)
        t = measure(spec, default_plan(spec), np.random.default_rng([seed, i]))
        cols = {k: t.column(k).to_numpy(zero_copy_only=False) for k in _COLS}
        keep = cols["test"] == "straightness"
        out.append({k: v[keep] for k, v in cols.items()})
    return out


def splrep_inputs(pool: list[dict]) -> list[list[tuple]]:
    """Per machine, per component: (p sorted, e detrended per run, s = n sigma^2)."""
    import fitting
    from fitting.evaluate import run_detrended_target_means

    out = []
    for cols in pool:
        mf = fitting.fit_machine(cols, "lsq")
        comp = np.char.add(cols["axis"].astype("U1"), cols["direction"].astype("U1"))
        items = []
        for c in fitting.COMPONENTS:
            idx = np.flatnonzero(comp == c)
            p = cols[f"{c[0].lower()}_mm"][idx].astype(float)
            # FITPACK needs distinct abscissae: targets averaged (weights sqrt(count), so that
            # sum w^2 (g - mean)^2 has expectation G sigma^2 at the noise floor)
            centres, zbar, cnt = run_detrended_target_means(p, cols["error_um"][idx], cols["run_id"][idx])
            items.append((centres, zbar, np.sqrt(cnt), centres.size * mf.components[c].noise_um ** 2))
        out.append(items)
    return out


def _init(pool):
    global _POOL
    _POOL = pool


def _fit_range(args):
    method, idx = args
    import fitting

    for i in idx:
        fitting.fit_machine(_POOL[i % len(_POOL)], method)
    return len(idx)


def _splrep_range(args):
    _, idx = args
    from scipy.interpolate import make_splrep

    for i in idx:
        for p, z, w, s in _POOL[i % len(_POOL)]:
            make_splrep(p, z, w=w, s=s)
    return len(idx)


def time_serial(fn, pool, method, n) -> float:
    _init(pool)
    fn((method, range(min(2, n))))  # warm-up (imports, caches)
    t0 = time.perf_counter()
    fn((method, range(n)))
    return time.perf_counter() - t0


def time_parallel(fn, pool, method, n, workers=2) -> float:
    chunks = [range(k, n, workers * 8) for k in range(workers * 8)]  # interleaved, balanced
    with ProcessPoolExecutor(workers, initializer=_init, initargs=(pool,)) as ex:
        list(ex.map(fn, [(method, range(2))] * workers))  # warm-up every worker
        t0 = time.perf_counter()
        done = sum(ex.map(fn, [(method, c) for c in chunks]))
        dt = time.perf_counter() - t0
    assert done == n
    return dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=TARGET_FLEET_MACHINES, help="fleet size (2-process runs)")
    ap.add_argument("--serial", type=int, default=200, help="machines timed in 1 process (scaled to the fleet)")
    ap.add_argument("--pool", type=int, default=24, help="distinct simulated machines reused by the fleet")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--methods", default=",".join(METHODS))
    a = ap.parse_args(argv)
    methods = [m for m in a.methods.split(",") if m]

    t0 = time.perf_counter()
    pool = simulate_pool(a.pool, a.seed)
    sim_s = time.perf_counter() - t0
    n_pts = np.mean([c["error_um"].size for c in pool])
    t0 = time.perf_counter()
    spl_pool = splrep_inputs(pool)
    print(f"pool: {a.pool} random machines, {n_pts:.0f} straightness points each (simulated in {sim_s:.1f} s, "
          f"baseline inputs {time.perf_counter() - t0:.1f} s; excluded from timings); fleet {a.machines} machines, "
          f"1-process timings on {min(a.serial, a.machines)} machines scaled to the fleet")
    n1 = min(a.serial, a.machines)
    rows = {}
    for name, fn, data in [("scipy make_splrep", _splrep_range, spl_pool)] + [(m, _fit_range, pool) for m in methods]:
        s1 = time_serial(fn, data, name, n1) * a.machines / n1
        s2 = time_parallel(fn, data, name, a.machines)
        rows[name] = (s1, s2)
    base1, base2 = rows["scipy make_splrep"]
    print(f"{'method':18s}{'1 machine ms':>13s}{'per comp ms':>12s}{'fleet 1-proc s':>15s}{'fleet 2-proc s':>15s}"
          f"{'ratio to baseline':>19s}")
    for name, (s1, s2) in rows.items():
        ms = s1 / a.machines * 1e3
        print(f"{name:18s}{ms:13.2f}{ms / 6:12.3f}{s1:15.2f}{s2:15.2f}{s2 / base2:19.2f}"
              + ("  (baseline)" if name.startswith("scipy") else ""))
    if "lsq" in rows:
        fleet_s = rows["lsq"][1] * TARGET_FLEET_MACHINES / a.machines
        print(f"target: {TARGET_FLEET_MACHINES} machines refit (lsq, 2 processes) in < {TARGET_FLEET_S:.0f} s: "
              f"{fleet_s:.1f} s {'met' if fleet_s < TARGET_FLEET_S else 'NOT met'}"
              + ("" if a.machines == TARGET_FLEET_MACHINES else f" (scaled from {a.machines} machines)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
