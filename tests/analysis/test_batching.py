"""jaxmon._src.analysis.batching on a tiny block program (no simulation): blocks and padding give
the rows of one unbatched vmap, chunk files resume an interrupted run without losing or
recomputing a finished chunk, a corrupted chunk is reported and recomputed, other settings are
refused, and two processes sharing a folder split the chunks."""

import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmon._src.analysis import batching
from jaxmon._src.analysis.batching import BatchError, ChunkStore, Plan, run_chunks

N, BLOCK, CHUNK = 23, 4, 8  # 3 chunks (8, 8, 7 rows), 6 blocks, the last one padded
X = np.linspace(-2.0, 3.0, N)
SETTINGS = {"grid": "tiny", "block": BLOCK, "chunk": CHUNK, "axes": (1, 2)}


def _f(x):
    return {"y": jnp.sin(x) * x + 1.0, "z": jnp.stack([x, x**2])}


BLOCK_F = jax.jit(jax.vmap(_f))  # one block's program (compiled once per shape)
EXPECT = jax.tree_util.tree_map(np.asarray, BLOCK_F(jnp.asarray(X)))  # all rows in one vmap


def _shapes(i):
    r = Plan.make(N, BLOCK, CHUNK).rows(i)
    return {"y": (r,), "z": (r, 2)}


class _Program:
    """The caller's block program: a jitted vmap on the device; records every block it runs and
    fails at block number ``fail_at`` (an interrupted run)."""

    def __init__(self, fail_at=None):
        self.blocks, self.fail_at, self.built = [], fail_at, 0
        self._lock = threading.Lock()

    def __call__(self, device, example):
        assert example.shape == (BLOCK,)
        self.built += 1

        def run(idx):
            with self._lock:
                if self.fail_at is not None and len(self.blocks) == self.fail_at:
                    raise RuntimeError("killed")
                self.blocks.append(idx.tolist())
            out = BLOCK_F(jax.device_put(jnp.asarray(X[idx]), device))
            return jax.tree_util.tree_map(np.asarray, out)

        return run


def _run(plan, program, store=None, **kw):
    return run_chunks(plan, program, jax.local_devices(), store=store, shapes=_shapes, **kw)


def _assert_rows(out):
    np.testing.assert_array_equal(out["y"], EXPECT["y"])
    np.testing.assert_array_equal(out["z"], EXPECT["z"])


def test_batching_plan_blocks_and_map_blocks():
    """jaxmon._src.analysis.batching: a plan's chunks and padded blocks; map_blocks (shard_map over
    the local devices, lax.map over each device's blocks) gives the rows of a direct vmap, padding
    dropped; map_sequential the same on one device."""
    import jax
    import jax.numpy as jnp

    from jaxmon._src.analysis import batching

    plan = batching.Plan.make(16, 2, 6)
    assert (plan.chunk, plan.n_chunks, plan.n_blocks) == (6, 3, 8)
    assert [plan.rows(i) for i in range(3)] == [6, 6, 4]
    assert [plan.blocks_in(i) for i in range(3)] == [3, 3, 2]
    assert plan.index(2, 1).tolist() == [14, 15]
    assert batching.Plan.make(5, 4, 100).index(0, 1).tolist() == [4, 4, 4, 4]
    assert plan.todo({0}, 1, 2) == [1] and plan.todo(set(), 0, 2) == [0, 2]
    assert batching.even_block(99, 64) == 50

    def fn(static, x, y):
        (k,) = static
        return {"s": jax.vmap(lambda a, b: k * a + jnp.sum(b))(x, y)}

    x = np.arange(11.0)
    y = np.arange(33.0).reshape(11, 3)
    out = batching.map_blocks(fn, {"x": x, "y": y}, 11, 4, (2.0,))
    np.testing.assert_array_equal(out["s"], 2.0 * x + y.sum(axis=1))
    seq = batching.map_sequential(lambda idx: fn((2.0,), x[idx], y[idx]), 11, 4)
    np.testing.assert_array_equal(seq["s"], out["s"])


def test_plan_edges():
    plan = Plan.make(N, BLOCK, CHUNK)
    assert (plan.chunk, plan.n_chunks, plan.n_blocks) == (8, 3, 6)
    assert [plan.rows(i) for i in range(3)] == [8, 8, 7]
    assert plan.index(2, 1).tolist() == [20, 21, 22, 22]  # padded with the chunk's last row
    assert Plan.make(10, 4, 6).chunk == 8  # rounded up to whole blocks
    assert Plan.make(3, 4, 1000).chunk == 4  # clamped to n, then to whole blocks
    assert batching.block_index(8, 4, 10).tolist() == [8, 9, 9, 9]
    assert [batching.even_block(n, 64) for n in (1, 64, 65, 128, 129)] == [1, 64, 33, 64, 43]
    rows = [plan.index(i, j) for i in range(3) for j in range(plan.blocks_in(i))]
    assert sorted(set(np.concatenate(rows).tolist())) == list(range(N))  # every row, once a block


