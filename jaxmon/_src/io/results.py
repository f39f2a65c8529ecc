"""Sweep results: a small column table, CSV I/O, the expected-vs-beta summary and the Fig. 7 plot.

The table has one row per (scenario, tuning); its columns are NumPy arrays (see
:data:`RESULT_COLUMNS`). Scenarios that did not simulate cleanly (``status`` diverged or
invalid) keep their grid coordinates and status but carry no classification: ``verdict``,
``inst`` and ``post`` are empty strings, ``n_impacts`` is -1 and the float columns NaN (blank in
CSV), so they can never be counted as Expected or Unexpected.
"""

from __future__ import annotations

import csv
import io
import math
import os
import pathlib
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

#: Columns of a sweep's results table, in CSV order.
RESULT_COLUMNS = (
    "scenario", "alpha_deg", "x_imp", "beta_deg", "seed", "tuning", "verdict", "inst", "post",
    "n_impacts", "first_impact_t", "margin", "margin17", "saturated_ms", "status",
)
#: Columns of the expected-vs-beta summary, in CSV order.
EVB_COLUMNS = (
    "tuning", "beta_deg", "expected_percent", "n_expected", "n_ok", "n_diverged", "n_invalid",
    "n_seeds", "seed_min_percent", "seed_max_percent", "seed_std_percent",
)


class Table:
    """Named, equally long NumPy columns (a minimal data frame).

    Attributes:
        columns: the column names, in order.
    """

    def __init__(self, columns: Mapping[str, Any]):
        self._data = {k: np.asarray(v) for k, v in columns.items()}
        lengths = {len(v) for v in self._data.values()}
        if len(lengths) > 1:
            raise ValueError(f"Table: columns of different lengths {sorted(lengths)}")

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self._data)

    def __len__(self) -> int:
        return len(next(iter(self._data.values()))) if self._data else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self._data[name]

    def __contains__(self, name: object) -> bool:
        return name in self._data

    def __eq__(self, other: object) -> bool:
        """Same columns and exactly the same values (NaN equal to NaN)."""
        if not isinstance(other, Table) or self.columns != other.columns:
            return False
        for k in self.columns:
            a, b = self[k], other[k]
            if a.shape != b.shape:
                return False
            if a.dtype.kind == "f" and b.dtype.kind == "f":
                if not np.array_equal(a, b, equal_nan=True):
                    return False
            elif not np.array_equal(a, b):
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Table({len(self)} rows; columns {', '.join(self.columns)})"

    def where(self, mask: np.ndarray) -> Table:
        """The rows where ``mask`` is true."""
        return Table({k: v[mask] for k, v in self._data.items()})

    def rows(self) -> Iterator[dict[str, Any]]:
        """The rows as dicts of Python values."""
        for i in range(len(self)):
            yield {k: v[i].item() for k, v in self._data.items()}

    def to_pandas(self):
        """The table as a ``pandas.DataFrame``: the same columns in the same order, numeric and
        bool columns with their dtype, text columns as pandas strings; each column a copy.
        pandas is imported only here: jaxmon does not depend on it.

        Raises:
            ImportError: pandas is not installed (the message says how to install it).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError(
                "Table.to_pandas needs pandas, which jaxmon does not install: "
                "pip install pandas (or read the columns as NumPy arrays: table[name])"
            ) from exc
        return pd.DataFrame({k: v.copy() for k, v in self._data.items()},
                            columns=list(self.columns))

    def to_csv(self, path: str | pathlib.Path | None = None) -> str:
        """The table as CSV text (NaN as blank, floats as their shortest exact repr); written
        atomically to ``path`` if given."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        cols = [_csv_strings(v) for v in self._data.values()]
        w.writerows(zip(*cols, strict=True))
        text = buf.getvalue()
        if path is not None:
            write_atomic(path, text.encode())
        return text


def _csv_strings(v: np.ndarray) -> list[str]:
    if v.dtype.kind == "f":
        return ["" if math.isnan(x) else repr(x) for x in v.astype(float).tolist()]
    return [str(x) for x in v.tolist()]


def read_csv(path: str | pathlib.Path) -> Table:
    """Read a CSV written by :meth:`Table.to_csv`: ints, floats (blank = NaN) or strings per
    column."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    cols: dict[str, Any] = {}
    for j, name in enumerate(header):
        raw = [r[j] for r in body]
        for kind in (int, float):
            try:
                vals = [kind(x) if x != "" else (math.nan if kind is float else None) for x in raw]
                if kind is int and any(x is None for x in vals):
                    raise ValueError
                cols[name] = np.asarray(vals, dtype=np.int64 if kind is int else np.float64)
                break
            except ValueError:
                continue
        else:
            cols[name] = np.asarray(raw, dtype=str)
    return Table(cols)


def write_atomic(path: str | pathlib.Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``, so a
    crash leaves either the old file or the new one, never a partial one."""
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise


