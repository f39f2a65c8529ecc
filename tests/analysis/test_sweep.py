"""jaxmon._src.analysis.sweep: grids, one compile per sweep, simulate-once /
classify-with-every-tuning, agreement with the single-scenario path, flagged invalid scenarios,
reruns, resume on disk."""

import importlib
import json
import math
import threading

import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.io.results import Table, expected_vs_beta, read_csv
from jaxmon._src.model.params import scenario_with_noise

# `jaxmon._src.analysis.sweep` the attribute is the function
sweep_mod = importlib.import_module("jaxmon._src.analysis.sweep")

CONFIG = jm.SimConfig(duration=0.45)
TUNINGS = ("fig7a", "fig7c")
# 2 x 2 x 2 grid points (x_imp = 0.9 m is out of reach: invalid) x 2 seeds = 16 scenarios;
# chunk 6 (blocks of 2) -> 3 chunks, the last one padded
GRID = jm.Grid((80.0, 100.0), (0.3, 0.9), (-2.0, 2.0), name="tiny")
CHUNK = 6
KW = {"config": CONFIG, "chunk": CHUNK, "block": 2}


@pytest.fixture(scope="module")
def result():
    before = sweep_mod.TRACES["chunk"]
    res = jm.sweep(TUNINGS, GRID, seeds=2, **KW)
    res.info["_traces"] = sweep_mod.TRACES["chunk"] - before
    return res


def test_bad_inputs():
    with pytest.raises(sweep_mod.SweepInputError,
                       match="unknown grid 'nope'; allowed: paper, small"):
        jm.sweep("fig7b", "nope")
    with pytest.raises(sweep_mod.SweepInputError, match="unknown tuning 'fig9'; allowed: fig7a"):
        jm.sweep("fig9", "small")
    for seeds in (-1, 0, 1.5):
        with pytest.raises(sweep_mod.SweepInputError, match="allowed: an integer >= 1"):
            jm.sweep("fig7b", "small", seeds=seeds)
    with pytest.raises(sweep_mod.SweepInputError, match="repeated: fig7b"):
        jm.sweep(["fig7b", "fig7b"], "small")


def test_table_columns_and_order(result):
    t = result.table
    assert t.columns == (
        "scenario", "alpha_deg", "x_imp", "beta_deg", "seed", "tuning", "verdict", "inst", "post",
        "n_impacts", "first_impact_t", "margin", "margin17", "saturated_ms", "status",
    )
    n_scen = len(GRID) * 2
    assert len(t) == n_scen * len(TUNINGS) == result.info["rows"]
    assert t["scenario"].tolist() == [i for i in range(n_scen) for _ in TUNINGS]
    assert t["tuning"].tolist() == list(TUNINGS) * n_scen
    assert t["seed"].tolist() == [0] * 16 + [1] * 16  # seed outermost
    pts = GRID.points()
    for k in ("alpha_deg", "x_imp", "beta_deg"):
        assert t[k][::2].tolist() == np.tile(pts[k], 2).tolist()
    assert result.info["scenarios"] == n_scen and result.info["chunks"] == 3
    assert result.info["chunk"] == CHUNK and result.info["tunings"] == list(TUNINGS)


def test_one_compile_for_all_chunks(result):
    # 3 chunks, the last one padded: one program per device used, the block function traced at
    # most once (none if an earlier test of this process switched the compilation cache on and
    # the traced program is in it: jaxmon.runtime.lower_cached)
    assert result.info["_traces"] <= 1
    assert sum(result.info["programs"].values()) == result.info["devices"]["used"]
    before = sweep_mod.TRACES["chunk"]
    again = jm.sweep(TUNINGS, GRID, seeds=2, **KW)
    assert sweep_mod.TRACES["chunk"] == before  # same shapes: no retrace
    assert again.table == result.table  # reruns are bit-identical


def test_chunk_larger_than_the_sweep_is_clamped(result):
    """A chunk larger than the sweep is clamped to it (rounded up to a block): one chunk, the
    same blocks as the chunked run (the same program, no retrace), the same rows bit for bit."""
    before = sweep_mod.TRACES["chunk"]
    big = jm.sweep(TUNINGS, GRID, seeds=2, config=CONFIG, chunk=10**9, block=2)
    assert big.info["chunk"] == 16 and big.info["chunks"] == 1
    assert sweep_mod.TRACES["chunk"] == before
    assert big.table == result.table


