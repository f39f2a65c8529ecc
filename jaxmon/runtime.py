"""Runtime set-up of the command line: the one place for its settings and performance devices.

Called from the entry points only (``jaxmon sweep | tune | sensitivity | bench`` and the
experiments), never on import: importing jaxmon changes no global state, and the physics
(:mod:`jaxmon._src.plant.simulate`, :mod:`jaxmon._src.plant.rfj`, ...) never sees any of it.

- x64 on or off (``jax_enable_x64``);
- the XLA CPU flags of :data:`XLA_CPU_FLAGS`, appended to the user's ``XLA_FLAGS`` before the
  backend starts (a flag the user set keeps the user's value);
- on a CPU-only machine, one XLA device per core (``jax_num_cpu_devices``);
- the persistent compilation cache, and with it the traced programs of the sweep blocks
  (:func:`lower_cached`: a later process skips tracing and lowering);
- how many of its devices a sweep compiles for (:func:`sweep_devices`) and whether a batched
  request fits in memory (:func:`check_memory`, with the estimates :func:`sweep_memory`,
  :func:`sensitivity_memory` and :func:`tune_memory`);
- joining several processes into one run (:func:`init_distributed`, :func:`finish_distributed`).

Importing this module loads no JAX: its functions import JAX when they are called, so that an
entry point sets the XLA flags, x64 and the CPU device count before JAX's backend starts.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import pathlib
import sys
from collections.abc import Callable, Sequence

from jaxmon._src.io.results import write_atomic

#: Default persistent compilation cache of the command line (``$JAXMON_CACHE_DIR`` overrides).
DEFAULT_CACHE_DIR = "~/.cache/jaxmon/jax"

#: XLA flags the entry points add to ``XLA_FLAGS`` (a flag already there keeps its value).
#: ``--xla_cpu_use_fusion_emitters=false``: XLA's older CPU loop emitter for fusions, which
#: compiles the sweep's block program faster, in less memory, and runs it faster; every verdict,
#: mode, impact count and impact time is the same as with the default emitters, the margins
#: agree to ~1e-10 relative (another instruction order rounds differently).
#: ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true`` restores XLA's default emitters (and the
#: bytes of a results.csv computed without this flag).
#: ``--xla_cpu_prefer_vector_width=512``: LLVM may use 512-bit vectors (8 float64 lanes) where
#: the CPU has them (AVX-512; elsewhere the widest it has); the plant's vectorised closed loop
#: gains from it, the results are byte-identical. The measurements: docs/speed.md.
XLA_CPU_FLAGS: tuple[str, ...] = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_prefer_vector_width=512",
)

#: A sweep compiles its program for one more device only if every device it uses then gets at
#: least this many blocks: each device compiles the program itself (an XLA CPU executable is
#: bound to its device, and the persistent cache keys it by device), a cold compile costs ~5-10 s
#: of a core and ~0.5 GB, a block of 32-256 scenarios ~0.1-1 s. The README's first sweep (99
#: scenarios, 4 blocks of 32) thus compiles once; the paper sweep (28 blocks of 256) for 2.
MIN_BLOCKS_PER_DEVICE = 4


def _flag_name(token: str) -> str:
    return token.lstrip("-").split("=", 1)[0]


def with_xla_flags(current: str | None, flags: Sequence[str] = XLA_CPU_FLAGS) -> str:
    """``current`` (an ``XLA_FLAGS`` value) with each of ``flags`` appended whose name it does
    not already set: a user's explicit setting of the same flag wins."""
    tokens = (current or "").split()
    have = {_flag_name(t) for t in tokens}
    return " ".join(tokens + [f for f in flags if _flag_name(f) not in have])


