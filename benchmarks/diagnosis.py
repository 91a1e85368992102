"""Closed-loop diagnosis time per machine, against the straightness-only fit of the same data.

Target (issue: closed-loop diagnosis): one machine's diagnosis (one default campaign of
:func:`simulator.default_plan`, all runs: straightness, diagonals, cutting) in under 2 s on this
machine. Machines are random (:func:`simulator.random_machine`) with the fleet's random mix of
effects (:func:`simulator.random_effects`: 30 % clean, else 1-3 effects), simulated before any
timing. Each diagnosis (and each baseline fit) is timed ``--repeat`` times (default 3) after one
untimed warm-up machine (imports, caches), and its best time kept (``timeit``'s advice: the
others measure the machine's other tenants; on this 2-core VM single timings of the same
diagnosis ranged 1.4-2.2 s).

Memory: the peak of Python and numpy allocations (``tracemalloc``) of one diagnosis and of its
baseline fit, on the first machine, in an untimed pass. Target: under
:data:`MEMORY_TARGET_GIB` per diagnosis, so that the Dagster run queue's 4 concurrent runs
(dagster.yaml) fit in this machine's 24 GiB with room for the webserver and the warehouse.
``--targets N`` measures a dense campaign instead (every axis N targets: e.g. 1 000 over a 6-14 m
axis is 6-14 mm spacing, 40 000-150 000 points); the time target is for the default campaign.
``--time-correlated RHO`` adds AR(1) noise of lag-1 RHO along every run, in time order, with the
machine's own noise sd (air turbulence in the beam path): the diagnosis then runs a second time
with each reading's share of information (diagnosis.core._time_correlation_info), which this
measures.

Baseline, measured in the same run on the same machines: ``fitting.fit_machine`` (default method)
on the machine's straightness rows, the straightness-only model the diagnosis starts from.

BLAS threads: one by default, as the ``truerail`` command and the Dagster code location pin them
(cli/__init__.py: the many small solves only contend with more; measured 0.66 s mean vs 2.8 s with
the machine's default threads on 2 cores); ``--threads N`` sets ``OMP_NUM_THREADS`` /
``OPENBLAS_NUM_THREADS`` / ``MKL_NUM_THREADS`` = N before numpy loads, ``--threads 0`` leaves the
environment alone.

    uv run python -m benchmarks.diagnosis [--machines 10] [--seed 1] [--threads N] [--targets N] [--repeat 3]
                                          [--time-correlated RHO]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

#: Issue target: seconds per machine for one diagnosis.
TARGET_S = 2.0
#: Peak memory per diagnosis, GiB (module docstring).
MEMORY_TARGET_GIB = 4.0


def _parse(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--machines", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1,
                        help="BLAS threads (default 1, as the truerail command and the Dagster code location run; "
                             "0: leave the environment alone)")
    parser.add_argument("--targets", type=int, default=None,
                        help="straightness targets per axis (a dense campaign); default: the simulator's plan")
    parser.add_argument("--repeat", type=int, default=3, help="timings per machine; the best is kept")
    parser.add_argument("--time-correlated", type=float, default=0.0, metavar="RHO",
                        help="add AR(1) noise of this lag-1 along every run (sd: the machine's noise)")
    return parser.parse_args(argv)


def simulate(n: int, seed: int, targets: int | None = None, rho: float = 0.0) -> list[tuple[str, dict, list]]:
    """(machine_id, v1 columns, effect names) of n random machines, one default campaign each
    (``targets`` straightness targets per axis if given; AR(1) noise of lag-1 ``rho`` along each
    run if > 0)."""
    import numpy as np
    from scipy.signal import lfilter

    from simulator import default_plan, measure, random_effects, random_machine

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        spec = random_machine(f"D{i:03d}", rng)
        spec = spec.with_effects(random_effects(spec, rng))
        t = measure(spec, default_plan(spec, targets_per_axis=targets), np.random.default_rng([seed, i]))
        cols = {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}
        if rho > 0.0:  # along each run in time order, stationary sd = the machine's noise
            order = np.lexsort((cols["measured_at"], cols["run_id"]))
            air = np.random.default_rng([seed, i, 1])  # its own draws: the same machines as without
            e = air.normal(0.0, spec.noise_um * np.sqrt(1.0 - rho**2), order.size)
            starts = np.flatnonzero(np.r_[True, cols["run_id"][order][1:] != cols["run_id"][order][:-1]])
            e[starts] /= np.sqrt(1.0 - rho**2)  # each run starts stationary
            z = np.empty(order.size)
            for a, b in zip(starts, np.r_[starts[1:], order.size]):  # no carry-over between runs
                z[a:b] = lfilter([1.0], [1.0, -rho], e[a:b])
            cols["error_um"] = cols["error_um"].astype(float).copy()
            cols["error_um"][order] += z
        out.append((spec.machine_id, cols, [type(e).__name__.lower() for e in spec.effects]))
    return out


def main(argv=None) -> int:
    args = _parse(argv)
    if args.threads:
        if "numpy" in sys.modules:
            raise SystemExit("--threads must be set before numpy is imported")
        for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[v] = str(args.threads)
    import numpy as np

    from diagnosis import diagnose
    from fitting import fit_machine

    threads = os.environ.get("OMP_NUM_THREADS", "default")
    pool = simulate(args.machines + 1, args.seed, args.targets, args.time_correlated)
    warm_id, warm_cols, _ = pool[0]
    diagnose(warm_cols)
    fit_machine(_straightness(warm_cols))
    mem_fit, mem_diag = _peak_bytes(fit_machine, _straightness(pool[1][1])), _peak_bytes(diagnose, pool[1][1])
    air = f", AR(1) noise of lag-1 {args.time_correlated:g} along every run" if args.time_correlated > 0 else ""
    print(f"diagnosis benchmark: {args.machines} machines, BLAS threads {threads}, {os.cpu_count()} cpus, "
          f"best of {max(args.repeat, 1)} timings each{air}")
    print(f"{'machine':8s} {'points':>6s} {'fit s':>7s} {'diagnose s':>10s} {'ratio':>6s}  effects true -> found")
    t_fit, t_diag = [], []
    for mid, cols, truth in pool[1:]:
        straight = _straightness(cols)
        tf = td = np.inf
        for _ in range(max(args.repeat, 1)):
            t0 = time.perf_counter()
            fit_machine(straight)
            t1 = time.perf_counter()
            d = diagnose(cols)
            t2 = time.perf_counter()
            tf, td = min(tf, t1 - t0), min(td, t2 - t1)
        t_fit.append(tf)
        t_diag.append(td)
        found = [f.candidate.key for f in d.effects]
        print(f"{mid:8s} {cols['error_um'].size:6d} {tf:7.3f} {td:10.3f} {td / tf:6.1f}"
              f"  {','.join(truth) or '-'} -> {','.join(found) or '-'}")
    f, g = np.array(t_fit), np.array(t_diag)
    print(f"fit_machine (straightness-only, baseline): mean {f.mean():.3f} s/machine")
    print(f"diagnose (closed loop)                  : mean {g.mean():.3f} s/machine, max {g.max():.3f} s, "
          f"ratio to baseline {g.mean() / f.mean():.1f}")
    if args.targets is None and not args.time_correlated > 0:
        met = g.max() < TARGET_S
        print(f"target: < {TARGET_S:g} s per machine (every machine): {'met' if met else 'NOT met'}")
    else:
        print(f"time target: < {TARGET_S:g} s per machine, for the default campaign with white noise (not this "
              "one: noise correlated in time runs the diagnosis twice)")
    gib = 2.0**30
    print(f"peak memory, {pool[1][0]} ({pool[1][1]['error_um'].size} points): fit {mem_fit / gib:.2f} GiB, "
          f"diagnose {mem_diag / gib:.2f} GiB, ratio {mem_diag / max(mem_fit, 1):.1f}")
    print(f"memory target: < {MEMORY_TARGET_GIB:g} GiB per diagnosis: "
          f"{'met' if mem_diag < MEMORY_TARGET_GIB * gib else 'NOT met'}")
    return 0


def _straightness(cols: dict) -> dict:
    """The straightness rows of v1 columns: the data of the straightness-only fit."""
    return {k: v[cols["test"] == "straightness"] for k, v in cols.items()}


def _peak_bytes(fn, cols: dict) -> int:
    """Peak bytes allocated through Python and numpy (tracemalloc) while ``fn(cols)`` runs."""
    import tracemalloc

    tracemalloc.start()
    try:
        fn(cols)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


if __name__ == "__main__":
    raise SystemExit(main())
