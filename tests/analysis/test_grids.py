"""jaxmon._src.analysis.grids: the paper's grid (Sec. IV-A) and the small one, grid files
(TOML: lists, numbers, inclusive ranges) and their round trip, and the errors. The one-line
messages for every kind of bad grid file are in tests/core/test_models.py (BAD_GRIDS)."""

import json

import numpy as np
import pytest
import tomli_w

import jaxmon as jm
from jaxmon._src.analysis.grids import (
    MAX_AXIS_VALUES,
    Grid,
    get_grid,
    inclusive_range,
    load_grid,
    paper_grid,
    small_grid,
)


def test_paper_and_small_grids():
    g = paper_grid()
    assert g.shape == (31, 11, 21) and len(g) == 7161
    assert g.x_imp[0] == 0.2 and g.x_imp[7] == 0.34 and g.x_imp[-1] == 0.4
    assert g.beta_deg == tuple(float(b) for b in range(-10, 11))
    s = small_grid()
    assert (len(s) == 99 and set(s.alpha_deg) <= set(g.alpha_deg)
            and set(s.beta_deg) <= set(g.beta_deg))
    assert inclusive_range(-10, 10, 2) == tuple(float(b) for b in range(-10, 11, 2))


def test_grid_file(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text("alpha_deg = [60, 90]\nx_imp = 0.3\n"
                 "beta_deg = {start = -1, stop = 1, step = 0.5}\n")
    g = load_grid(p)
    assert g.alpha_deg == (60.0, 90.0) and g.x_imp == (0.3,)
    assert g.beta_deg == (-1.0, -0.5, 0.0, 0.5, 1.0)
    pts = g.points()
    assert pts["alpha_deg"].tolist() == [60.0] * 5 + [90.0] * 5
    assert pts["beta_deg"].tolist() == list(g.beta_deg) * 2
    assert jm.get_grid(str(p)) == g


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("alpha_deg = [60]\nx_imp = 0.3\n", r"missing keys \['beta_deg'\]"),
        ("alpha_deg = 1\nx_imp = 1\nbeta_deg = 1\ngamma = 2\n", r"unknown keys \['gamma'\]"),
        ("alpha_deg = [0, 90]\nx_imp = 0.3\nbeta_deg = 0\n",
         r"alpha_deg = 0.0; allowed: 0 < alpha_deg < 180"),
        ("alpha_deg = 90\nx_imp = 0.3\nbeta_deg = {start = 0, stop = 1, step = 0}\n",
         r"step = 0.0; allowed"),
        ("alpha_deg = 90\nx_imp = 0.3\nbeta_deg = {start = 2, stop = 1, step = 1}\n",
         r"stop = 1.0 < start"),
        ("alpha_deg = 90\nx_imp = 'a'\nbeta_deg = 0\n", r"x_imp = 'a'; allowed: a number"),
        ("alpha_deg = [90, 90]\nx_imp = 0.3\nbeta_deg = 0\n",
         r"repeats 90.0; allowed: distinct values"),
        ("alpha_deg = = 1", r"not valid TOML"),
    ],
)
def test_grid_file_errors(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_grid(p)


def test_paper_grid_is_the_papers():
    """Sec. IV-A: alpha 60..120 deg step 2, x_imp 0.20..0.40 m step 0.02, beta -10..10 deg step 1,
    each value the float a user would type, the points alpha-major, beta-minor."""
    g = paper_grid()
    assert g.name == "paper" and jm.get_grid("paper") == g
    assert g.alpha_deg == tuple(float(a) for a in range(60, 121, 2))
    assert g.x_imp == tuple(float(f"0.{k:02d}") for k in range(20, 41, 2))  # 0.2, 0.22, ..., 0.4
    pts = g.points()
    assert all(v.dtype == np.float64 and v.shape == (7161,) for v in pts.values())
    assert len({(a, x, b)
                for a, x, b in zip(pts["alpha_deg"], pts["x_imp"], pts["beta_deg"])}) == 7161
    assert (pts["alpha_deg"][0], pts["x_imp"][0], pts["beta_deg"][0]) == (60.0, 0.2, -10.0)
    assert (pts["alpha_deg"][1], pts["beta_deg"][1]) == (60.0, -9.0)  # beta innermost
    assert (pts["x_imp"][21], pts["beta_deg"][21]) == (0.22, -10.0)
    assert pts["alpha_deg"][231] == 62.0  # 11 x 21 points per alpha
    assert small_grid().alpha_deg == (60.0, 90.0, 120.0) and small_grid().x_imp == (0.2, 0.3, 0.4)


def test_inclusive_range():
    assert inclusive_range(0.2, 0.4, 0.02)[-1] == 0.4  # reached despite 0.02's binary round-off
    assert inclusive_range(0, 1, 0.3) == (0.0, 0.3, 0.6, 0.9)  # stop not on the step: not added
    assert inclusive_range(5, 5, 1) == (5.0,)
    assert inclusive_range(-0.3, 0.0, 0.1) == (-0.3, -0.2, -0.1, 0.0)  # no -0.0
    assert np.signbit(inclusive_range(-0.3, 0.0, 0.1)[-1]) == np.False_


@pytest.mark.parametrize("grid", [paper_grid(), small_grid(),
                                  Grid((45.5, 90.0), (-0.1, 0.25), (3.0,), name="mine")])
def test_toml_round_trip(tmp_path, grid):
    p = tmp_path / "g.toml"
    d = grid.as_dict()
    assert json.loads(json.dumps(d)) == d  # JSON-able as it stands
    p.write_text(tomli_w.dumps({k: v for k, v in d.items() if k != "name"}))
    back = load_grid(p)
    assert back.name == str(p) and back.shape == grid.shape
    assert (back.alpha_deg, back.x_imp, back.beta_deg) == (grid.alpha_deg, grid.x_imp,
                                                           grid.beta_deg)
    assert get_grid(back) is back


def test_grid_values_and_errors():
    g = Grid([80, 100], (0.3,), np.array([-2, 2]), name="tiny")
    assert g.alpha_deg == (80.0, 100.0) and g.beta_deg == (-2.0, 2.0)  # tuples of floats
    assert len(g) == 4 and hash(g) == hash(Grid((80.0, 100.0), (0.3,), (-2.0, 2.0), name="tiny"))
    with pytest.raises(ValueError, match=r"^grid c: axis x_imp is empty; allowed: a number"):
        Grid((90.0,), (), (0.0,), name="c")
    with pytest.raises(ValueError, match=r"^grid c: beta_deg = 60.0; allowed: -60 < beta_deg < 60"):
        Grid((90.0,), (0.3,), (0.0, 60.0), name="c")
    with pytest.raises(ValueError, match=r"^grid c: x_imp = inf; allowed: a finite number$"):
        Grid((90.0,), (float("inf"),), (0.0,), name="c")


def test_get_grid_errors(tmp_path):
    with pytest.raises(ValueError,
                       match=r"^unknown grid 'papers'; allowed: paper, small or a grid"):
        get_grid("papers")
    missing = tmp_path / "nope.toml"
    with pytest.raises(ValueError,
                       match=r"grid file '.*nope.toml' not found; allowed: paper, small"):
        get_grid(missing)
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_grid(missing)
    p = tmp_path / "huge.toml"
    p.write_text(f"alpha_deg = {{start = 0.5, stop = 179, step = {178 / MAX_AXIS_VALUES}}}\n"
                 "x_imp = 0.3\nbeta_deg = 0\n")  # fmt: skip
    with pytest.raises(ValueError, match=r"has 1e\+06 values; allowed: at most 1000000$"):
        load_grid(p)


def test_gamma_axis(tmp_path):
    """The optional gamma_deg axis: innermost, absent from the points and the description when
    it is the default (0,), read from a grid file."""
    g = Grid((60.0, 90.0), (0.3,), (-2.0, 2.0), gamma_deg=(0.0, 4.0))
    assert g.has_gamma and len(g) == 8
    pts = g.points()
    np.testing.assert_array_equal(pts["gamma_deg"], [0, 4, 0, 4, 0, 4, 0, 4])
    np.testing.assert_array_equal(pts["beta_deg"], [-2, -2, 2, 2, -2, -2, 2, 2])
    flat = Grid((60.0, 90.0), (0.3,), (-2.0, 2.0))
    assert not flat.has_gamma and "gamma_deg" not in flat.points()
    assert "gamma_deg" not in flat.as_dict() and g.as_dict()["gamma_deg"] == [0.0, 4.0]
    f = tmp_path / "g.toml"
    f.write_text("alpha_deg = 90\nx_imp = 0.3\nbeta_deg = 0\ngamma_deg = {start = -4, stop = 4, "
                 "step = 4}\n")
    assert get_grid(f).gamma_deg == (-4.0, 0.0, 4.0)
    with pytest.raises(ValueError, match="gamma_deg = 61.0; allowed: -60 < gamma_deg < 60 deg"):
        Grid((90.0,), (0.3,), (0.0,), gamma_deg=(61.0,))
