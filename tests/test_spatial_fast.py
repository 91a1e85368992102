"""SpatialModel.predict's merged-axis fast path (fitting/_axis_eval.py) against a straightforward
per-component evaluation with scipy PPoly.

The reference evaluates every component on its own axis, positions clipped to the component's
domain (the model's 'hold'), and sums per direction. Tolerance 1e-9 um: both sides evaluate the
same polynomials in float64 and differ only by rounding (Taylor shift of the coefficients onto
the merged pieces, ~1e-13 um for coefficients of tens of um); a wrong piece or a wrong hold value
is off by micrometres, since the random test polynomials are discontinuous at their breaks.
"""

import json

import numpy as np
import pytest
from scipy.interpolate import PPoly

from fitting import COMPONENTS, ComponentFit, PiecewisePoly, SpatialModel
from fitting import _axis_eval

AX = {"X": 0, "Y": 1, "Z": 2}
TOL_UM = 1e-9


def _fit(name, pp: PiecewisePoly) -> ComponentFit:
    return ComponentFit(name=name, method="test", params={}, shape=pp, travel_mm=pp.domain_mm,
                        setup_lines=np.zeros((1, 2)), run_labels=np.zeros(1, dtype=np.int64),
                        noise_um=0.1, stats={})


def _random_pp(rng, lo, length, n_pieces, degree) -> PiecewisePoly:
    """Random piecewise polynomial, discontinuous at every interior break, coefficients ~20 um."""
    inner = np.sort(rng.uniform(lo, lo + length, n_pieces - 1))
    b = np.unique(np.concatenate([[lo, lo + length], inner]))
    return PiecewisePoly(b, rng.normal(0.0, 20.0, (b.size - 1, degree + 1)))


def _reference(model: SpatialModel, x, y, z):
    """Per component scipy PPoly (coefficients of (p - b_i)^j), clipped to its domain, summed."""
    pos = (x, y, z)
    out = [np.zeros(x.size) for _ in range(3)]
    for name, comp in model.components.items():
        b, cu = comp.shape.breaks_mm, comp.shape.coef_um
        k = cu.shape[1] - 1
        c = (cu / np.diff(b)[:, None] ** np.arange(k, -1, -1)[None, :]).T
        out[AX[name[1]]] += PPoly(c, b)(np.clip(pos[AX[name[0]]], b[0], b[-1]))
    return out


def _points(rng, model, n):
    """x, y, z: n random points over and 20 % beyond the axis' domains, then every breakpoint
    of the axis' components exactly (repeated to a common length), then +inf and -inf."""
    breaks = [np.concatenate([c.shape.breaks_mm for k, c in model.components.items() if k[0] == a]
                             or [np.zeros(1)]) for a in "XYZ"]
    m = max(b.size for b in breaks)
    cols = []
    for b in breaks:
        span = b.max() - b.min() + 1.0
        r = rng.uniform(b.min() - 0.2 * span, b.max() + 0.2 * span, n)
        cols.append(np.concatenate([r, np.resize(b, m), [np.inf, -np.inf]]))
    return cols


@pytest.mark.parametrize("seed", range(12))
def test_fast_path_equals_per_component_ppoly(seed):
    rng = np.random.default_rng(seed)
    comps = {}
    for name in COMPONENTS:
        if seed and rng.random() < 0.2:  # some components missing (seed 0 has all six)
            continue
        lo = rng.uniform(-2000.0, 500.0)  # different, partly negative domains per component
        comps[name] = _fit(name, _random_pp(rng, lo, rng.uniform(100.0, 5000.0),
                                            int(rng.integers(1, 40)), int(rng.choice([0, 1, 3, 5, 7]))))
    model = SpatialModel(comps)
    n = _axis_eval.CHUNK + 1234  # more than one chunk, partial last chunk
    x, y, z = _points(rng, model, n)
    got = model.predict(x, y, z)
    ref = _reference(model, x, y, z)
    for d in range(3):
        np.testing.assert_allclose(got[d], ref[d], rtol=0, atol=TOL_UM)
    # and the same as the sum of the components' own PiecewisePoly (the previous implementation)
    pos = (x, y, z)
    for d, direction in enumerate("XYZ"):
        own = np.zeros(x.size)
        for name, comp in model.components.items():
            if name[1] == direction:
                own += comp.shape(pos[AX[name[0]]])
        np.testing.assert_allclose(got[d], own, rtol=0, atol=TOL_UM)


