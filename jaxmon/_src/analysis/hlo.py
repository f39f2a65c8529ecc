"""FLOPs and fusions of a compiled XLA program, counted from its optimised HLO text.

``compiled.as_text()`` (the module after XLA's passes) is parsed line by line into its
computations (name -> instructions: name, shape, opcode, the rest of the line); two walks over it:

- :func:`hlo_flops`: FLOPs and transcendentals of one run of the module. XLA's cost analysis
  (``compiled.cost_analysis()``) counts a while-loop body ONCE, whatever its trip count; this walk
  counts each instruction as XLA's ``HloCostAnalysis`` does (elementwise 1 per element,
  transcendentals apart, dot 2 per multiply-add, reduce per reduced element, a conditional's
  costliest branch, data movement free) and multiplies every while body by its trip count, read
  from the ``known_trip_count`` XLA attaches to the loop (the 1 kHz scans, the plant substeps). A
  while without one counts once and is reported (``unknown_trips``). With all trip counts set to
  1 it reproduces XLA's own number up to the ops it does not model (``jaxmon bench`` checks it
  on every run: ``flops_xla`` vs ``flops_once``).
- :func:`loop_fusions`: the fusions (each one kernel, one pass over its operands in memory), the
  sine / cosine instructions and the range reductions of ``numerics.sin_cos`` (round-nearest-even)
  in the body of each while loop, nested loops apart, by the
  loop's ``op_name`` (what tests/analysis/test_hlo.py holds the sweep program to).

Caveats: the parser reads the text format of the XLA that jax ships (instruction lines
``%name = shape opcode(...)``, ``known_trip_count``, ``op_name`` metadata); a format change shows
as a count that no longer matches XLA's once-per-loop number. Custom calls and collectives count
as free.
"""

from __future__ import annotations

import math
import re
from typing import Any

_TRANSCENDENTAL = {
    "exponential", "exponential-minus-one", "log", "log-plus-one", "logistic", "power", "sqrt",
    "cbrt", "rsqrt", "tanh", "sine", "cosine", "tan", "atan2", "erf",
}
_FREE = {
    "parameter", "constant", "get-tuple-element", "tuple", "bitcast", "broadcast", "reshape",
    "transpose", "copy", "slice", "dynamic-slice", "dynamic-update-slice", "concatenate", "pad",
    "iota", "reverse", "gather", "bitcast-convert", "optimization-barrier", "after-all",
    "partition-id", "replica-id", "copy-start", "copy-done", "rng-bit-generator",
    "rng-get-and-update-state", "custom-call", "all-reduce", "all-gather", "collective-permute",
    "send", "recv", "send-done", "recv-done", "infeed", "outfeed", "domain", "add-dependency",
}


# ---------------------------------------------------------------------------------------------
# FLOPs of an optimised HLO module, trip counts included


def _elements(shape: str) -> int:
    """Number of elements of an HLO array type such as ``f64[256,3]{1,0}`` (0 for tuples)."""
    m = re.match(r"\s*[a-z0-9]+\[([0-9,]*)\]", shape)
    if not m:
        return 0
    dims = [int(d) for d in m.group(1).split(",") if d]
    return math.prod(dims)


def _dims(shape: str) -> list[int]:
    m = re.match(r"\s*[a-z0-9]+\[([0-9,]*)\]", shape)
    return [int(d) for d in m.group(1).split(",") if d] if m else []


