"""jaxmon._src.io.results.Table.to_pandas (pandas imported lazily, a clear error without it) and the
expected-vs-beta summary. The figures (Fig. 7's included) are checked in tests/io/test_plots.py."""

import sys

import numpy as np
import pytest

from jaxmon._src.io.results import RESULT_COLUMNS, Table, expected_vs_beta, read_csv


def _results() -> Table:
    """A small results table: 2 tunings x 3 betas x 2 seeds, one diverged row (NaN floats)."""
    rows = []
    for tuning in ("fig7a", "fig7b"):
        for beta in (-2.0, 0.0, 2.0):
            for seed in (0, 1):
                bad = tuning == "fig7b" and beta == 2.0 and seed == 1
                rows.append({
                    "scenario": len(rows) // 2, "alpha_deg": 90.0, "x_imp": 0.3, "beta_deg": beta,
                    "seed": seed, "tuning": tuning,
                    "verdict": "" if bad else ("Expected" if beta == 0.0 or seed else "Unexpected"),
                    "inst": "", "post": "", "n_impacts": -1 if bad else 1,
                    "first_impact_t": np.nan if bad else 0.25, "margin": np.nan if bad else beta,
                    "margin17": np.inf, "saturated_ms": np.nan if bad else 36.0,
                    "status": "diverged" if bad else "ok",
                })
    return Table({c: [r[c] for r in rows] for c in RESULT_COLUMNS})


def test_to_pandas_same_columns_values_and_dtypes():
    pd = pytest.importorskip("pandas")
    t = _results()
    df = t.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert tuple(df.columns) == t.columns and len(df) == len(t)
    for c in t.columns:
        a = t[c]
        if a.dtype.kind in "iufb":
            assert df[c].dtype == a.dtype, c
            np.testing.assert_array_equal(df[c].to_numpy(), a)  # NaN == NaN here
        else:
            assert df[c].tolist() == a.tolist(), c
    # a copy: changing the frame leaves the table alone
    df.loc[0, "margin"] = 123.0
    assert t["margin"][0] == -2.0


def test_to_pandas_roundtrips_a_results_csv(tmp_path):
    pytest.importorskip("pandas")
    t = _results()
    t.to_csv(tmp_path / "results.csv")
    back = read_csv(tmp_path / "results.csv").to_pandas()
    assert back["status"].tolist() == t["status"].tolist()
    assert np.isnan(back["margin"].to_numpy()).sum() == 1


def test_to_pandas_without_pandas(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    with pytest.raises(ImportError, match=r"Table.to_pandas needs pandas.*pip install pandas"):
        _results().to_pandas()


def test_expected_vs_beta_summary():
    evb = expected_vs_beta(_results())
    a = evb.where(evb["tuning"] == "fig7a")
    # fig7a: beta 0 Expected for both seeds, +-2 only seed 1
    assert a["expected_percent"].tolist() == [50.0, 100.0, 50.0]
    b = evb.where(evb["tuning"] == "fig7b")
    assert b["n_diverged"].tolist() == [0, 0, 1] and b["n_ok"].tolist() == [2, 2, 1]
    assert b["expected_percent"][2] == 0.0  # the one ok row at beta 2 (seed 0) is Unexpected
