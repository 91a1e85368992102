"""Residuals of runs as they were measured: nuisance removal and projection on the path."""

from __future__ import annotations

import numpy as np

from fitting.holdout import diagonal_holdout, measurement_residuals


def _field(x, y, z, **state):
    """A known field: squareness-like shear dx = 40 urad * y, a bump in dz(x)."""
    return 40e-3 * y, np.zeros_like(x), 5.0 * np.exp(-(((x - 500.0) / 150.0) ** 2))


def _columns():
    n = 21
    s = np.linspace(0.0, 1.0, n)
    rows = []
    # A straightness run of X measuring Z, with a set-up line; and a face diagonal XY (path).
    x1, y1, z1 = 1000.0 * s, np.full(n, 200.0), np.full(n, 50.0)
    e1 = _field(x1, y1, z1)[2] + 3.0 + 0.01 * x1
    x2, y2, z2 = 1000.0 * s, 800.0 * s, np.full(n, 50.0)
    u = np.array([1000.0, 800.0, 0.0]) / np.hypot(1000.0, 800.0)
    dx, dy, dz = _field(x2, y2, z2)
    e2 = u[0] * dx + u[1] * dy + 7.0
    rows = {
        "machine_id": np.array(["M"] * 2 * n, dtype=object),
        "run_id": np.array(["S1"] * n + ["D1"] * n, dtype=object),
        "test": np.array(["straightness"] * n + ["diagonal"] * n, dtype=object),
        "direction": np.array(["Z"] * n + ["path"] * n, dtype=object),
        "x_mm": np.concatenate([x1, x2]),
        "y_mm": np.concatenate([y1, y2]),
        "z_mm": np.concatenate([z1, z2]),
        "error_um": np.concatenate([e1, e2]),
    }
    return rows, u


def test_model_that_knows_the_field_leaves_nothing():
    columns, u = _columns()
    r = measurement_residuals(columns, _field)
    assert r.n_groups == 2
    np.testing.assert_allclose(r.residual_um, 0.0, atol=1e-9)


def test_zero_model_leaves_the_measured_shape_without_nuisance():
    columns, u = _columns()
    zero = lambda x, y, z, **s: (np.zeros_like(x),) * 3  # noqa: E731
    holdout = diagonal_holdout(columns, zero)
    # Path diagonal: u_x * 40 urad * y with y = 800 s: a ramp whose constant is removed but whose
    # slope stays (a path measurement carries only an unknown constant): P-V = u_x * 40e-3 * 800.
    assert np.isclose(holdout["holdout_before_pv_um"], u[0] * 40e-3 * 800.0)
    assert np.isclose(holdout["holdout_after_pv_um"], holdout["holdout_before_pv_um"])
    assert holdout["holdout_n_runs"] == 1 and holdout["holdout_n_points"] == 21
    # The straightness run: the set-up line is removed, the bump stays.
    r = measurement_residuals(columns, zero, np.asarray(columns["test"]) == "straightness")
    assert 4.0 < np.ptp(r.measured_um) < 5.0


def test_motion_follows_each_axis_on_an_anti_diagonal():
    """Forward on the diagonal from (hi, lo) to (lo, hi) moves X toward - and Y toward +; the
    reverse pass the other way; Z does not move. predict receives that as state['motion']."""
    n = 6
    s = np.linspace(0.0, 1.0, n)
    x = np.concatenate([1000.0 - 1000.0 * s, 1000.0 * s])      # forward then reverse
    y = np.concatenate([800.0 * s, 800.0 - 800.0 * s])
    seen = {}

    def spy(x_mm, y_mm, z_mm, **state):
        seen.update(state)
        return (np.zeros_like(x_mm),) * 3

    columns = {
        "machine_id": np.array(["M"] * 2 * n, dtype=object),
        "run_id": np.array(["D2"] * 2 * n, dtype=object),
        "direction": np.array(["path"] * 2 * n, dtype=object),
        "x_mm": x, "y_mm": y, "z_mm": np.full(2 * n, 50.0),
        "error_um": np.zeros(2 * n),
        "travel": np.array(["forward"] * n + ["reverse"] * n, dtype=object),
        "measured_at": np.arange(2 * n) * 10**6,
    }
    measurement_residuals(columns, spy)
    assert seen["motion"][:n].tolist() == [[-1.0, 1.0, 0.0]] * n
    assert seen["motion"][n:].tolist() == [[1.0, -1.0, 0.0]] * n
