"""The chain plants' SIMD blocks: one lane's derivative as straight-line code, traced from the chain's equations.

:mod:`edt_gym.physics.chain` writes the chain's equations once, in a lane form whose loops over the links run at
run time; that form is the one-row code of every public function there.  A loop over a block's lanes around it
does not vectorize: its inner loops over the links and the matrix rows have run-time bounds and offsets, so
LLVM can prove neither their trip counts nor the independence of the lanes.  For a plant's block the chain's
size is fixed, so this module *traces* the lane-form derivative (:func:`edt_gym.physics.chain._accel_l`) once per
chain size in Python, with symbolic values in place of the numbers: every arithmetic operation is recorded, in
the order Python evaluates it, as one line of a straight-line function of one lane, and every intermediate of
the scratch becomes a local variable.  The opaque pieces (sincos, square roots, the half-tether integrals, the
dipole's direction, the field factor) are recorded as calls of the same numba functions.  The generated
function is the block's derivative for :func:`edt_gym.physics.integrators.rk4_loops`, which makes it one SIMD
loop over the lanes per RK4 stage, as for the rigid plants.

The same IEEE operations in the same order (no constant folding except the exact identities x * 1 and
1 * x; no fast-math) give a lane the bits of :func:`edt_gym.physics.chain.chain_rk4` for its row
(tests/physics/test_chain_block.py checks them).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Iterator
from typing import Any

import numba as nb

from edt_gym.physics import chain, layout
from edt_gym.physics.integrators import by_width, rk4_loops

__all__ = ["block_derivative_source", "chain_block_integrator", "tensions_function", "tensions_source"]

_LOCK = threading.Lock()


class _Trace:
    """The lines recorded so far and a counter of fresh names."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.count = 0

    def emit(self, expr: str, outputs: int = 1) -> Any:
        names = [f"v{self.count + k}" for k in range(outputs)]
        self.count += outputs
        self.lines.append(f"{', '.join(names)} = {expr}")
        syms = tuple(_Sym(self, n) for n in names)
        return syms[0] if outputs == 1 else syms


def _text(value: Any) -> str:
    """A value as source: a symbol's name or a float's exact literal."""
    if isinstance(value, _Sym):
        return value.name
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"non-finite constant {v!r} in a traced derivative")
        return f"({v!r})"
    raise TypeError(f"cannot trace a value of type {type(value).__name__}")


class _Sym:
    """A float64 of the traced lane: arithmetic on it records a line and returns a new symbol."""

    __slots__ = ("name", "trace")

    def __init__(self, trace: _Trace, name: str) -> None:
        self.trace = trace
        self.name = name

    def _op(self, a: Any, op: str, b: Any) -> Any:
        if op == "*":  # the exact identities only: x * 1 = 1 * x = x for every float64 x
            if not isinstance(a, _Sym) and float(a) == 1.0:
                return b
            if not isinstance(b, _Sym) and float(b) == 1.0:
                return a
        return self.trace.emit(f"{_text(a)} {op} {_text(b)}")

    def __add__(self, o: Any) -> Any:
        return self._op(self, "+", o)

    def __radd__(self, o: Any) -> Any:
        return self._op(o, "+", self)

    def __sub__(self, o: Any) -> Any:
        return self._op(self, "-", o)

    def __rsub__(self, o: Any) -> Any:
        return self._op(o, "-", self)

    def __mul__(self, o: Any) -> Any:
        return self._op(self, "*", o)

    def __rmul__(self, o: Any) -> Any:
        return self._op(o, "*", self)

    def __truediv__(self, o: Any) -> Any:
        return self._op(self, "/", o)

    def __rtruediv__(self, o: Any) -> Any:
        return self._op(o, "/", self)

    def __neg__(self) -> Any:
        return self.trace.emit(f"-{self.name}")

    def __bool__(self) -> bool:
        raise TypeError("a traced value decides a branch: the chain's lane form must branch on sizes only")


class _Block:
    """An array of the traced lane: a read of a row nobody wrote loads it (``load``: its source, e.g.
    ``"w[{row} * L + i]"`` for a block, ``"x[{row}]"`` for a row; only the rows below ``first_scratch`` -- state,
    currents, time, parameters -- and the ``readable`` rows may be read so); writes keep their value as a local,
    never stored.  ``prm``: the source of the lane's parameter tuple from row ``{first}``."""

    def __init__(self, trace: _Trace, first_scratch: int, readable: range, preset: dict[int, Any],
                 load: str = "w[{row} * L + i]", prm: str = "_lane_prm(w, {first}, L, i)") -> None:  # fmt: skip
        self.trace = trace
        self.first_scratch = first_scratch
        self.readable = readable
        self.cells: dict[int, Any] = dict(preset)
        self.load = load
        self.prm = prm

    def __getitem__(self, row: int) -> Any:
        if row in self.cells:
            return self.cells[row]
        if row >= self.first_scratch and row not in self.readable:
            raise RuntimeError(f"the traced derivative reads scratch row {row} before writing it")
        value = self.trace.emit(self.load.format(row=row))
        self.cells[row] = value
        return value

    def __setitem__(self, row: int, value: Any) -> None:
        self.cells[row] = value