def test_invalid_scenarios_are_flagged_not_classified(result):
    t = result.table
    far = t["x_imp"] == 0.9
    assert set(t["status"][far]) == {"invalid"}
    assert set(t["status"][~far]) == {"ok"}
    assert set(t["verdict"][far]) == {""} and np.all(np.isnan(t["margin"][far]))
    assert np.all(np.isnan(t["margin17"][far]))
    assert np.all(t["n_impacts"][far] == -1)
    assert set(t["verdict"][~far]) <= {"Expected", "Unexpected", "YetUnknown"}
    assert result.info["counts"] == {"ok": 8, "diverged": 0, "invalid": 8}
    evb = result.expected_vs_beta()
    assert evb["n_invalid"].tolist() == [4] * 4 and evb["n_ok"].tolist() == [4] * 4
    assert evb["beta_deg"].tolist() == [-2.0, 2.0, -2.0, 2.0]


@pytest.mark.slow  # every row re-simulated one scenario at a time (~10 s); .ci/run
def test_rows_match_single_scenario_simulate_and_classify(result):
    t = result.table
    for seed, alpha, beta in ((0, 100.0, -2.0), (1, 80.0, 2.0)):
        sc = jm.Scenario(alpha_deg=alpha, x_imp=0.3, beta_deg=beta, seed=seed)
        if seed:
            sc = scenario_with_noise(sc, CONFIG)
        log = jm.simulate(sc, CONFIG)
        for name in TUNINGS:
            out = jm.classify(jm.tuning(name), log)
            row = (t["seed"] == seed) & (t["alpha_deg"] == alpha) & (t["x_imp"] == 0.3) & (
                t["beta_deg"] == beta) & (t["tuning"] == name)
            (i,) = np.flatnonzero(row)
            assert t["status"][i] == "ok"
            assert t["verdict"][i] == jm.Mode(int(out.verdict)).name
            assert t["inst"][i] == jm.Mode(int(out.inst[-1])).name
            assert t["post"][i] == jm.Mode(int(out.post[-1])).name
            assert t["n_impacts"][i] == int(out.n_impacts)
            np.testing.assert_allclose(t["first_impact_t"][i], float(out.first_impact_t),
                                       rtol=1e-12)
            np.testing.assert_allclose(t["margin17"][i], float(out.margin17), rtol=1e-7,
                                       atol=1e-10)
            np.testing.assert_allclose(t["margin"][i], float(out.margin), rtol=1e-7, atol=1e-10)
            # ms with any joint's command beyond the arm's limits (not applied by default)
            assert t["saturated_ms"][i] == float(np.any(np.asarray(log.saturated), axis=1).sum())
            mu = float(jm.margins(jm.tuning(name), log))  # the verdict margin, same log
            np.testing.assert_allclose(t["margin"][i], mu, rtol=1e-7, atol=1e-10)
            assert (mu >= 0) == (t["verdict"][i] == "Expected")


def test_noise_seeds_differ(result):
    t = result.table
    ok = t["status"] == "ok"
    m0 = t["margin"][ok & (t["seed"] == 0)]
    m1 = t["margin"][ok & (t["seed"] == 1)]
    assert m0.shape == m1.shape and not np.array_equal(m0, m1)


