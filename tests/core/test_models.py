"""Every TOML file a user passes (grid, uncertainty, tuning) is type-checked: a bad value gives one
line naming the file, the key, the value and what is allowed (ValueError; the CLI exits 2), never
a traceback, and a range too long to build is refused before anything is allocated."""

import pytest

from jaxmon._src.analysis.grids import get_grid
from jaxmon._src.model.uncertainty import load_uncertainty
from jaxmon._src.monitor.tuning import load_tuning
from jaxmon.cli import main
from jaxmon.reference.tuning import load_tuning as ref_load_tuning

AXES = {"alpha_deg": "90", "x_imp": "0.3", "beta_deg": "0"}
TUNING = {"m_max": "10", "m_c": "10", "a": "30.0", "epsilon": "0.042", "zeta": "0.1", "xi": "0.1",
          "e_m": "0.033", "iota": "0.1"}


def _toml(base: dict, **over) -> str:
    return "".join(f"{k} = {v}\n" for k, v in {**base, **over}.items() if v is not None)


BAD_GRIDS = [
    (_toml(AXES, alpha_deg="[]"), "alpha_deg is empty; allowed: a number, a non-empty list"),
    (_toml(AXES, alpha_deg='"60"'), "alpha_deg = '60'; allowed: a number"),
    (_toml(AXES, alpha_deg="true"), "alpha_deg = True; allowed: a number"),
    (_toml(AXES, alpha_deg="[90, [60]]"), "alpha_deg[1] = [60]; allowed: a number"),
    (_toml(AXES, alpha_deg="1979-05-27"),
     "alpha_deg = datetime.date(1979, 5, 27); allowed: a number"),
    (_toml(AXES, alpha_deg="{start = 60, stop = inf, step = 1}"),
     "alpha_deg.stop = inf; allowed: a finite number"),
    (_toml(AXES, alpha_deg="{start = nan, stop = 120, step = 1}"),
     "alpha_deg.start = nan; allowed: a finite number"),
    (_toml(AXES, alpha_deg='{start = 60, stop = 120, step = "1"}'),
     "alpha_deg.step = '1'; allowed: a number"),
    (_toml(AXES, alpha_deg="{start = 60, stop = 120, step = 0}"),
     "alpha_deg.step = 0.0; allowed: a number > 0"),
    (_toml(AXES, alpha_deg="{start = 60, stop = 20, step = 1}"), "allowed: stop >= start"),
    # 6e13 values: refused from the count, before the range is built
    (_toml(AXES, alpha_deg="{start = 60, stop = 120, step = 1e-12}"),
     "has 6e+13 values; allowed: at most 1000000"),
    (_toml(AXES, alpha_deg="{start = 1, stop = 179, step = 1e-300}"),
     "has 1.78e+302 values; allowed: at most 1000000"),
    (_toml(AXES, alpha_deg="{start = -1e308, stop = 1e308, step = 1}"),  # stop - start overflows
     "has too many values; allowed: at most 1000000"),
    (_toml(AXES, x_imp="nan"), "x_imp = nan; allowed: a finite number"),
    (_toml(AXES, beta_deg="70"), "beta_deg = 70.0; allowed: -60 < beta_deg < 60 deg"),
    (_toml(AXES, beta_deg="[1, 2, 1]"), "beta_deg repeats 1.0; allowed: distinct values"),
    (_toml(AXES, beta_deg=None), "missing keys ['beta_deg']"),
    (_toml(AXES, gamma="1"), "unknown keys ['gamma']"),
    ("alpha_deg = [\n", "not valid TOML"),
    (b"\xff\xfe", "not valid TOML"),
]

BAD_UNCERTAINTY = [
    ("foo = 1\n", "[foo] is not a leaf spec"),
    ('["world.robot.K"]\ndist = 1\nspread = 0.1\n', "dist = 1; allowed: normal, lognormal"),
    ('["world.robot.K"]\ndist = "normal"\nspread = "0.1"\n',
     "spread = '0.1'; allowed: a finite number"),
    ('["world.robot.K"]\ndist = "normal"\nspread = true\n',
     "spread = True; allowed: a finite number"),
    ('["world.robot.K"]\ndist = "normal"\nspread = inf\n',
     "spread = inf; allowed: a finite number"),
    ('["world.robot.K"]\ndist = "uniform"\nlow = 0.9\n', "low = 0.9, high = None; allowed: both"),
    ('["world.robot.K"]\ndist = "uniform_abs"\nlow = -1e308\nhigh = 1e308\n',
     "allowed: both given, low < high (a finite range)"),
    ('["world.robot.K[9]"]\ndist = "normal"\nspread = 0.1\n', "allowed indices: 0 .. 2"),
    ('["world.nope"]\ndist = "normal"\nspread = 0.1\n', "unknown parameter 'world.nope'; allowed:"),
    ('["world.robot.K"]\ndist = "normal"\nspread = 0.1\nsigma = 1\n',
     "unknown key(s) ['sigma']; allowed: dist, spread, low, high"),
    ("", "names no leaf"),
    (b"\xff", "not readable TOML"),
]


def _bad_tuning(**over) -> str:
    return _toml(TUNING, **over)