class _Params:
    """The lane's packed parameters: the tuple ``prm`` of the generated code (built once), read entry by entry."""

    def __init__(self, trace: _Trace, block: _Block, first: int) -> None:
        self.block = block
        self.first = first
        self.name = "prm"
        trace.lines.append(f"prm = {block.prm.format(first=first)}")

    def __getitem__(self, k: int) -> Any:
        return self.block[self.first + int(k)]


def _call(trace: _Trace, fn: str, outputs: int) -> Any:
    def record(*args: Any) -> Any:
        return trace.emit(f"{fn}({', '.join(a.name if isinstance(a, _Params) else _text(a) for a in args)})", outputs)

    return record


class _Math:
    def __init__(self, trace: _Trace) -> None:
        self.sqrt = _call(trace, "math.sqrt", 1)


@contextlib.contextmanager
def _traced(trace: _Trace) -> Iterator[None]:
    """The chain module's lane-form functions as plain Python and its opaque pieces as recorders, for a trace."""
    swaps = {
        "_geometry_l": chain._geometry_l.py_func,
        "_forces_l": chain._forces_l.py_func,
        "_factor_mass_l": chain._factor_mass_l.py_func,
        "_response_l": chain._response_l.py_func,
        "_store_l": chain._store_l.py_func,
        "_accel_l": chain._accel_l.py_func,
        "_orbit_accel": chain._orbit_accel.py_func,
        "sincos": _call(trace, "sincos", 2),
        "_half_tether_from_radii": _call(trace, "_half_tether_from_radii", 1),
        "_tether_forces": _call(trace, "_tether_forces", 6),
        "_moment_local": _call(trace, "_moment_local", 6),
        "field_factor": _call(trace, "field_factor", 1),
        "_lane_prm": lambda pa, o, L, i: _Params(trace, pa, o),
        "math": _Math(trace),
    }
    with _LOCK:
        saved = {name: getattr(chain, name) for name in swaps}
        try:
            for name, value in swaps.items():
                setattr(chain, name, value)
            yield
        finally:
            for name, value in saved.items():
                setattr(chain, name, value)


def _compile(source: str, name: str, lanes: int, inline: bool = True) -> Any:
    """The numba function of a traced ``source`` (its names: the chain's opaque pieces; ``L`` = ``lanes``), inlined
    into its callers (a block's derivative: the lane loop around it must see its body) or, with ``inline=False``,
    compiled once and called (the tensions: its callers are many, each copy is minutes of compilation)."""
    namespace: dict[str, Any] = {
        "math": math,
        "L": int(lanes),
        "sincos": chain.sincos,
        "_half_tether_from_radii": chain._half_tether_from_radii,
        "_tether_forces": chain._tether_forces,
        "_moment_local": chain._moment_local,
        "field_factor": chain.field_factor,
        "_lane_prm": chain._lane_prm,
    }
    fn = source.split("(", 1)[0].removeprefix("def ")
    exec(compile(source, f"<edt_gym.physics.chain_block.{name}>", "exec"), namespace)
    return nb.njit(**{**(chain._INLINE if inline else chain._JIT), "cache": False})(namespace[fn])


def block_derivative_source(links: tuple[int, int], three_d: bool, rows: tuple[int, int, int, int, int],
                            row_y: int) -> str:  # fmt: skip
    """The source of ``derivative(w, i, dt, arg)``: the 2 nq derivatives of lane ``i`` of a block at its stage
    point (rows ``row_y``..), the currents, the time row + ``dt`` (s) and the lane's parameters; ``rows`` are the
    block's first rows of the state, currents, time, packed parameters (rigid, then the chain's) and scratch.
    ``arg`` is unused."""
    nl, n1 = int(links[0]) + int(links[1]), int(links[0])
    three = bool(three_d)
    nq = 2 + (2 * nl if three else nl)
    _ox, ou, ot, op, ow = rows
    oc = op + layout.N_PACKED
    trace = _Trace()
    osc = chain._work_offsets(nl, nq - 2, nq)[14]
    od = chain._work_offsets(nl, nq - 2, nq)[13] + 4 * nq  # the output rows: the RK4 buffers' third region
    block = _Block(trace, ow, range(row_y, row_y + 2 * nq), {ow + osc + chain._S_T: _Sym(trace, "t_")})
    accel = chain._accel_l.py_func  # (inside the trace, the module's names are the swapped ones)
    with _traced(trace):
        accel(block, row_y, block, ou, block, op, block, oc, block, ow, 1, nl, n1, three, True, block, ow + od)
    outs = [block[row_y + nq + r] for r in range(nq)] + [block.cells[ow + od + r] for r in range(nq)]
    body = [f"t_ = w[{ot} * L + i] + dt", *trace.lines, f"return ({', '.join(_text(v) for v in outs)},)"]
    return "def derivative(w, i, dt, arg):\n" + "\n".join(f"    {line}" for line in body) + "\n"