@pytest.mark.slow  # three sweeps into one folder (~8 s); .ci/run
def test_out_dir_resume_and_settings_check(tmp_path, result):
    out = tmp_path / "run"
    res = jm.sweep(TUNINGS, GRID, seeds=2, **KW, out_dir=out)
    assert res.table == result.table
    for f in ("results.csv", "expected_vs_beta.csv", "fig7.png", "run.json", "manifest.json"):
        assert (out / f).is_file()
    assert read_csv(out / "results.csv") == result.table  # CSV keeps every bit
    info = json.loads((out / "run.json").read_text())
    for k in ("scenarios", "tunings", "seeds", "plant_dt", "duration_s", "dtype", "devices",
              "chunk", "wall_s", "compile_s", "jaxmon_version", "git_commit", "counts"):
        assert k in info
    assert info["counts"]["invalid"] == 8 and info["plant_dt"] == CONFIG.plant_dt
    chunks = sorted((out / "chunks").glob("chunk_*.npz"))
    assert len(chunks) == 3
    # lose a chunk (and leave a partial temp file): only that one is recomputed
    chunks[1].unlink()
    (out / "chunks" / ".chunk_00001.npz.x.tmp").write_bytes(b"partial")
    res2 = jm.sweep(TUNINGS, GRID, seeds=2, **KW, out_dir=out)
    assert res2.info["chunks_resumed"] == 2 and res2.info["chunks_computed"] == 1
    assert res2.table == result.table
    assert not list((out / "chunks").glob(".chunk_*.tmp"))
    # other settings: refused with the differing setting named, unless overwrite
    with pytest.raises(sweep_mod.SweepInputError, match=r"other settings \(seeds\).*--overwrite"):
        jm.sweep(TUNINGS, GRID, seeds=1, **KW, out_dir=out)
    res3 = jm.sweep(TUNINGS, GRID, seeds=1, **KW, out_dir=out, overwrite=True)
    assert len(res3.table) == len(result.table) // 2
    assert len(list((out / "chunks").glob("chunk_*.npz"))) == 2


def test_unwritable_out_dir(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(sweep_mod.SweepInputError, match="cannot write to output folder"):
        jm.sweep("fig7b", GRID, **KW, out_dir=f / "sub")


def test_expected_vs_beta_excludes_failed_runs():
    t = Table({
        "tuning": np.array(["a"] * 6),
        "beta_deg": np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0]),
        "verdict": np.array(["Expected", "Unexpected", "", "Expected", "", ""]),
        "status": np.array(["ok", "ok", "diverged", "ok", "invalid", "diverged"]),
    })
    evb = expected_vs_beta(t)
    assert evb["expected_percent"].tolist() == [50.0, 100.0]
    assert evb["n_ok"].tolist() == [2, 1]
    assert evb["n_diverged"].tolist() == [1, 1] and evb["n_invalid"].tolist() == [0, 1]
    assert sweep_mod.always_expected_band(evb, "a") == (1.0, 1.0)
    t2 = t.where(t["beta_deg"] == 1.0)
    t2 = Table({**{k: t2[k] for k in t2.columns}, "status": np.array(["invalid"] * 3)})
    assert math.isnan(expected_vs_beta(t2)["expected_percent"][0])


def test_processes_share_the_chunks(tmp_path, result):
    """Two processes (process_index 0 and 1 of 2, as jax.distributed would set) fill one folder."""
    out = tmp_path / "shared"
    kw = {"seeds": 2, "out_dir": out, **KW}


    results = {}

    def run(i):
        results[i] = jm.sweep(TUNINGS, GRID, process_index=i, process_count=2, **kw)

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=120)
    assert results[0].table == result.table and results[1].table == result.table
    assert results[0].info["chunks_computed"] + results[1].info["chunks_computed"] == 3
    assert (out / "results.csv").is_file()


def test_grid_scenarios_rows():
    """grid_scenarios: seed outermost, the grid's points in order, noise only from seed 1."""
    from jaxmon._src.analysis.sweep import grid_scenarios

    cfg = jm.SimConfig()
    grid = jm.Grid((60.0, 90.0), (0.3,), (-2.0, 0.0, 2.0))
    sc = grid_scenarios(grid, seeds=2, config=cfg)
    pts = grid.points()
    np.testing.assert_array_equal(np.asarray(sc.seed), [0] * 6 + [1] * 6)
    for k in ("alpha_deg", "x_imp", "beta_deg"):
        np.testing.assert_array_equal(np.asarray(getattr(sc, k)), np.tile(pts[k], 2))
    np.testing.assert_array_equal(np.asarray(sc.noise_q),
                                  [0.0] * 6 + [float(jm.default_params(cfg).noise.q)] * 6)
    assert (np.asarray(sc.K_scale) == 1.0).all() and (np.asarray(sc.z_offset) == 0.0).all()


