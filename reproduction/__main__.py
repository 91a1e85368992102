"""``python -m reproduction [--out DIR] [--seed N] [--x-source cutting|no_load] [--eps-um E] [--noise-um S]``"""

from __future__ import annotations

import argparse

from . import ReproductionSetting, format_report, run, write_outputs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m reproduction",
                                 description="Reproduce Feng et al. 2015 on a simulated machine like theirs.")
    ap.add_argument("--out", default="reproduction_out", help="output folder (JSON, PNG, report.txt)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--x-source", choices=("cutting", "no_load"), default="cutting",
                    help="runs the X components are fitted from (paper: the machined surface)")
    ap.add_argument("--eps-um", type=float, default=None,
                    help="one bspline tolerance for all components (default: paper's 9 um for XZ, scaled for the others)")
    ap.add_argument("--noise-um", type=float, default=None, help="override the measurement noise sigma")
    a = ap.parse_args(argv)
    rep = run(ReproductionSetting(seed=a.seed, x_source=a.x_source, eps_um=a.eps_um, noise_um=a.noise_um))
    paths = write_outputs(rep, a.out)
    print(format_report(rep.figures))
    print()
    for k, p in paths.items():
        print(f"wrote {k}: {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
