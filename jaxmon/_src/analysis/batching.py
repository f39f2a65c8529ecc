"""The one batching engine: fixed-size blocks, devices, chunk files, resume and processes.

Every batched pass of jaxmon (``jaxmon sweep``, ``sensitivity``, ``tune``, ``bench``) cuts its
rows (scenarios) the same way; what one block computes is the caller's function, which never
sees how it is batched, on which device or in which process it runs.

- Blocks: ``n`` rows are cut into blocks of ONE fixed size, the last one padded with copies of
  its last row (dropped afterwards), so a single program is traced and compiled for all of
  them (:func:`block_index`, :func:`even_block`, :func:`take`, :func:`concat`).
- One device, blocks in sequence: :func:`map_sequential` (``jaxmon sensitivity``).
- All local devices, one SPMD program: :func:`map_blocks` stacks the blocks
  ``[n_blocks, block, ...]``, shards them over a 1-D mesh of the devices (``shard_map``) and
  ``lax.map`` s over each device's blocks (one dispatch; ``jaxmon tune``).
- All local devices, one single-device program each: :func:`run_chunks` compiles the caller's
  block program once per device used (:func:`jaxmon.runtime.sweep_devices`) and sends the
  blocks round-robin, one worker thread per device; the program, and with it every result bit,
  is the same for any device count (an SPMD program is compiled differently for 1 and N
  devices). The rows are grouped in chunks (:class:`Plan`), the unit of resume
  (``jaxmon sweep``, ``jaxmon bench``).
- Chunk files: :class:`ChunkStore`, a ``manifest.json`` of the run's settings and one ``.npz``
  per finished chunk, written atomically; a rerun with the same settings computes only the
  missing chunks and trusts nothing on disk (a chunk that cannot be read or does not match the
  manifest is reported on one line and recomputed); other settings are refused unless
  overwritten.
- Processes (``jax.distributed``, or any P processes sharing the folder): process p computes
  chunks p, p + P, p + 2P, ... (:meth:`Plan.todo`) and reads the others' from the folder.
- Memory: every caller refuses a request whose estimate does not fit before anything is
  allocated, with :func:`check_memory` (:func:`jaxmon.runtime.check_memory`; the estimates
  :func:`jaxmon.runtime.sweep_memory`, :func:`jaxmon.runtime.sensitivity_memory`).
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import math
import os
import pathlib
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import jax
import numpy as np
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxmon._src.io.results import write_atomic
from jaxmon.runtime import check_memory, sweep_devices

#: name of the mesh axis the rows are sharded over
AXIS = "batch"


class BatchError(ValueError):
    """A batching request that cannot be served (output folder, settings, memory): one line."""


# ---------------------------------------------------------------------------------------------
# blocks


def block_index(start: int, block: int, stop: int) -> np.ndarray:
    """Row indices ``start .. start + block - 1`` of a block, those at or past ``stop`` replaced
    by ``stop - 1`` (padding: copies of the last row, dropped afterwards)."""
    return np.minimum(start + np.arange(block), stop - 1)


def even_block(n: int, most: int) -> int:
    """The block that cuts ``n`` rows into the fewest blocks of at most ``most`` rows, all of
    (nearly) the same size: ``ceil(n / ceil(n / most))``."""
    return math.ceil(n / math.ceil(n / most))


def take(tree: Any, idx: np.ndarray) -> Any:
    """Rows ``idx`` of every leaf of ``tree`` (host arrays)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], tree)


def concat(parts: Sequence[Any]) -> Any:
    """The host trees ``parts`` concatenated along their leading (row) axis."""
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *parts)


def map_sequential(fn: Callable[[np.ndarray], Any], n: int, block: int) -> Any:
    """``fn(idx)`` for the row indices of each block of ``block`` rows (one device, in order,
    the last block padded); host arrays of the ``n`` rows, padding dropped."""
    outs = []
    for start in range(0, n, block):
        res = fn(block_index(start, block, n))
        k = min(block, n - start)
        outs.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[:k], res))  # noqa: B023
    return concat(outs)


