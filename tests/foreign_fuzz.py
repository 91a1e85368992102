"""Random campaigns of the other tool (tests/foreign_tool.py) through the command line: a manual
robustness sweep, not part of the suite.

Each seed draws a machine (travels of 0.1-8 m at any origin, 5-60 targets per axis, 0.05-2 um of
noise, forms up to 25 um), a campaign (components left unmeasured at random, 1-4 runs each at
random offsets, forward-only or bidirectional, 1-5 cycles, positions as reached, temperatures,
cutting runs, 0-4 body diagonals, face diagonals) and up to three undeclared effects, writes it
as CSV or Parquet, and runs ingest, fit, diagnose, diagnose --apply --report, predict and the
three exports. It prints, per seed, the effects declared and found (a place marked ``?`` is not
identifiable: reported, never applied), and every command that refused or raised. Usage::

    uv run python tests/foreign_fuzz.py 0 60          # seeds 0-59
    uv run python tests/foreign_fuzz.py 3,15,32 x     # these seeds
    uv run python tests/foreign_fuzz.py 0 60 --fixed-jitter-mm 0.005   # fixed axes as reached
    uv run python tests/foreign_fuzz.py 0 60 --diagonal-jitter-mm 0.02  # diagonals as reached

The 2026-12-15 sweep of seeds 0-59 found the knots of positions written as reached (``fit``
refused two machines) and effects taking an unmeasured component's form along the diagonals.
The next found shapes resolved finer than one diagonal run's points (seed 38), positioning terms
standing in for Abbe errors the runs cannot test (3, 35, 38), shapes swinging millimetres between
targets whose readings were written 1e-4 mm apart (34), a term no fold tests that spoilt another
run's prediction (16), and lost squareness wherever a component went unmeasured (1, 19, 29, 40).
Then seed 25's 2.1 mm swing between the targets of a 17 um shape (the spline directions that
vanish at every target, kept by a roundoff eigenvalue; and one run's readings scattered about
its targets above the target tolerance), and seed 59's thermal change of a component whose runs
were all at one temperature, taken by the diagonals as identifiable stand-ins. Seeds 60-179 then
found a component read once at 5 targets whose form GCV smoothed away (64), a periodic error
lost where its component would have taken UBRE's smoothing (80), and the form of ZY between its
5 targets taken by the diagonals for a positioning error of Y (137; the first alias for it took
73's true squareness in float32). Seeds 180-239 found an Abbe term carrying a tilt no run sees
(231: the term bent at the end targets, beyond which readings written as reached lay; the
applied model's Y table reached 5.3 mm). Sweeping 0-119 again with every straightness run's
fixed axes written as reached (``--fixed-jitter-mm``) found the scatter making such columns
look seen (an Abbe level of -2800 +- 19000 urad on 231, positioning and squareness terms on
straightness runs at 38, whose untested Abbe alias was then not weighed), and a positioning
shape already held by a free shape inverted by rounding (19: ZeroDivisionError). Seed 111's
198 um positioning term of X, 4.8 BIC units better than the untestable Abbe error of XZ behind
it, is now not identifiable (an untestable place is an alias within 6 units). With the diagonals'
readings written as reached (``--diagonal-jitter-mm``), directions of the shapes seen at the
scatter over the knot spacing were taken as seen: the free shapes of unmeasured components took
73's true squareness, and a positioning shape of Z seen at 1e-4 of itself given the model became
an identifiable term on 3. Diagonal readings are now taken at their targets on the line, and such
directions count as unseen. Seeds 240-359 found two runs of YX whose X and Z positions (and
temperatures) changed together carrying two terms that cancelled on them (316: Abbe errors with
offsets X and Z of 216 and 4970 urad, refused at export), now one term, not identifiable.
"""
import contextlib
import datetime as dt
import io
import json
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[1])]
import cli  # noqa: E402,F401  (first: pins BLAS to one thread before numpy loads, as `truerail` does)
import numpy as np  # noqa: E402

import foreign_tool as ft  # noqa: E402
from cli.main import main  # noqa: E402
from test_foreign_data import BODY_DIAGONALS, _smooth  # noqa: E402

COMPS = ["XY", "XZ", "YX", "YZ", "ZX", "ZY"]
EFFECTS = ["squareness", "reversal", "thermal", "periodic", "load", "abbe"]