def expected_vs_beta(table: Table, tunings: Sequence[str] | None = None) -> Table:
    """Percentage of Expected verdicts per (tuning, beta) over the other axes (alpha, x_imp, seed).

    Only ``status == "ok"`` rows count; diverged / invalid ones are excluded and counted apart.
    ``expected_percent`` is NaN where no scenario of that beta is ok. The spread over seeds
    (sensor noise and, with a model uncertainty, each seed's own model): the Expected
    percentage of each seed alone (over alpha, x_imp), its min, max and standard deviation over
    the ``n_seeds`` seeds (one seed: min = max = the percentage, std 0).
    """
    names = list(tunings) if tunings is not None else list(dict.fromkeys(table["tuning"].tolist()))
    betas = np.unique(table["beta_deg"])
    out: dict[str, list] = {c: [] for c in EVB_COLUMNS}
    for name in names:
        t = table.where(table["tuning"] == name)
        for b in betas:
            sel = t["beta_deg"] == b
            st = t["status"][sel]
            ok = st == "ok"
            n_ok = int(ok.sum())
            n_exp = int((t["verdict"][sel][ok] == "Expected").sum())
            out["tuning"].append(name)
            out["beta_deg"].append(float(b))
            out["expected_percent"].append(100.0 * n_exp / n_ok if n_ok else math.nan)
            out["n_expected"].append(n_exp)
            out["n_ok"].append(n_ok)
            out["n_diverged"].append(int((st == "diverged").sum()))
            out["n_invalid"].append(int((st == "invalid").sum()))
            seeds = t["seed"][sel] if "seed" in t else np.zeros(int(sel.sum()), int)
            per = []
            for sd in np.unique(seeds):
                m = (seeds == sd) & ok
                if m.any():
                    per.append(100.0 * float((t["verdict"][sel][m] == "Expected").mean()))
            out["n_seeds"].append(len(np.unique(seeds)))
            out["seed_min_percent"].append(min(per) if per else math.nan)
            out["seed_max_percent"].append(max(per) if per else math.nan)
            out["seed_std_percent"].append(float(np.std(per)) if per else math.nan)
    return Table({k: np.asarray(v, dtype=str if k == "tuning" else None) for k, v in out.items()})


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop] index pairs of the maximal runs of True in ``mask``."""
    runs, start = [], None
    for i, m in enumerate(list(mask) + [False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            runs.append((start, i - 1))
            start = None
    return runs


def expected_vs_beta_figure(evb: Table, title: str | None = None):
    """Fig. 7 of the paper as a ``matplotlib.figure.Figure`` (built without pyplot, so no backend
    is chosen for the caller): expected-classification percentage against beta, one panel per
    tuning, the range of inclinations that is ALWAYS classified Expected (100 %) shaded."""
    from matplotlib.figure import Figure

    names = list(dict.fromkeys(evb["tuning"].tolist()))
    fig = Figure(figsize=(max(5.0, 3.6 * len(names) + 0.6), 3.4))
    axes = fig.subplots(1, len(names), sharey=True, squeeze=False)
    for k, (ax, name) in enumerate(zip(axes[0], names, strict=True)):
        t = evb.where(evb["tuning"] == name)
        beta, pct = t["beta_deg"], t["expected_percent"]
        half = 0.5 * float(np.min(np.diff(beta))) if len(beta) > 1 else 0.5
        for i, j in _runs(pct >= 100.0):
            ax.axvspan(beta[i] - half, beta[j] + half, color="#9ecae1", alpha=0.7, lw=0,
                       label="always expected" if i == _runs(pct >= 100.0)[0][0] else None)
        if "n_seeds" in evb and np.max(t["n_seeds"]) > 1:
            ax.fill_between(beta, t["seed_min_percent"], t["seed_max_percent"], color="#fdae6b",
                            alpha=0.45, lw=0, label=f"range over {int(np.max(t['n_seeds']))} seeds")
        ax.plot(beta, pct, "o-", color="#08519c", ms=3.5, lw=1.2, label="expected")
        ax.set_xlabel(r"$\beta$ [deg]")
        ax.set_title(f"({chr(ord('a') + k)}) {name}", fontsize=10)
        ax.set_ylim(-3, 103)
        ax.set_xlim(beta[0] - half, beta[-1] + half)
        ax.grid(True, lw=0.3, alpha=0.6)
    axes[0][0].set_ylabel("classified expected [%]")
    axes[0][-1].legend(loc="best", fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    return fig


def plot_expected_vs_beta(evb: Table, path: str | pathlib.Path, title: str | None = None) -> None:
    """Write :func:`expected_vs_beta_figure` to ``path`` as a PNG (atomically, 150 dpi)."""
    buf = io.BytesIO()
    expected_vs_beta_figure(evb, title).savefig(buf, format="png", dpi=150)
    write_atomic(path, buf.getvalue())