def mesh(devices: Sequence | None = None) -> Mesh:
    """A 1-D mesh (axis :data:`AXIS`) of ``devices`` (default: this process's local devices)."""
    return Mesh(np.asarray(list(devices) if devices is not None else jax.local_devices()), (AXIS,))


def row_sharding(m: Mesh) -> NamedSharding:
    """Rows (the leading axis) split over the mesh's devices."""
    return NamedSharding(m, PartitionSpec(AXIS))


def map_blocks(fn: Callable[..., Any], arrays: Mapping[str, np.ndarray], n: int, block: int,
               static: tuple = (), devices: Sequence | None = None) -> Any:
    """``fn(static, **block_arrays)`` (one block, vmapped inside ``fn``) over ``n`` rows: the
    rows padded (copies of the last) to whole blocks per device, the blocks stacked
    ``[n_blocks, block, ...]`` and sharded over the devices (default: the local ones), each
    device ``lax.map`` ping over its blocks; ONE jitted program per (fn, devices, static).

    Returns:
        ``fn``'s output tree as host arrays with the padding dropped.
    """
    m = mesh(devices)
    n_dev = m.devices.size
    n_blocks = int(math.ceil(n / block / n_dev) * n_dev)
    idx = block_index(0, n_blocks * block, n)
    sh = row_sharding(m)
    put = {k: jax.device_put(np.asarray(v)[idx].reshape(n_blocks, block, *np.shape(v)[1:]), sh)
           for k, v in arrays.items()}
    out = _sharded(fn, m, static)(put)
    return jax.tree_util.tree_map(lambda x: np.asarray(x).reshape(-1, *x.shape[2:])[:n], out)


@functools.lru_cache(maxsize=16)
def _sharded(fn, m: Mesh, static: tuple):
    spec = PartitionSpec(AXIS)

    def local(blocks):
        return lax.map(lambda b: fn(static, **b), blocks)

    return jax.jit(jax.shard_map(local, mesh=m, in_specs=(spec,), out_specs=spec, check_vma=False))


# ---------------------------------------------------------------------------------------------
# chunks


@dataclasses.dataclass(frozen=True)
class Plan:
    """``n`` rows in chunks of ``chunk`` rows (a multiple of ``block``), each cut into blocks.

    The last chunk computes only the blocks that hold its rows, its last block padded with
    copies of its last row. The chunks depend on (n, block, chunk) alone, never on devices or
    processes, so a run can resume on another device or process count.
    """

    n: int
    block: int
    chunk: int

    @classmethod
    def make(cls, n: int, block: int, chunk: int) -> Plan:
        """A chunk larger than ``n`` is clamped to ``n`` (the blocks it drops held padding only),
        then rounded up to a multiple of ``block``."""
        n, block = int(n), int(block)
        return cls(n, block, int(math.ceil(min(int(chunk), n) / block) * block))

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.n / self.chunk)

    @property
    def n_blocks(self) -> int:
        """Blocks computed over all chunks."""
        return math.ceil(self.n / self.block)

    def rows(self, i: int) -> int:
        """Rows of chunk i."""
        return min(self.chunk, self.n - i * self.chunk)

    def blocks_in(self, i: int) -> int:
        """Blocks of chunk i (the last chunk: only those that hold its rows)."""
        return math.ceil(self.rows(i) / self.block)

    def index(self, i: int, j: int) -> np.ndarray:
        """Global row indices of block j of chunk i (padded with the chunk's last row)."""
        return block_index(i * self.chunk + j * self.block, self.block,
                           min(self.n, (i + 1) * self.chunk))

    def todo(self, done: Any, process_index: int = 0, process_count: int = 1) -> list[int]:
        """The chunks not in ``done`` that process ``process_index`` of ``process_count``
        computes: p, p + P, p + 2P, ..."""
        return [i for i in range(self.n_chunks)
                if i not in done and i % process_count == process_index]


