"""The joint model's design held once per diagnosis (diagnosis.joint.Columns, cross_rows) and the
nuisance projection by blocks of columns: the same numbers as the dense arrays they replace."""

from __future__ import annotations

import numpy as np
import pytest

from diagnosis import diagnose
from diagnosis.joint import Columns, cross_rows
from simulator import Reversal, Squareness, default_plan, measure, random_machine


def _design(seed=0, n=60, n_base=7, k=3):
    rng = np.random.default_rng(seed)
    base, extra = rng.normal(size=(n, n_base)), rng.normal(size=(n, k))
    return Columns(base, extra), np.hstack([base, extra]), rng


def test_columns_index_multiply_and_transpose_as_the_array_they_hold():
    X, A, rng = _design()
    rows_i = rng.choice(A.shape[0], 17, replace=False)
    rows_b = rng.random(A.shape[0]) < 0.4
    for rows in (rows_i, rows_b, slice(5, 40), slice(None)):
        np.testing.assert_array_equal(X[rows], A[rows])
        for cols in (slice(2, 5), slice(7, 10), slice(8, 9), slice(4, 9), np.array([7, 9]), np.array([1, 3])):
            if not isinstance(rows, slice) and not isinstance(cols, slice):
                with pytest.raises(TypeError):
                    X[rows, cols]
                continue
            np.testing.assert_array_equal(X[rows, cols], A[rows, cols])
    assert X[rows_i, 7:7].shape == (17, 0)
    v, V, E = rng.normal(size=10), rng.normal(size=(10, 4)), rng.normal(size=(60, 4))
    np.testing.assert_allclose(X @ v, A @ v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(X @ V, A @ V, rtol=0, atol=1e-12)
    np.testing.assert_allclose(X.T @ E, A.T @ E, rtol=0, atol=1e-12)
    np.testing.assert_allclose(X.gram(), A.T @ A, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(X), A)
    assert X.shape == A.shape == (60, 10)
    # effect columns appended and dropped; the base block is the same array, never copied
    Ep = rng.normal(size=(60, 2))
    Y = X.append(Ep)
    np.testing.assert_array_equal(np.asarray(Y), np.hstack([A, Ep]))
    keep = np.r_[np.arange(7), 8, 11]
    Z = Y.keep(keep)
    np.testing.assert_array_equal(np.asarray(Z), np.hstack([A, Ep])[:, keep])
    assert Y.base is X.base and Z.base is X.base
    with pytest.raises(ValueError, match="base columns"):
        Y.keep(np.r_[np.arange(6), 8])


@pytest.mark.parametrize("m", [4, 55])
def test_cross_rows_gathers_few_rows_and_spreads_the_columns_over_many(m, monkeypatch):
    """With no size below which it always gathers: 4 of 60 rows x 3 columns, the gather (4 x 10 <
    60 x 3); 55, the spread (550 > 180). Either way ``X[rows]' E`` to rounding, for a Columns and
    for a plain array."""
    import diagnosis.joint as joint

    monkeypatch.setattr(joint, "CROSS_GATHER_BYTES", 0)
    X, A, rng = _design(1)
    rows = np.sort(rng.choice(60, m, replace=False))
    E = rng.normal(size=(m, 3))
    for M in (X, A):
        np.testing.assert_allclose(cross_rows(M, rows, E), A[rows].T @ E, rtol=0, atol=1e-12)


def _diagnosis(seed=3):
    rng = np.random.default_rng([seed, 1])
    spec = random_machine(f"J{seed}", rng)
    spec = spec.with_effects([Squareness("XY", 30.0), Reversal("XZ", 5.0)])
    tab = measure(spec, default_plan(spec), np.random.default_rng([seed, 7]))
    return diagnose({n: tab[n].to_numpy(zero_copy_only=False) for n in tab.column_names})


def test_every_state_of_a_diagnosis_shares_one_base_design():
    """The base model's and the final model's states (two effects apart, each built by adding
    and dropping effect columns) hold the same straightness design, not copies of it, and the
    final one's effect columns are the two effects' (squareness 1, reversal 1)."""
    d = _diagnosis()
    assert sorted(f.candidate.key for f in d.effects) == ["reversal:XZ", "squareness:XY"]
    b, f = d.base_state.Xp, d.final_state.Xp
    assert f.base is b.base
    assert b.extra.shape[1] == 0 and f.extra.shape[1] == 2
    assert d.final_state.n_base == b.n_base == b.base.shape[1]
    # each effect's raw columns are kept on the rows that see them, and its projected columns are
    # the dense ones'
    from diagnosis.effects.base import RowColumns

    for f in d.effects:
        X = f.candidate.columns
        assert isinstance(X, RowColumns) and X.rows.size < 0.5 * X.shape[0]
        idx, E = f.candidate.projected(d.meas)
        dense = X.toarray()
        assert not np.any(dense[np.setdiff1d(np.arange(d.meas.n), X.rows)])
        assert np.all(np.any(dense[X.rows] != 0.0, axis=1))
        np.testing.assert_array_equal(E, d.meas.project_rows(dense[idx], idx))
        theta = np.arange(1.0, X.shape[1] + 1.0)
        np.testing.assert_array_equal(X @ theta, dense @ theta)
        with pytest.raises(ValueError, match="missing from idx"):
            X.at(idx[1:] if idx[0] == X.rows[0] else idx[idx != X.rows[0]])


def test_projection_by_blocks_of_columns_is_the_projection_of_each_column():
    """Measurements.project of a design wider than PROJECT_COLUMNS, by blocks, equals each
    column projected alone, exactly (the same sums in the same order)."""
    from diagnosis.data import PROJECT_COLUMNS

    d = _diagnosis()
    meas = d.meas
    Y = np.random.default_rng(5).normal(size=(meas.n, 2 * PROJECT_COLUMNS + 5))
    P = meas.project(Y)
    for j in (0, PROJECT_COLUMNS - 1, PROJECT_COLUMNS, Y.shape[1] - 1):
        np.testing.assert_array_equal(P[:, j], meas.project(Y[:, j]))