def test_run_in_memory_equals_one_vmap():
    prog = _Program()
    res = _run(Plan.make(N, BLOCK, CHUNK), prog)
    _assert_rows(res.out)
    assert (res.resumed, res.computed, res.computed_rows, res.devices_used) == (0, 3, N, 1)
    assert len(prog.blocks) == 6 and prog.built == 1  # one program, every block through it


def test_interrupted_run_resumes_without_loss(tmp_path):
    plan = Plan.make(N, BLOCK, CHUNK)
    store = ChunkStore(tmp_path, SETTINGS, name="jaxmon test")
    with pytest.raises(RuntimeError, match="killed"):
        _run(plan, _Program(fail_at=5), store)  # chunks 0 and 1 done, chunk 2's 2nd block fails
    assert sorted(p.name for p in store.dir.iterdir()) == ["chunk_00000.npz", "chunk_00001.npz"]
    prog = _Program()
    res = _run(plan, prog, ChunkStore(tmp_path, SETTINGS, name="jaxmon test"))
    _assert_rows(res.out)
    assert (res.resumed, res.computed, res.computed_rows) == (2, 1, 7)
    assert prog.blocks == [[16, 17, 18, 19], [20, 21, 22, 22]]  # only the missing chunk
    again = _run(plan, _Program(), ChunkStore(tmp_path, SETTINGS))
    assert (again.resumed, again.computed, again.compile_s) == (3, 0, 0.0)
    _assert_rows(again.out)


@pytest.mark.parametrize(
    ("damage", "said"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[:40]), "chunk_00001.npz is unreadable"),
        (lambda p: np.savez(p, y=np.zeros(3), z=np.zeros((3, 2))), "does not match the manifest"),
        (lambda p: np.savez(p, y=np.zeros(8)), "chunk_00001.npz is unreadable (KeyError)"),
    ],
)
def test_a_corrupted_chunk_is_reported_and_recomputed(tmp_path, capsys, damage, said):
    plan = Plan.make(N, BLOCK, CHUNK)
    _run(plan, _Program(), ChunkStore(tmp_path, SETTINGS, name="jaxmon test"))
    store = ChunkStore(tmp_path, SETTINGS, name="jaxmon test")
    damage(store.path(1))
    capsys.readouterr()
    prog = _Program()
    res = _run(plan, prog, store)
    err = capsys.readouterr().err
    assert err.startswith("jaxmon test: ") and said in err and err.count("\n") == 1, err
    assert (res.resumed, res.computed) == (2, 1) and prog.blocks == [[8, 9, 10, 11],
                                                                     [12, 13, 14, 15]]
    _assert_rows(res.out)
    assert store.load(1, _shapes(1)) is not None  # rewritten whole


def test_other_settings_refused_unless_overwritten(tmp_path):
    _run(Plan.make(N, BLOCK, CHUNK), _Program(), ChunkStore(tmp_path, SETTINGS, kind="sweep"))
    (tmp_path / "results.csv").write_text("old\n")
    other = {**SETTINGS, "grid": "small", "axes": (1, 3)}
    with pytest.raises(BatchError, match=r"holds a sweep with other settings \(axes, grid\); "
                                         r"use another folder or --overwrite"):  # fmt: skip
        ChunkStore(tmp_path, other, kind="sweep", outputs=["results.csv"])
    store = ChunkStore(tmp_path, other, overwrite=True, outputs=["results.csv"])
    assert not (tmp_path / "results.csv").exists() and not list(store.dir.iterdir())
    # leftovers without a manifest are not trusted either
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(BatchError, match=r"\(no manifest.json\)"):
        ChunkStore(tmp_path, other)


def test_partial_files_of_a_killed_run_are_removed(tmp_path):
    store = ChunkStore(tmp_path, SETTINGS)
    (store.dir / ".chunk_00000.npz.abc.tmp").write_bytes(b"partial")
    ChunkStore(tmp_path, SETTINGS)
    assert not list(store.dir.glob("*.tmp"))


def test_unwritable_output_folder(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("")
    with pytest.raises(BatchError, match=r"^cannot write to output folder '.*a_file/sub'"):
        batching.check_out_dir(f / "sub")


def test_two_processes_share_the_chunks(tmp_path):
    """Process p of 2 computes chunks p, p + 2, ... and reads the other's from the folder."""
    plan = Plan.make(N, BLOCK, CHUNK)
    progs, results = [_Program(), _Program()], [None, None]

    def one(p):
        store = ChunkStore(tmp_path, SETTINGS, process_index=p, process_count=2)
        results[p] = _run(plan, progs[p], store, process_index=p, process_count=2, poll_s=0.02)

    threads = [threading.Thread(target=one, args=(p,)) for p in (1, 0)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    for r in results:
        _assert_rows(r.out)
    assert (results[0].computed, results[1].computed) == (2, 1)
    assert progs[1].blocks == [[8, 9, 10, 11], [12, 13, 14, 15]]
    with pytest.raises(BatchError, match="needs a shared output folder"):
        _run(plan, _Program(), None, process_index=0, process_count=2)