def check_out_dir(out_dir: str | os.PathLike) -> pathlib.Path:
    """Create ``out_dir`` if needed and check that files can be written there.

    Raises:
        BatchError: naming the folder and the OS's reason.
    """
    out_dir = pathlib.Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out_dir, prefix=".probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise BatchError(
            f"cannot write to output folder {str(out_dir)!r}: {exc.strerror or exc}"
        ) from None
    return out_dir


def _diff(a: dict, b: dict) -> list[str]:
    keys = sorted(set(a) | set(b))
    out = []
    for k in keys:
        if a.get(k) != b.get(k):
            if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
                out += [f"{k}.{s}" for s in _diff(a[k], b[k])]
            else:
                out.append(k)
    return out


#: how long a process other than 0 waits for process 0 to replace a manifest (overwrite) [s]
MANIFEST_WAIT_S = 120.0


class ChunkStore:
    """The chunk files of one run in ``out_dir/chunks/`` and its ``out_dir/manifest.json``.

    Opening checks the folder: a manifest with other settings (or leftovers without one) is
    refused unless ``overwrite``, which deletes the old chunks and ``outputs``. With several
    processes only process 0 replaces a folder (the others wait for its manifest) and no
    process deletes partial ``.tmp`` files (they may be another live process's).

    Args:
        out_dir: the run's folder (created if needed).
        settings: JSON-able description of everything the chunks depend on.
        overwrite: replace a folder holding other settings.
        outputs: the run's final files in ``out_dir`` (deleted with the chunks on overwrite,
            and counted as leftovers).
        process_index, process_count: this process and how many share the folder.
        name: the prefix of the one-line reports (``"jaxmon sweep"``).
        kind: what the folder holds, in the refusal (``"sweep"``).

    Raises:
        BatchError: unwritable folder, or other settings without ``overwrite``.
    """

    def __init__(self, out_dir: str | os.PathLike, settings: dict, *, overwrite: bool = False,
                 outputs: Sequence[str] = (), process_index: int = 0, process_count: int = 1,
                 name: str = "jaxmon", kind: str = "run"):
        self.out_dir = check_out_dir(out_dir)
        self.dir = self.out_dir / "chunks"
        self.name = name
        settings = json.loads(json.dumps(settings))  # tuples -> lists, as read back
        manifest = self.out_dir / "manifest.json"
        waited = 0.0
        while True:
            old = self._old(manifest, outputs)
            if old is None or old == settings:
                break
            if overwrite and process_index > 0 and waited < MANIFEST_WAIT_S:
                time.sleep(0.5)  # process 0 replaces the folder
                waited += 0.5
                continue
            if not overwrite or process_index > 0:
                what = ", ".join(
                    _diff(old, settings)) if "unknown" not in old else "no manifest.json"
                raise BatchError(
                    f"output folder {str(self.out_dir)!r} holds a {kind} with other settings "
                    f"({what}); use another folder or --overwrite (overwrite=True) to replace it"
                )
            for f in outputs:
                (self.out_dir / f).unlink(missing_ok=True)
            if self.dir.exists():
                for f in self.dir.iterdir():
                    if f.name.startswith(("chunk_", ".chunk_")):
                        f.unlink()
            old = None
            break
        if old is None:
            write_atomic(manifest, (json.dumps(settings, indent=1) + "\n").encode())
        self.dir.mkdir(exist_ok=True)
        if process_count == 1:  # partial files of a killed run (never another live process's)
            for f in self.dir.glob(".chunk_*.tmp"):
                f.unlink(missing_ok=True)

    def _old(self, manifest: pathlib.Path, outputs: Sequence[str]) -> dict | None:
        # leftovers first, the manifest second: a process sharing the folder writes the
        # manifest before it creates chunks/
        leftovers = self.dir.exists() or any((self.out_dir / f).exists() for f in outputs)
        if manifest.exists():
            try:
                return json.loads(manifest.read_text())
            except (OSError, json.JSONDecodeError):
                return {"unreadable": True}
        return {"unknown": True} if leftovers else None

    def path(self, i: int) -> pathlib.Path:
        return self.dir / f"chunk_{i:05d}.npz"

    def save(self, i: int, arrays: Mapping[str, np.ndarray]) -> None:
        """Chunk i, written atomically (a reader sees the whole file or none)."""
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        write_atomic(self.path(i), buf.getvalue())

    def load(self, i: int, shapes: Mapping[str, tuple], report: bool = True) -> dict | None:
        """Chunk i's arrays (every key of ``shapes``, each of its shape), or None if the file is
        missing, unreadable or of other keys / shapes; a present but bad file is reported on
        one line of stderr (``report``): the caller recomputes it."""
        path = self.path(i)
        if not path.exists():
            return None
        try:
            with np.load(path) as z:
                out = {k: z[k] for k in shapes}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            if report:
                print(f"{self.name}: {path.name} is unreadable ({type(exc).__name__}); "
                      "recomputing it", file=sys.stderr)
            return None
        if any(out[k].shape != tuple(s) for k, s in shapes.items()):
            if report:
                print(f"{self.name}: {path.name} does not match the manifest; recomputing it",
                      file=sys.stderr)
            return None
        return out

    def load_all(self, plan: Plan, shapes: Callable[[int], Mapping[str, tuple]],
                 report: bool = True, skip: Any = ()) -> dict[int, dict]:
        """Every readable chunk of ``plan`` not in ``skip``, by chunk number."""
        out = {}
        for i in range(plan.n_chunks):
            if i not in skip:
                s = self.load(i, shapes(i), report)
                if s is not None:
                    out[i] = s
        return out