_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%([\w.\-]+)\s*=\s*(.+?)\s+([a-z][a-z0-9\-]*)\((.*)$")
_HEADER = re.compile(r"^(?:ENTRY\s+)?%([\w.\-]+)\s*\(.*\{\s*$")


def _parse_hlo(text: str) -> tuple[dict[str, list[dict]], str]:
    """Computations of an HLO module text: name -> instructions (name, shape, opcode, rest)."""
    comps: dict[str, list[dict]] = {}
    entry, cur = "", None
    for line in text.splitlines():
        h = _HEADER.match(line)
        if h:
            cur = h.group(1)
            comps[cur] = []
            if line.startswith("ENTRY"):
                entry = cur
            continue
        if cur is None:
            continue
        if line.startswith("}"):
            cur = None
            continue
        m = _INSTR.match(line)
        if m:
            name, shape, op, rest = m.groups()
            comps[cur].append(dict(name=name, shape=shape, op=op, rest=rest))
    return comps, entry


def hlo_flops(text: str, trip_counts: bool = True) -> dict[str, Any]:
    """FLOPs and transcendentals of one run of an optimised HLO module (``compiled.as_text()``).

    Counts as XLA's ``HloCostAnalysis`` does: elementwise ops (compare, select, convert
    included) 1 per output element, transcendentals apart, ``dot`` 2 per multiply-add, ``reduce``
    (input - output elements) x its reducer's cost, fusions and calls by their bodies, a
    conditional by its costliest branch, data movement free. Unlike XLA's, a ``while`` costs
    trip count x (body + condition), the trip count read from ``known_trip_count``.

    Args:
        text: the module's text.
        trip_counts: False counts every while body once (what XLA's cost analysis reports).

    Returns:
        dict: flops, transcendentals, loops (op_name of each while nested at most 3 deep ->
        [trip count, flops of all its runs]), unknown_trips (whiles without a trip count).
    """
    comps, entry = _parse_hlo(text)
    memo: dict[tuple[str, int], tuple[float, float]] = {}
    loops: dict[str, list] = {}
    unknown = [0]

    def cost(comp: str, depth: int = 0) -> tuple[float, float]:
        key = (comp, depth)
        if key in memo:
            return memo[key]
        shapes = {i["name"]: i["shape"] for i in comps.get(comp, [])}
        fl = tr = 0.0
        for ins in comps.get(comp, []):
            op, rest, n_out = ins["op"], ins["rest"], _elements(ins["shape"])
            called = re.findall(r"(?:calls|to_apply|body|condition)=%([\w.\-]+)", rest)
            if op in ("fusion", "call"):
                for c in called:
                    f, t = cost(c, depth)
                    fl, tr = fl + f, tr + t
            elif op == "while":
                body = re.search(r"body=%([\w.\-]+)", rest).group(1)
                cond = re.search(r"condition=%([\w.\-]+)", rest).group(1)
                m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', rest)
                n = int(m.group(1)) if m else 1
                if not m:
                    unknown[0] += 1
                reps = n if trip_counts else 1
                fb, tb = cost(body, depth + 1)
                fc, tc = cost(cond, depth + 1)
                fl, tr = fl + reps * (fb + fc), tr + reps * (tb + tc)
            elif op == "conditional":
                branches = re.findall(r"%([\w.\-]+)", (re.search(
                    r"branch_computations=\{([^}]*)\}", rest) or re.search(
                    r"(true_computation=.*)", rest)).group(1))
                costs = [cost(b, depth) for b in branches if b in comps] or [(0.0, 0.0)]
                f, t = max(costs)
                fl, tr = fl + f, tr + t
            elif op == "dot":
                lhs = re.match(r"\s*%([\w.\-]+)", rest).group(1)
                cdims = re.search(r"lhs_contracting_dims=\{([0-9,]*)\}", rest)
                ld = _dims(shapes.get(lhs, ""))
                k = math.prod(ld[int(d)] for d in cdims.group(1).split(",") if d) if cdims else 1
                fl += 2.0 * n_out * k
            elif op in ("reduce", "reduce-window"):
                src = re.match(r"\s*%([\w.\-]+)", rest).group(1)
                n_in = _elements(shapes.get(src, ""))
                f, t = cost(called[0], depth) if called else (1.0, 0.0)
                out = n_out if n_out else 1
                fl, tr = fl + max(n_in - out, 0) * f, tr + max(n_in - out, 0) * t
            elif op in _TRANSCENDENTAL:
                tr += n_out
            elif op not in _FREE:
                fl += n_out
        memo[key] = (fl, tr)
        return fl, tr

    fl, tr = cost(entry)

    def walk(comp: str, mult: float, depth: int) -> None:
        """Record each while (nesting depth <= 2) with the flops of all its runs."""
        for ins in comps.get(comp, []):
            op, rest = ins["op"], ins["rest"]
            if op == "while":
                body = re.search(r"body=%([\w.\-]+)", rest).group(1)
                cond = re.search(r"condition=%([\w.\-]+)", rest).group(1)
                m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', rest)
                n = int(m.group(1)) if (m and trip_counts) else 1
                name = re.search(r'op_name="([^"]+)"', rest)
                label = name.group(1) if name else ins["name"]
                f = n * mult * (cost(body, depth + 1)[0] + cost(cond, depth + 1)[0])
                if label in loops and loops[label][0] != n:  # same op_name, another loop
                    label = f"{label} (x{n})"
                loops.setdefault(label, [n, 0.0])[1] += f
                if depth < 2:
                    walk(body, mult * n, depth + 1)
            elif op in ("call", "conditional"):
                for c in re.findall(r"(?:to_apply=|branch_computations=\{|, )%([\w.\-]+)", rest):
                    walk(c, mult, depth)

    walk(entry, 1.0, 0)
    return dict(flops=fl, transcendentals=tr, loops=loops, unknown_trips=unknown[0])


def loop_fusions(text: str) -> dict[str, dict[str, int]]:
    """Fusions in the bodies of an optimised HLO module's while loops.

    Returns ``{op_name of the loop: {"fusions": fusion instructions in its body, nested loops
    apart, "trips": known trip count (0 if unknown), "sine" / "cosine": transcendentals in the
    body's fusions, "round": its round-nearest-even instructions (one per angle that
    :func:`jaxmon._src.numerics.sin_cos` reduces)}}``; loops sharing an op_name are told apart by a
    `` #k`` suffix.
    """
    comps, entry = _parse_hlo(text)
    out: dict[str, dict[str, int]] = {}

    def ops(comp: str, seen: frozenset = frozenset()) -> dict[str, int]:
        """Opcode counts of comp and the fusions / calls it makes (not its nested loops)."""
        counts: dict[str, int] = {}
        for ins in comps.get(comp, []):
            counts[ins["op"]] = counts.get(ins["op"], 0) + 1
            if ins["op"] in ("fusion", "call"):
                for c in re.findall(r"(?:calls|to_apply)=%([\w.\-]+)", ins["rest"]):
                    if c not in seen:
                        for k, v in ops(c, seen | {c}).items():
                            if k != "fusion" or ins["op"] == "call":
                                counts[k] = counts.get(k, 0) + v
        return counts

    def walk(comp: str, seen: frozenset) -> None:
        for ins in comps.get(comp, []):
            rest = ins["rest"]
            if ins["op"] == "while":
                body = re.search(r"body=%([\w.\-]+)", rest).group(1)
                m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', rest)
                name = re.search(r'op_name="([^"]+)"', rest)
                label = name.group(1) if name else ins["name"]
                k, base = 1, label
                while label in out:
                    k += 1
                    label = f"{base} #{k}"
                c = ops(body)
                out[label] = dict(fusions=c.get("fusion", 0), trips=int(m.group(1)) if m else 0,
                                  sine=c.get("sine", 0), cosine=c.get("cosine", 0),
                                  round=c.get("round-nearest-even", 0))
                if body not in seen:
                    walk(body, seen | {body})
            elif ins["op"] in ("call", "conditional", "fusion"):
                for c in re.findall(r"(?:to_apply|calls)=%([\w.\-]+)"
                                    r"|branch_computations=\{([^}]*)\}", rest):
                    for name in re.findall(r"[\w.\-]+", " ".join(c)):
                        if name in comps and name not in seen:
                            walk(name, seen | {name})

    walk(entry, frozenset({entry}))
    return out