def campaign(seed: int, fixed_jitter_mm: float = 0.0, diagonal_jitter_mm: float = 0.0):
    """``(machine, runs, declared effect names, file format, rng)`` of one seed; with
    ``fixed_jitter_mm``, every straightness run's fixed axes are written that much about their
    set-up at most (positions as reached on every axis), with ``diagonal_jitter_mm`` every
    diagonal reading's position on each axis that much about its target at most (across the
    path and along it), each drawn apart so that the campaign is otherwise the same."""
    rng = np.random.default_rng([seed, 4242])
    jrng = np.random.default_rng([seed, 99])
    drng = np.random.default_rng([seed, 98])
    tr = {}
    for a in "XYZ":
        L = float(rng.choice([rng.uniform(100, 600), rng.uniform(600, 3000), rng.uniform(3000, 8000)]))
        lo = float(rng.choice([0.0, -L, rng.uniform(-2000, 2000)]))
        tr[a] = (round(lo, 1), round(lo + L, 1))
    nt = {a: int(rng.integers(5, 61)) for a in "XYZ"}
    comps = [c for c in COMPS if rng.random() < 0.85]
    if len(comps) < 2:
        comps = ["XY", "YX"]
    shapes = {c: _smooth(rng, *tr[c[0]], float(rng.uniform(0.5, 25))) for c in COMPS}
    kw, truth = {}, []
    for _ in range(int(rng.integers(0, 4))):
        k = str(rng.choice(EFFECTS))
        c = str(rng.choice(comps))
        if k == "squareness":
            plane = str(rng.choice(["XY", "YZ", "ZX"]))
            kw.setdefault("squareness_urad", {})[plane] = float(rng.uniform(-60, 60))
        elif k == "reversal":
            kw.setdefault("reversal_um", {})[c] = float(rng.uniform(-10, 10))
        elif k == "thermal":
            kw.setdefault("thermal", {})[c] = _smooth(rng, *tr[c[0]], float(rng.uniform(1, 3)))
        elif k == "periodic":
            L = tr[c[0]][1] - tr[c[0]][0]
            period = float(rng.uniform(3, 6) * L / max(nt[c[0]] - 1, 1))
            kw.setdefault("periodic", {})[c] = (period, float(rng.uniform(1, 5)), 0.3)
        elif k == "load":
            kw.setdefault("load", {})[c] = _smooth(rng, *tr[c[0]], float(rng.uniform(3, 12)))
        else:
            r = str(rng.choice([a for a in "XYZ" if a != c[0]]))
            kw.setdefault("abbe", {})[(c, r)] = _smooth(rng, *tr[c[0]], float(rng.uniform(5, 30)))
        truth.append(k)
    m = ft.ForeignMachine(f"FZ-{seed}", tr, shapes, noise_um=float(rng.uniform(0.05, 2.0)), **kw)
    t0 = dt.datetime(2026, 1, 5, 6, 0, tzinfo=dt.timezone(dt.timedelta(hours=int(rng.integers(-8, 9)))))
    runs, k = [], 0
    temps = rng.random() < 0.6
    cutting = rng.random() < 0.4
    bidir = rng.random() < 0.8
    cycles = int(rng.choice([1, 1, 2, 5]))
    jitter = float(rng.choice([0.0, 0.0, 0.05]))
    for c in comps:
        T = ft.uneven_targets(rng, *tr[c[0]], nt[c[0]]) if rng.random() < 0.5 else np.linspace(*tr[c[0]], nt[c[0]])
        if rng.random() < 0.2:
            T = T[::-1]
        for j in range(int(rng.integers(1, 5))):
            k += 1
            others = [a for a in "XYZ" if a != c[0]]
            fx = {a: float(rng.uniform(*tr[a])) if j > 0 and rng.random() < 0.5 else 0.5 * sum(tr[a]) for a in others}
            temp = float(20 + rng.normal(0, 2)) if temps else None
            cond = "cutting" if (cutting and c[0] == "X" and j == 1) else None
            runs.append(ft.straightness_run(m, rng, f"S{k:03d}", c[0], c[1], T, fx, t0 + dt.timedelta(minutes=30 * k),
                                            bidirectional=bidir, jitter_mm=jitter, temperature_c=temp, condition=cond,
                                            cycles=cycles))
            for a in others:
                runs[-1][f"{a.lower()}_mm"] = runs[-1][f"{a.lower()}_mm"] + jrng.uniform(
                    -fixed_jitter_mm, fixed_jitter_mm, len(runs[-1]["run_id"]))
    lo, hi = np.array([tr[a][0] for a in "XYZ"]), np.array([tr[a][1] for a in "XYZ"])
    n_diagonals = int(rng.integers(0, 5))
    for j in rng.permutation(4)[:n_diagonals]:
        a, b = BODY_DIAGONALS[j]
        runs.append(ft.diagonal_path_run(m, rng, f"D{j}", lo + (hi - lo) * np.array(a), lo + (hi - lo) * np.array(b),
                                         int(rng.integers(8, 50)), t0 + dt.timedelta(days=1, minutes=30 * int(j)),
                                         "XYZ",
                                         temperature_c=float(20 + rng.normal(0, 1)) if temps else None))
    if rng.random() < 0.4:
        for j, plane in enumerate(["XY", "YZ", "ZX"]):
            i1, i2 = "XYZ".index(plane[0]), "XYZ".index(plane[1])
            for q, (a, b) in enumerate((((0, 0), (1, 1)), ((1, 0), (0, 1)))):
                st, en = 0.5 * (lo + hi), 0.5 * (lo + hi)
                st[[i1, i2]] = lo[[i1, i2]] + (hi - lo)[[i1, i2]] * np.array(a)
                en[[i1, i2]] = lo[[i1, i2]] + (hi - lo)[[i1, i2]] * np.array(b)
                runs.append(ft.diagonal_path_run(m, rng, f"F{j}{q}", st, en, int(rng.integers(8, 40)),
                                                 t0 + dt.timedelta(days=2, minutes=30 * (2 * j + q)), plane,
                                                 temperature_c=float(20 + rng.normal(0, 1)) if temps else None))
    for r in runs:
        if r["test"][0] == "diagonal":
            for a in "xyz":
                r[f"{a}_mm"] = r[f"{a}_mm"] + drng.uniform(-diagonal_jitter_mm, diagonal_jitter_mm, len(r["run_id"]))
    fmt = str(rng.choice(["csv", "parquet", "parquet32"]))
    return m, runs, truth, fmt, rng