class ChunkRun(NamedTuple):
    """What :func:`run_chunks` returns.

    Attributes:
        out: {name: [n, ...] host array}, every row in order.
        resumed: chunks read from the folder at the start.
        computed: chunks this process computed.
        computed_rows: their rows.
        compile_s: time to build the block program for every device used.
        devices_used: devices the block program was compiled for.
    """

    out: dict[str, np.ndarray]
    resumed: int
    computed: int
    computed_rows: int
    compile_s: float
    devices_used: int


def run_chunks(
    plan: Plan,
    program: Callable[[Any, np.ndarray], Callable[[np.ndarray], Mapping[str, np.ndarray]]],
    devices: Sequence,
    *,
    all_devices: bool = False,
    store: ChunkStore | None = None,
    shapes: Callable[[int], Mapping[str, tuple]] | None = None,
    process_index: int = 0,
    process_count: int = 1,
    progress: bool = False,
    desc: str = "rows",
    unit: str = "row",
    poll_s: float = 1.0,
) -> ChunkRun:
    """Every chunk of ``plan``: resumed from ``store``, computed here, or (several processes)
    awaited from the others through the shared ``store``.

    Args:
        plan: the chunks and blocks.
        program: ``program(device, example_idx) -> run``, the caller's block program for one
            device (built and compiled there; ``example_idx``: the row indices of a block, for
            lowering), where ``run(idx)`` computes the block of row indices ``idx`` on that
            device and returns host arrays {name: [block, ...]}. Called once per device used,
            concurrently (XLA compiles outside the GIL).
        devices: this process's devices; the first as many as get at least
            :data:`jaxmon.runtime.MIN_BLOCKS_PER_DEVICE` blocks each are used, or all of them
            with ``all_devices``.
        store: the chunk files (None: nothing on disk, one process).
        shapes: ``shapes(i)`` = {name: shape} of chunk i's arrays (checked on reading).
        process_index, process_count: this process's share of the chunks.
        progress: a line when compiling and a tqdm bar (``desc``, counting ``unit`` s) on
            stderr.
        poll_s: how often the folder is read while waiting for other processes' chunks.

    Returns:
        :class:`ChunkRun`.
    """
    if process_count > 1 and store is None:
        raise BatchError("a run over several processes needs a shared output folder")
    name = store.name if store is not None else "jaxmon"
    results: dict[int, dict] = store.load_all(plan, shapes) if store is not None else {}
    resumed = len(results)
    todo = plan.todo(results, process_index, process_count)
    jobs = [(i, j) for i in todo for j in range(plan.blocks_in(i))]
    # the devices compiled for: all given ones, else as many as the blocks pay for (each
    # device compiles the program itself; jaxmon.runtime.sweep_devices)
    used = list(devices) if all_devices else sweep_devices(devices, len(jobs))
    compile_s = 0.0
    if todo:
        if progress:
            print(f"{name}: compiling for {len(used)} device(s), chunk {plan.chunk} ...",
                  file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        example = plan.index(todo[0], 0)
        # the same program for every device, built concurrently (the persistent cache serves
        # reruns)
        with ThreadPoolExecutor(max_workers=len(used)) as ex:
            runs = list(ex.map(lambda d: program(d, example), used))
        compile_s = time.perf_counter() - t0
        _compute(plan, todo, jobs, runs, results, store, progress, desc, unit)
    if process_count > 1:  # the other processes' chunks (shared folder)
        _wait(plan, results, store, shapes, process_index, process_count, progress, poll_s)
    out = concat([results[i] for i in range(plan.n_chunks)])
    return ChunkRun(out, resumed, len(todo), sum(plan.rows(i) for i in todo), compile_s,
                    len(used))


def _compute(plan, todo, jobs, runs, results, store, progress, desc, unit) -> None:
    from tqdm import tqdm

    bar = tqdm(total=plan.n, initial=sum(plan.rows(i) for i in results), unit=unit,
               desc=desc, disable=not progress, dynamic_ncols=True, file=sys.stderr)
    done = len(results)

    def finish(i: int, outs: list[Mapping[str, np.ndarray]]) -> None:
        nonlocal done
        host = {k: np.concatenate([o[k] for o in outs])[: plan.rows(i)] for k in outs[0]}
        if store is not None:
            store.save(i, host)
        results[i] = host
        done += 1
        bar.set_postfix_str(f"chunk {done}/{plan.n_chunks}", refresh=False)
        bar.update(plan.rows(i))

    # the blocks go to the devices round-robin; each device has one worker thread that runs
    # its blocks in order (XLA runs outside the GIL, so the devices compute concurrently); the
    # main thread collects the chunks in order and saves each as soon as it is complete
    n = len(runs)
    workers = [ThreadPoolExecutor(max_workers=1) for _ in runs]
    try:
        futs = {(i, j): workers[k % n].submit(runs[k % n], plan.index(i, j))
                for k, (i, j) in enumerate(jobs)}
        for i in todo:
            finish(i, [futs[(i, j)].result() for j in range(plan.blocks_in(i))])
    finally:
        for w in workers:
            w.shutdown(wait=True, cancel_futures=True)
    bar.close()


def _wait(plan, results, store, shapes, p_idx, p_cnt, progress, poll_s) -> None:
    said = False
    while True:
        results.update(store.load_all(plan, shapes, report=False, skip=results))
        missing = plan.n_chunks - len(results)
        if not missing:
            return
        if progress and not said:
            print(f"{store.name}: process {p_idx} of {p_cnt}: waiting for {missing} chunk(s) "
                  f"of the other processes in {store.dir}", file=sys.stderr, flush=True)
            said = True
        time.sleep(poll_s)


__all__ = [
    "AXIS",
    "BatchError",
    "ChunkRun",
    "ChunkStore",
    "Plan",
    "block_index",
    "check_memory",
    "check_out_dir",
    "concat",
    "even_block",
    "map_blocks",
    "map_sequential",
    "mesh",
    "row_sharding",
    "run_chunks",
    "take",
]