# (file, jaxmon.load_tuning's message, the NumPy reference's message)
BAD_TUNINGS = [
    (_bad_tuning(m_max='"10"'), "m_max = '10'; allowed: an integer >= 1",
     "m_max = '10'; allowed: a number"),
    (_bad_tuning(m_max="true"), "m_max = True; allowed: an integer >= 1",
     "m_max = True; allowed: a number"),
    (_bad_tuning(m_max="[10]"), "m_max = [10]; allowed: an integer >= 1",
     "m_max = [10]; allowed: a number"),
    (_bad_tuning(m_max="10.5"), "Tuning.m_max = 10.5: must be an integer >= 1",
     "m_max = 10.5; allowed: an integer >= 1"),
    (_bad_tuning(a="1979-05-27"), "a = datetime.date(1979, 5, 27); allowed: a number > 0",
     "a = datetime.date(1979, 5, 27); allowed: a number"),
    (_bad_tuning(a="nan"), "Tuning.a = nan: must be a number > 0",
     "a = nan; allowed: a finite value > 0"),
    (_bad_tuning(e_m="{x = 1}"), "e_m = {'x': 1}; allowed: a number >= 0",
     "e_m = {'x': 1}; allowed: a number"),
    (_bad_tuning(e_m='["a"]'), "Tuning.e_m = ['a']: must be one number >= 0",
     "e_m = ['a']; allowed: a number"),
    (_bad_tuning(e_m="[0.1, -0.1, 0.1]"), "joint 2's value -0.1 is not allowed",
     "entry 2 (joint 2) = -0.1; allowed: finite values >= 0"),
    (_bad_tuning(iota=None), "missing keys ['iota']", "lacks field 'iota'"),
    (_bad_tuning(epsilom="0.04"), "unknown keys ['epsilom']", "unknown keys ['epsilom']"),
    (b"\xff", "not readable TOML", "not readable TOML"),
]


def _write(tmp_path, content) -> str:
    p = tmp_path / "bad.toml"
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    return str(p)


def _one_line(exc_info, path, match):
    msg = str(exc_info.value)
    assert "\n" not in msg and path in msg and match in msg, msg


@pytest.mark.parametrize(("content", "match"), BAD_GRIDS)
def test_bad_grid_file(tmp_path, content, match):
    path = _write(tmp_path, content)
    with pytest.raises(ValueError) as e:
        get_grid(path)
    _one_line(e, path, match)


@pytest.mark.parametrize(("content", "match"), BAD_UNCERTAINTY)
def test_bad_uncertainty_file(tmp_path, content, match):
    path = _write(tmp_path, content)
    with pytest.raises(ValueError) as e:
        load_uncertainty(path)
    _one_line(e, path, match)


@pytest.mark.parametrize(("content", "match", "ref_match"), BAD_TUNINGS)
def test_bad_tuning_file(tmp_path, content, match, ref_match):
    path = _write(tmp_path, content)
    with pytest.raises(ValueError) as e:
        load_tuning(path)
    _one_line(e, path, match)
    with pytest.raises(ValueError) as e:  # jaxmon monitor's loader (the NumPy reference)
        ref_load_tuning(path)
    _one_line(e, path, ref_match)


def test_good_files_still_load(tmp_path):
    assert get_grid(_write(tmp_path, _toml(AXES, beta_deg="{start = -2, stop = 2, step = 2}"))
                    ).beta_deg == (-2.0, 0.0, 2.0)
    t = load_tuning(_write(tmp_path, _bad_tuning(e_m="[0.03, 0.04, 0.05]")))
    assert t.e_m.tolist() == [0.03, 0.04, 0.05] and ref_load_tuning(
        str(tmp_path / "bad.toml")).m_max == 10
    u = load_uncertainty(_write(tmp_path, '["world.robot.K"]\ndist = "normal"\nspread = 0.1\n'))
    assert u.columns == ("scale_world.robot.K",)


@pytest.mark.parametrize(
    ("flag", "content", "match"),
    [
        ("--grid", BAD_GRIDS[10][0], BAD_GRIDS[10][1]),
        ("--grid", BAD_GRIDS[3][0], BAD_GRIDS[3][1]),
        ("--uncertainty", BAD_UNCERTAINTY[2][0], BAD_UNCERTAINTY[2][1]),
        ("--tuning", BAD_TUNINGS[0][0], BAD_TUNINGS[0][1]),
        ("--tuning", BAD_TUNINGS[4][0], BAD_TUNINGS[4][1]),
    ],
)
def test_cli_bad_file_exit_2_one_line(tmp_path, capsys, flag, content, match):
    path = _write(tmp_path, content)
    rc = main(["sweep", flag, path, "--out", str(tmp_path / "out"), "--no-progress", "--no-cache"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err and path in err and match in err, err


def test_load_tuning_names_a_missing_file_and_the_paper_names(tmp_path):
    """A missing tuning file: FileNotFoundError naming it; a paper name points to jm.tuning."""
    import jaxmon as jm

    with pytest.raises(FileNotFoundError, match="nope.toml"):
        jm.load_tuning(tmp_path / "nope.toml")
    with pytest.raises(FileNotFoundError, match=r"jaxmon\.tuning\('fig7b'\)"):
        jm.load_tuning("fig7b")