def backend_started() -> bool:
    """Whether a JAX backend is running (XLA_FLAGS and the device count are read when it starts)."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # another jax: assume the worst
        return True


def apply_xla_flags(flags: Sequence[str] = XLA_CPU_FLAGS) -> bool:
    """Add ``flags`` to ``os.environ["XLA_FLAGS"]`` (see :func:`with_xla_flags`) if no backend
    has started yet (XLA reads the variable once, when the backend starts; the persistent
    cache's key reads it on every compile, so it is left alone after that). Child processes
    inherit it. Returns whether the variable was set."""
    if backend_started():
        return False
    os.environ["XLA_FLAGS"] = with_xla_flags(os.environ.get("XLA_FLAGS"), flags)
    return True


def cpu_only() -> bool:
    """Whether JAX will run on the CPU only (decided without starting a backend)."""
    import jax

    plats = os.environ.get("JAX_PLATFORMS", "") or str(jax.config.jax_platforms or "")
    if plats:
        return plats.split(",")[0].strip() == "cpu"
    import importlib.util

    return not any(importlib.util.find_spec(m) for m in ("jax_cuda12_plugin", "jax_cuda13_plugin",
                                                         "jax_rocm60_plugin", "libtpu"))


def setup_runtime(
    *, x64: bool = True, cpu_devices: int | None = None, split_cpu: bool = True,
    cache: bool = True, cache_dir: str | os.PathLike | None = None, xla_flags: bool = True,
) -> None:
    """Entry-point settings of the command line (never on import).

    The XLA flags of :data:`XLA_CPU_FLAGS` (unless ``xla_flags`` is False); x64 on or off; on a
    CPU-only machine, one XLA device per core (or ``cpu_devices``) unless ``XLA_FLAGS`` already
    forces a count or ``split_cpu`` is False; and the persistent compilation cache in
    ``cache_dir`` (default ``$JAXMON_CACHE_DIR`` or DEFAULT_CACHE_DIR).
    """
    if xla_flags:
        apply_xla_flags()
    import jax

    jax.config.update("jax_enable_x64", bool(x64))
    if split_cpu or cpu_devices:
        forced = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
        n_cpu = cpu_devices or (os.cpu_count() or 1 if cpu_only() and not forced else None)
        if n_cpu:
            try:
                jax.config.update("jax_num_cpu_devices", int(n_cpu))
            except RuntimeError:  # a backend is already running (e.g. called from Python)
                pass
    if cache:
        enable_compilation_cache(cache_dir or os.environ.get("JAXMON_CACHE_DIR")
                                 or DEFAULT_CACHE_DIR)


def enable_compilation_cache(path: str | os.PathLike = DEFAULT_CACHE_DIR) -> pathlib.Path | None:
    """Switch on JAX's persistent compilation cache in ``path`` (for entry points, not on import).

    Returns the folder, or None (with a warning on stderr) if it cannot be created.
    """
    import jax

    p = pathlib.Path(path).expanduser()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"jaxmon: warning: no compilation cache ({p}: {exc.strerror or exc})",
              file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(p))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return p


#: Folder, inside the persistent compilation cache, of the traced (exported) block programs.
EXPORT_DIR = "jaxmon-exported"


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """sha256 of what a traced program is built from besides its arguments: jaxmon's Python
    sources and model files (every ``*.py``, ``*.toml``, ``*.xml``, ``*.urdf`` of the package,
    path and bytes) and the Panda URDF of the installed example-robot-data, whose geometry and
    inertias the closed loop folds in as constants. Any change of these gives other programs."""
    # deferred: importing jaxmon.runtime loads no JAX (the entry points configure it first)
    from jaxmon._src.model.robot import panda_urdf_path

    root = pathlib.Path(__file__).resolve().parent
    files = sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml", ".xml", ".urdf")
                   and "__pycache__" not in p.parts)
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(b"panda.urdf\0" + panda_urdf_path().read_bytes())
    return h.hexdigest()


def lower_cached(fn: Callable, args: tuple, what: str | None):
    """``fn(*args)`` traced and lowered for XLA, the traced program kept between processes.

    ``args`` are pytrees of arrays (committed to the device to compile for); ``fn`` takes them
    positionally and closes over everything else, which ``what`` must describe completely
    (its static arguments, e.g. a config's repr; None: something it closes over cannot be
    described, e.g. arrays folded in as constants, and the program is never kept). Returns
    ``(lowered, hit)``: ``lowered`` (a ``jax.stages.Lowered``) takes the FLAT leaves of ``args`` and
    returns the flat leaves of ``fn``'s output as a tuple; ``hit`` says the program came from the
    cache.

    With JAX's persistent compilation cache on (:func:`enable_compilation_cache`), the traced
    program is exported (``jax.export``) into its folder :data:`EXPORT_DIR`, keyed by ``what``,
    the args' structure, shapes and dtypes, x64, the jax / jaxlib versions and
    :func:`source_digest`; a later process with the same key deserialises it instead of
    tracing (the paper sweep's block program: 1.7 s of tracing and lowering, 0.25 s this way),
    and compiles it from the compilation cache. The program is the same either way: the paper
    sweep's results are byte-identical with and without (``tests/cli/test_sweep.py``). Without the
    cache, or without ``flatbuffers`` (which ``jax.export`` serialises with), or where the file
    cannot be read or written, it is traced as usual.
    """
    import jax

    leaves, tree = jax.tree_util.tree_flatten(args)

    def flat(*lv):
        return tuple(jax.tree_util.tree_leaves(fn(*jax.tree_util.tree_unflatten(tree, lv))))

    cache = jax.config.jax_compilation_cache_dir
    if not cache or what is None:
        return jax.jit(flat).lower(*leaves), False
    import jaxlib

    key = hashlib.sha256("\0".join([
        what, str(tree), repr([(tuple(x.shape), str(x.dtype)) for x in leaves]),
        str(bool(jax.config.jax_enable_x64)), jax.__version__, jaxlib.__version__,
        jax.default_backend(), source_digest(),
    ]).encode()).hexdigest()[:32]
    path = pathlib.Path(cache) / EXPORT_DIR / f"{key}.jaxexport"
    exp = None
    try:
        exp = jax.export.deserialize(bytearray(path.read_bytes()))
    except FileNotFoundError:
        pass
    except Exception as exc:  # noqa: BLE001 - a damaged or foreign file: trace again
        print(f"jaxmon: warning: traced program {path} unreadable ({type(exc).__name__}); tracing",
              file=sys.stderr)
    hit = exp is not None
    if exp is None:
        exp = jax.export.export(jax.jit(flat))(*leaves)
        try:
            data = exp.serialize()
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, bytes(data))
        except (ImportError, OSError):  # no flatbuffers, or an unwritable cache: not kept
            pass
    return jax.jit(exp.call).lower(*leaves), hit


def sweep_devices(devices: Sequence, n_blocks: int) -> list:
    """The first of ``devices`` a sweep of ``n_blocks`` blocks compiles for: as many as give
    each at least MIN_BLOCKS_PER_DEVICE blocks, at least one. Results do not depend on it (the
    same single-device program runs every block)."""
    k = max(1, min(len(devices), int(n_blocks) // MIN_BLOCKS_PER_DEVICE))
    return list(devices)[:k]


# ---------------------------------------------------------------------------------------------
# memory: a sweep's size, refused before anything is allocated

#: XLA's temporaries of one block program per scenario and 1 kHz step [bytes], float64, rounded
#: up from ``compiled.memory_analysis()`` (373 B with 1 tuning, 513 B with 3, for blocks of
#: 8 .. 256 and 600 or 1200 steps; the paper sweep's block of 256: 75 MB, 431 MB before the
#: margin stopped gathering its envelope windows): a part for the closed loop and one per
#: tuning (its monitor); float32 about half.
TEMP_BYTES_PER_STEP = 300.0
TEMP_BYTES_PER_STEP_PER_TUNING = 80.0
#: host memory per result row (scenario x tuning): the summary, the table's columns, the CSV
HOST_BYTES_PER_ROW = 600.0
#: the process without any block: Python, jax, XLA, a compile (the README's first sweep peaks at
#: ~0.55 GB from a warm cache)
BASE_BYTES = 1.0 * 2**30


#: XLA's temporaries of the reverse pass (``jaxmon sensitivity``, ``SimConfig(checkpoint=True)``:
#: one saved state per 1 kHz step) per scenario and 1 kHz step [bytes], float64, rounded up from
#: ``compiled.memory_analysis()`` (3850 B for a block of 4, 3720 B for 16, 601 steps, fig7b):
#: one tuning at a time, so it does not grow with the tunings.
GRAD_TEMP_BYTES_PER_STEP = 4000.0
#: host memory per gradient row (scenario x tuning): mu, the derivatives, d mu / d every Params
#: leaf, the table's columns, the CSV
HOST_BYTES_PER_GRAD_ROW = 4000.0


#: ``jaxmon tune``: XLA's temporaries of the simulation block
#: (:func:`jaxmon._src.analysis.tune.simulate_logs`) per scenario and 1 kHz step [bytes], float64,
#: rounded up from ``compiled.memory_analysis()`` (330 B for a block of 16, 601 steps)
TUNE_SIM_TEMP_BYTES_PER_STEP = 400.0
#: ``jaxmon tune``: the threshold pass's temporaries
#: (:func:`jaxmon._src.analysis.tune.compute_needs`) per scenario and step, in floats: about 4 W n
#: (the running min / max over every window age, eq. 15) + 2 C_m n (each m_max's window) + C_a C_m
#: (n per joint) (the envelope's g, eq. 16-17), plus a fixed part [bytes]. Rounded up from
#: ``compiled.memory_analysis()`` (601 steps, block 16, 3 joints: 1385 B for W 16 and 2 x 2 (a,
#: m_max); 3335 B (per joint 4524 B) for W 31 and 10 x 8; 17255 B (17948 B) for W 201 and 10 x 4),
#: which this gives as 2064, 4400 (5680) and 20208 (20848) B; per scenario and step the same within
#: 15 % for a block of 64 and 1201 steps.
TUNE_NEEDS_TEMP_FLOATS_W = 4.0
TUNE_NEEDS_TEMP_FLOATS_M = 2.0
TUNE_NEEDS_TEMP_BYTES = 400.0


def tune_memory(n_scenarios: int, n_steps: int, n_joints: int, block: int, n_devices: int,
                n_a: int = 0, n_m_max: int = 0, n_m_c: int = 0, n_xi: int = 0, window: int = 0,
                per_joint: bool = False, itemsize: int = 8) -> float:
    """Estimated peak bytes of ``jaxmon tune`` (:func:`jaxmon._src.analysis.tune.tune`; with no
    search values, of :func:`jaxmon._src.analysis.tune.simulate_logs` alone): BASE_BYTES + the whole
    logs (r, q, e_vel and t per scenario and step, every row padded to whole blocks per device)
    twice (the host copy and the device's) + the thresholds of every candidate
    (:class:`jaxmon._src.analysis.tune_logs.Needs`) twice + the larger of the simulation's and the
    threshold pass's temporaries of one block per device.

    Args:
        n_scenarios: grid points x seeds; n_steps: samples per log; n_joints: n.
        block, n_devices: the block and how many devices run one each.
        n_a, n_m_max, n_m_c, n_xi: search values per structural field (0: no threshold pass).
        window: W = the largest m_max + 1.
        per_joint: per-joint e_m thresholds (an axis n more).
    """
    rows = math.ceil(n_scenarios / block / n_devices) * n_devices * block
    logs = 2.0 * rows * n_steps * (3 * n_joints + 1) * itemsize
    n_cand = n_a * n_m_max * n_m_c * n_xi
    needs = 2.0 * rows * (n_cand * (n_joints if per_joint else 1) + 4 * n_xi + 1) * 8.0
    temp = TUNE_SIM_TEMP_BYTES_PER_STEP * itemsize / 8.0
    if n_cand:
        floats = (TUNE_NEEDS_TEMP_FLOATS_W * window * n_joints
                  + TUNE_NEEDS_TEMP_FLOATS_M * n_m_max * n_joints
                  + n_a * n_m_max * (n_joints if per_joint else 1))
        temp = max(temp, floats * itemsize + TUNE_NEEDS_TEMP_BYTES)
    return BASE_BYTES + logs + needs + float(n_devices) * block * n_steps * temp


def available_memory() -> float | None:
    """Bytes this process may still allocate: ``MemAvailable`` of /proc/meminfo (Linux), else
    the physical memory, else None (unknown: nothing is refused)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def sweep_memory(n_scenarios: int, n_tunings: int, block: int, chunk: int, n_devices: int,
                 n_steps: int, itemsize: int = 8) -> float:
    """Estimated peak bytes of a sweep: BASE_BYTES + one block program's temporaries per device
    used + the chunk being assembled + the whole result table on the host."""
    per_scen = n_steps * (TEMP_BYTES_PER_STEP + TEMP_BYTES_PER_STEP_PER_TUNING * n_tunings)
    temp = n_devices * block * per_scen * itemsize / 8.0
    rows = float(n_scenarios) * n_tunings
    chunk_host = 2.0 * chunk * (2 + 8 * n_tunings) * 8.0
    return BASE_BYTES + temp + chunk_host + rows * HOST_BYTES_PER_ROW


def sensitivity_memory(n_points: int, n_tunings: int, block: int, n_steps: int,
                       itemsize: int = 8) -> float:
    """Estimated peak bytes of a gradient pass
    (:func:`jaxmon._src.analysis.sensitivity.sensitivity`, ``jaxmon sensitivity``): BASE_BYTES + one
    block's reverse-pass temporaries + every row on the host."""
    temp = block * n_steps * GRAD_TEMP_BYTES_PER_STEP * itemsize / 8.0
    return BASE_BYTES + temp + float(n_points) * n_tunings * HOST_BYTES_PER_GRAD_ROW


def format_bytes(n: float) -> str:
    """``n`` bytes as a short string (MB below 1 GB, else GB or TB)."""
    if n >= 2**40:
        return f"{n / 2**40:.1f} TB"
    if n >= 2**30:
        return f"{n / 2**30:.1f} GB"
    return f"{n / 2**20:.0f} MB"


def check_memory(need: float, what: str, size: str, allowed: str,
                 available: float | None = None) -> None:
    """Refuse a request, before anything is allocated, whose estimated peak ``need`` [bytes]
    exceeds the available memory (``available`` or :func:`available_memory`; unknown: nothing
    is refused). The one check of every batched request (:mod:`jaxmon._src.analysis.batching`).

    Raises:
        ValueError: one line, "``what`` needs about N (``size``), more than the M available;
            allowed: ``allowed``".
    """
    avail = available_memory() if available is None else available
    if avail is not None and need > avail:
        raise ValueError(f"{what} needs about {format_bytes(need)} ({size}), more than the "
                         f"{format_bytes(avail)} available; allowed: {allowed}")


def check_sweep_memory(n_points: int, seeds: int, n_tunings: int, block: int, chunk: int,
                       n_devices: int, n_steps: int, itemsize: int = 8,
                       available: float | None = None) -> None:
    """Raise ValueError (one line, with the sweep's size) if :func:`sweep_memory` exceeds the
    available memory (``available`` or :func:`available_memory`)."""
    need = sweep_memory(n_points * seeds, n_tunings, block, chunk, n_devices, n_steps, itemsize)
    n_scen = n_points * seeds
    check_memory(
        need,
        "the sweep",
        f"{n_points} grid points x {seeds} seed(s) = {n_scen} scenarios x {n_tunings} "
        f"tuning(s), {n_steps} steps, block {block} on {n_devices} device(s), chunk {chunk}",
        "fewer grid points, seeds or tunings, a smaller --block", available)


# ---------------------------------------------------------------------------------------------
# several processes: jax.distributed

#: how long :func:`finish_distributed` waits for the other processes at the end [s]
FINISH_TIMEOUT_S = 300.0


def parse_coordinator(address: str) -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets, ``[::1]:1234``) as (host, port).

    Raises:
        ValueError: one line naming what is allowed.
    """
    host, sep, port = str(address).rpartition(":")
    ok = bool(sep and host and port.isdigit() and 1 <= int(port) <= 65535
              and not any(c.isspace() for c in host)
              and (":" not in host or (host.startswith("[") and host.endswith("]"))))
    if not ok:
        raise ValueError(f"--coordinator {address!r}; allowed: HOST:PORT with a port 1 .. 65535, "
                         "e.g. localhost:12345, 10.0.0.1:12345 or [::1]:12345")
    return host, int(port)


def init_distributed(coordinator: str | None = None, num_processes: int | None = None,
                     process_id: int | None = None, *, initialization_timeout: int = 300,
                     ) -> tuple[int, int]:
    """Join this process to a ``jax.distributed`` run, before the backend starts: with
    ``coordinator`` (``HOST:PORT`` of process 0, which serves it), ``num_processes`` and
    ``process_id``; with none of them, whatever ``jax.distributed.initialize()`` finds in a
    cluster's environment (SLURM, Open MPI, Kubernetes, Cloud TPU ...).

    The processes are joined as *recoverable* tasks (``jax_enable_recoverability``): a process
    that dies does not abort the others, and the same process started again rejoins the run
    (its work is independent of theirs: no collective ever crosses processes). Process 0 serves
    the coordination: if it dies, the others stop too.

    Returns:
        (process index, process count).

    Raises:
        ValueError: one line: a backend already started, or no cluster in the environment.
    """
    import jax

    if backend_started():
        raise ValueError("jax.distributed must be joined before the JAX backend starts")
    jax.config.update("jax_enable_recoverability", True)
    if coordinator is None and num_processes is None and process_id is None:
        try:
            jax.distributed.initialize(initialization_timeout=initialization_timeout)
        except (ValueError, RuntimeError) as exc:
            raise ValueError(
                f"--distributed: no cluster found in the environment ({exc}); allowed: inside "
                "a SLURM / Open MPI / Kubernetes / Cloud TPU job, or --coordinator HOST:PORT "
                "--num-processes N --process-id K") from None
    else:
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                                   process_id=process_id,
                                   initialization_timeout=initialization_timeout)
    return jax.process_index(), jax.process_count()


def _client():
    try:
        from jax._src import distributed

        return distributed.global_state
    except (ImportError, AttributeError):  # another jax: no coordination client
        return None


def finish_distributed(timeout_s: float = FINISH_TIMEOUT_S) -> None:
    """End a ``jax.distributed`` run in order (nothing without one): every live process waits
    at one barrier (all are done: process 0 has written the results), the others disconnect,
    process 0 waits until they are gone and then shuts the coordination down (shutting it down
    under a connected process would abort that process)."""
    import jax

    st = _client()
    if st is None or getattr(st, "client", None) is None:
        return
    c = st.client
    try:
        c.wait_at_barrier("jaxmon_done", int(timeout_s * 1000))
    except Exception as exc:  # a process died after the work was done: end anyway
        print(f"jaxmon: warning: not every process reached the end ({str(exc).splitlines()[0]})",
              file=sys.stderr)
    if jax.process_index() == 0:
        import time

        everyone = list(range(jax.process_count()))
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            try:
                others = set(c.get_live_nodes(everyone)) - {0}
            except Exception:  # no liveness query in this jax: the barrier has to do
                break
            if not others:
                break
            time.sleep(0.1)
    jax.distributed.shutdown()