def run(seed: int, d: str, fixed_jitter_mm: float = 0.0, diagonal_jitter_mm: float = 0.0):
    """Every command on the seed's campaign (:func:`campaign`) in the folder ``d``: ``(machine,
    declared, format, {command: (exit code or traceback, stderr tail, seconds)} plus "effects"
    found)``."""
    m, runs, truth, fmt, rng = campaign(seed, fixed_jitter_mm, diagonal_jitter_mm)
    tab = ft.concat(runs)
    p = f"{d}/c.csv" if fmt == "csv" else f"{d}/c.parquet"
    if fmt == "csv":
        ft.write_csv(tab, p)
    else:
        ft.write_parquet(tab, p, float32=(fmt == "parquet32"))
    home = f"{d}/h"
    out = {}
    steps = [("ingest", ["ingest", p]), ("fit", ["fit", "--machine", m.machine_id]),
             ("diagnose", ["diagnose", "--machine", m.machine_id, "--json"]),
             ("apply", ["diagnose", "--machine", m.machine_id, "--apply", "--report", f"{d}/rep"])]
    pts = f"{d}/pts.csv"
    P = rng.uniform([m.travel_mm[a][0] for a in "XYZ"], [m.travel_mm[a][1] for a in "XYZ"], (20, 3))
    with open(pts, "w") as fh:
        fh.write("x_mm,y_mm,z_mm,temperature_c,travel\n"
                 + "".join(f"{x:.2f},{y:.2f},{z:.2f},21.0,forward\n" for x, y, z in P))
    steps += [("predict", ["predict", "--machine", m.machine_id, "--points", pts, "--out", f"{d}/pred.csv"])]
    steps += [(f"export-{f}", ["export", "--machine", m.machine_id, "--format", f, "--out", f"{d}/exp-{f}"])
              for f in ("csv", "json", "sinumerik-cec")]
    for name, argv in steps:
        e, o = io.StringIO(), io.StringIO()
        t = time.time()
        try:
            with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
                code = main(["--home", home, *argv])
        except BaseException:
            code = "EXC " + traceback.format_exc()[-1500:]
        out[name] = (code, e.getvalue().strip()[-400:], round(time.time() - t, 1))
        if name == "diagnose" and code == 0:
            rep = json.loads(o.getvalue())
            # "?" after the place: not identifiable (reported, never applied)
            out["effects"] = [(x["effect"], (x.get("plane") or x.get("component"))
                               + ("" if x["evidence"].get("identifiable", True) else "?")) for x in rep["effects"]]
        if code != 0 and name in ("ingest", "fit"):
            break
    return m, truth, fmt, out


def main_sweep(argv: list[str]) -> None:
    jitter = {"--fixed-jitter-mm": 0.0, "--diagonal-jitter-mm": 0.0}
    for flag in jitter:
        if flag in argv:
            i = argv.index(flag)
            jitter[flag] = float(argv[i + 1])
            argv = argv[:i] + argv[i + 2:]
    seeds = [int(x) for x in argv[0].split(",")] if "," in argv[0] else range(int(argv[0]), int(argv[1]))
    for seed in seeds:
        d = tempfile.mkdtemp()
        try:
            _, truth, fmt, out = run(seed, d, jitter["--fixed-jitter-mm"], jitter["--diagonal-jitter-mm"])
            bad = {k: v for k, v in out.items() if k != "effects" and v[0] != 0}
            print(seed, fmt, "declared", truth, "found", out.get("effects"), "REFUSED/RAISED" if bad else "ok",
                  bad or "", "diagnose s", out.get("diagnose", (0, 0, 0))[2], flush=True)
        except Exception:
            print(seed, "GENERATOR", traceback.format_exc()[-800:], flush=True)
        shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main_sweep(sys.argv[1:])