@pytest.mark.slow  # the drawn-parameter closed loop compiled (~13 s); .ci/run
def test_uncertainty_rows_reproduce_from_their_columns(tmp_path):
    """--uncertainty default: seed 0 nominal (scale 1, offset 0 exactly); seeds >= 1 drawn; a row
    rebuilt from its own columns (params = nominal x scale / + offset, scenario with the noise
    of its seed) gives its verdict and margin; reruns and a resumed run are identical."""
    from jaxmon._src.model.params import get_leaf, scenario_with_noise, set_leaf

    grid = jm.Grid((70.0, 100.0), (0.3,), (-2.0, 3.0), name="unc")
    kw = {"config": CONFIG, "uncertainty": "default", "chunk": 4, "block": 2}
    res = jm.sweep(["fig7b"], grid, seeds=3, out_dir=tmp_path / "a", **kw)
    unc = jm.load_uncertainty("default")
    t = res.table
    for c in unc.columns:
        assert c in t.columns
        at0 = t[c][t["seed"] == 0]
        assert np.all(at0 == (1.0 if c.startswith("scale_") else 0.0)), c
        assert len(np.unique(t[c][t["seed"] > 0])) == 2, c  # seeds 1 and 2: a draw each
    # one draw per seed: the same for all grid points of that seed
    for sd in (1, 2):
        rows = t.where(t["seed"] == sd)
        assert len(np.unique(rows["scale_world.robot.K"])) == 1
    t_csv = read_csv(tmp_path / "a" / "results.csv")

    def rebuilt(r):
        p = jm.default_params(CONFIG)
        for s in unc.spreads:
            v = get_leaf(p, s.leaf)
            p = set_leaf(p, s.leaf, v * r[s.column] if s.relative else v + r[s.column])
        sc = scenario_with_noise(jm.Scenario(alpha_deg=r["alpha_deg"], x_imp=r["x_imp"],
                                             beta_deg=r["beta_deg"], seed=int(r["seed"])), CONFIG)
        return jm.simulate(sc, CONFIG, p)

    # every row with a model draw: its status is the rebuilt run's (a draw that made the loop
    # diverge -- the calibrated loop tolerates a true joint damping down to ~0.6 of the believed
    # one, README "Known limits" -- would be flagged diverged by both); an ok row gives its
    # verdict and margin
    n_ok = 0
    for r in t_csv.rows():
        if r["seed"] == 0 or r["beta_deg"] != 3.0:
            continue
        log = rebuilt(r)
        assert (int(log.status) == 0) == (r["status"] == "ok"), (r, int(log.status))
        if r["status"] != "ok":
            continue
        n_ok += 1
        out = jm.classify(jm.tuning("fig7b"), log)
        assert jm.Mode(int(out.verdict)).name == r["verdict"]
        mu = float(jm.margin_parts(jm.tuning("fig7b"), log).mu)
        np.testing.assert_allclose(mu, r["margin"], rtol=1e-9, atol=1e-12)
    assert n_ok >= 1
    # a rerun is identical; a resumed run (one chunk lost) too
    again = jm.sweep(["fig7b"], grid, seeds=3, **kw)
    assert again.table == res.table
    chunks = sorted((tmp_path / "a" / "chunks").glob("chunk_*.npz"))
    chunks[1].unlink()
    resumed = jm.sweep(["fig7b"], grid, seeds=3, out_dir=tmp_path / "a", **kw)
    assert resumed.info["chunks_computed"] == 1 and resumed.table == res.table
    # other uncertainty settings in the same folder are refused
    with pytest.raises(sweep_mod.SweepInputError, match="uncertainty"):
        jm.sweep(["fig7b"], grid, seeds=3, out_dir=tmp_path / "a",
                 **{**kw, "uncertainty": None})


def test_truncated_chunk_is_reported_and_recomputed(tmp_path, result, capsys):
    """A chunk file cut short (a full disk, a broken copy) is not trusted: one line on stderr,
    the chunk recomputed, the rows those of an uninterrupted run."""
    out = tmp_path / "t"
    first = jm.sweep(TUNINGS, GRID, seeds=2, out_dir=out, **KW)
    chunk = sorted((out / "chunks").glob("chunk_*.npz"))[1]
    data = chunk.read_bytes()
    chunk.write_bytes(data[: len(data) // 2])
    capsys.readouterr()
    again = jm.sweep(TUNINGS, GRID, seeds=2, out_dir=out, **KW)
    err = capsys.readouterr().err
    assert f"{chunk.name} is unreadable" in err and err.count("\n") == 1, err
    assert again.info["chunks_computed"] == 1 and again.table == first.table == result.table