def tensions_source(links: tuple[int, int], three_d: bool) -> str:
    """The source of ``tensions(x, p, i1, i2, t)``: the L link tensions (a tuple, N) of the chain state ``x``
    (2 nq,) with the row's packed parameters ``p`` (the rigid models' layout.N_PACKED entries, then
    :func:`edt_gym.physics.chain.pack_chain`'s), currents i1, i2 (A), time t (s): the trace of
    :func:`edt_gym.physics.chain._tensions_l` (the bits of :func:`edt_gym.physics.chain.chain_tensions`)."""
    nl, n1 = int(links[0]) + int(links[1]), int(links[0])
    three = bool(three_d)
    nq = 2 + (2 * nl if three else nl)
    osc = chain._work_offsets(nl, nq - 2, nq)[14]
    trace = _Trace()
    preset = {osc + chain._S_T: _Sym(trace, "t"), osc + chain._S_I: _Sym(trace, "i1"),
              osc + chain._S_I + 1: _Sym(trace, "i2")}  # fmt: skip
    rows = 1 << 30
    x = _Block(trace, rows, range(0), {}, load="x[{row}]")
    p = _Block(trace, rows, range(0), {}, load="p[{row}]", prm="_lane_prm(p, {first}, 1, 0)")
    work = _Block(trace, 0, range(0), preset)
    out = _Block(trace, 0, range(0), {})
    tensions = chain._tensions_l.py_func
    with _traced(trace):
        tensions(x, 0, work, osc + chain._S_I, p, 0, p, layout.N_PACKED, work, 0, 1, nl, n1, three, out, 0)
    body = [*trace.lines, f"return ({', '.join(_text(out.cells[j]) for j in range(nl))},)"]
    return "def tensions(x, p, i1, i2, t):\n" + "\n".join(f"    {line}" for line in body) + "\n"


def tensions_function(links: tuple[int, int], three_d: bool) -> Any:
    """The compiled ``tensions(x, p, i1, i2, t)`` of :func:`tensions_source` (called, not inlined)."""
    name = f"tensions_{'3d_' if three_d else ''}{links[0]}x{links[1]}"
    return _compile(tensions_source(links, three_d), name, 1, inline=False)


def chain_block_integrator(links: tuple[int, int], three_d: bool, lanes: int, rows: tuple[int, int, int, int, int],
                           row_y: int, row_k: int, cache: bool = True) -> tuple[Any, Any]:  # fmt: skip
    """``(integrate(w, width, h, nsub), rk4_one(w, h, nsub))``: classical RK4 of the chain
    (:func:`edt_gym.physics.chain.chain_rk4`'s steps) in every lane of a structure-of-arrays block of ``lanes``
    lanes or of one lane, its derivative the traced straight-line code (:func:`block_derivative_source`).
    ``row_y``, ``row_k``: two scratch regions of 2 nq rows (the stage point and the running sums); the time row
    advances by h per substep."""
    nl = int(links[0]) + int(links[1])
    ns = 2 * (2 + (2 * nl if three_d else nl))
    source = block_derivative_source(links, three_d, rows, row_y)
    loops = []
    for width in (int(lanes), 1):
        name = f"derivative_{'3d_' if three_d else ''}{links[0]}x{links[1]}_L{width}"
        loops.append(rk4_loops(_compile(source, name, width), width, rows[0], ns, rows[2], row_y, row_k, cache))
    block_loops, one_loops = loops
    jit = {**chain._JIT, "cache": cache}

    @nb.njit(**jit)
    def rk4_block(w, h, nsub):
        block_loops.run(w, 0.0, h, nsub)

    @nb.njit(**jit)
    def rk4_one(w, h, nsub):
        one_loops.run_one(w, 0.0, h, nsub)

    return by_width(rk4_block, rk4_one, int(lanes)), rk4_one