def test_fast_path_near_coincident_breaks_and_tiny_pieces():
    """Breaks of the two components of an axis 1e-9 mm apart and a 1e-6 mm piece on a 10 m
    axis: the cell table is capped, cells hold several breaks (several compare passes)."""
    rng = np.random.default_rng(99)
    b1 = np.array([-5000.0, -1000.0, 0.0, 1234.5, 5000.0])
    b2 = np.array([-5000.0, -1000.0 + 1e-9, 0.0, 1234.5 + 1e-6, 1234.5 + 2e-6, 4000.0])
    f1 = PiecewisePoly(b1, rng.normal(0, 20, (b1.size - 1, 4)))
    f2 = PiecewisePoly(b2, rng.normal(0, 20, (b2.size - 1, 4)))
    model = SpatialModel({"XY": _fit("XY", f1), "XZ": _fit("XZ", f2)})
    (ax, ev), = model._axis_evaluators()
    assert ev.locator.thr.shape[0] >= 2  # the general multi-pass lookup is exercised
    x = np.concatenate([rng.uniform(-6000, 6000, 5000), b1, b2, b2 - 1e-12, b2 + 1e-12,
                        np.linspace(1234.5 - 1e-5, 1234.5 + 1e-5, 2001)])
    got = model.predict(x, 0 * x, 0 * x)
    ref = _reference(model, x, 0 * x, 0 * x)
    for d in range(3):
        np.testing.assert_allclose(got[d], ref[d], rtol=0, atol=TOL_UM)


def test_fast_path_nan_scalars_empty_and_cache():
    rng = np.random.default_rng(5)
    fxy = _fit("XY", _random_pp(rng, 0.0, 1000.0, 10, 3))
    fzx = _fit("ZX", _random_pp(rng, -300.0, 600.0, 5, 3))
    model = SpatialModel({"XY": fxy, "ZX": fzx})
    dx, dy, dz = model.predict([np.nan, 10.0], 0.0, [5.0, np.nan])
    assert np.isnan(dy[0]) and np.isnan(dx[1]) and np.all(dz == 0)
    assert dy[1] == pytest.approx(float(fxy.shape(10.0)), abs=TOL_UM)
    assert dx[0] == pytest.approx(float(fzx.shape(5.0)), abs=TOL_UM)
    d = model.predict(250.0, 0.0, 0.0)  # scalars -> (1,) arrays
    assert all(v.shape == (1,) for v in d)
    assert all(v.shape == (0,) for v in model.predict([], [], []))
    # the merged form is cached, and rebuilt when a component is replaced
    ev = model._axis_evaluators()
    assert model._axis_evaluators() is ev
    fxy2 = _fit("XY", _random_pp(rng, 0.0, 1000.0, 7, 1))
    model.components["XY"] = fxy2
    assert model.predict(400.0, 0.0, 0.0)[1][0] == pytest.approx(float(fxy2.shape(400.0)), abs=TOL_UM)


def test_raise_message_and_round_trip_unchanged():
    rng = np.random.default_rng(11)
    fxy = _fit("XY", _random_pp(rng, 0.0, 1000.0, 10, 3))
    fxz = _fit("XZ", _random_pp(rng, 100.0, 800.0, 8, 3))  # narrower travel on the same axis
    m = SpatialModel({"XY": fxy, "XZ": fxz}, outside="raise")
    x = np.array([500.0, np.nan, 50.0, 1200.0])
    # XY (first in COMPONENTS order) is checked first: its first offending point is 3; NaN is
    # not an offending value (as before), it evaluates to NaN
    with pytest.raises(ValueError, match=r"^X = 1200 mm \(point 3\) is outside the measured travel "
                                         r"\[0, 1000\] mm of component XY$"):
        m.predict(x, 0 * x, 0 * x)
    with pytest.raises(ValueError, match=r"^X = 50 mm \(point 2\) is outside the measured travel "
                                         r"\[100, 900\] mm of component XZ$"):
        m.predict(x[:3], 0 * x[:3], 0 * x[:3])
    dx, dy, dz = m.predict(x[:2], [0.0, 0.0], [0.0, 0.0])
    assert np.isnan(dy[1]) and np.isnan(dz[1])
    assert dz[0] == pytest.approx(float(fxz.shape(500.0)), abs=TOL_UM)
    d = m.to_dict()
    back = SpatialModel.from_dict(json.loads(json.dumps(d)))
    assert back.to_dict() == d and sorted(d) == ["components", "kind", "outside", "terms"]
    q = np.linspace(100.0, 900.0, 101)
    for u, v in zip(back.predict(q, 0 * q, 0 * q), m.predict(q, 0 * q, 0 * q)):
        assert np.array_equal(u, v)


def test_cache_follows_renamed_component():
    rng = np.random.default_rng(8)
    f = _fit("XY", _random_pp(rng, 0.0, 1000.0, 6, 3))
    model = SpatialModel({"XY": f})
    before = model.predict(300.0, 0.0, 0.0)
    del model.components["XY"]
    model.components["XZ"] = f  # same object, now contributes to dz
    after = model.predict(300.0, 0.0, 0.0)
    assert after[1][0] == 0.0 and after[2][0] == before[1][0]
