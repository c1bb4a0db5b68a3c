"""The restricted form in which the fields and the tracer are written, once, for two back-ends.

Model code (:mod:`.sdf`, :mod:`.yarn`, :mod:`.fabric`, :mod:`mitsuba_fabric.tracing.sphere_trace`,
:mod:`mitsuba_fabric.tracing.segment`) is
written against this module only: scalar values (``Float``, ``UInt``, ``Int``, ``Bool``) combined
by Python's operators and the functions below, small vectors as :class:`Vec3` of scalars, tables
read by :func:`gather`, data-dependent control flow by :func:`if_stmt` and :func:`while_loop`,
and function boundaries by :func:`call`. Python's own ``if`` and ``for`` only see structure (which
layers, levels and features exist), never values. A value is either

* a Dr.Jit array of the current Mitsuba variant (``mi.Float``, ``mi.UInt32``, ...): every
  function maps to Dr.Jit's, :func:`call` to a symbolic call (the body is compiled once however
  many call sites it has), :func:`if_stmt` / :func:`while_loop` to Dr.Jit's symbolic ones; or
* a :class:`~mitsuba_fabric.field.glsl.Expr` of the GLSL recorder, which writes each operation as
  a line of GLSL (330 core and 300 es): :func:`call` becomes a GLSL function, :func:`if_stmt` an
  ``if``, :func:`while_loop` a ``while``.

Python numbers mix with either (they become literals: only structural constants may be Python
numbers; every parameter value reaches the code as data through a back-end, see
:mod:`.params`). The functions dispatch on their arguments' type.
"""
from __future__ import annotations

import math

import drjit as dr

from . import glsl as _g


def _recorded(*xs) -> bool:
    return any(isinstance(x, _g.Expr) for x in xs)


# ------------------------------------------------------------------------------------------------
# Elementwise functions


def sqrt(x):
    return _g.call1("sqrt", x) if _recorded(x) else dr.sqrt(x)


def square(x):
    return x * x


def abs(x):  # noqa: A001  (the restricted form's name)
    return _g.call1("abs", x) if _recorded(x) else dr.abs(x)


def minimum(a, b):
    return _g.call2("min", a, b) if _recorded(a, b) else dr.minimum(a, b)


def maximum(a, b):
    return _g.call2("max", a, b) if _recorded(a, b) else dr.maximum(a, b)


def clip(x, lo, hi):
    return minimum(maximum(x, lo), hi)


def floor(x):
    return _g.call1("floor", x) if _recorded(x) else dr.floor(x)


def round(x):  # noqa: A001
    """Round half to even (Dr.Jit's ``round``, GLSL's ``roundEven``)."""
    return _g.call1("roundEven", x) if _recorded(x) else dr.round(x)


def sign(x):
    return _g.call1("sign", x) if _recorded(x) else dr.sign(x)


def sin(x):
    return _g.call1("sin", x) if _recorded(x) else dr.sin(x)


def cos(x):
    return _g.call1("cos", x) if _recorded(x) else dr.cos(x)


def exp(x):
    return _g.call1("exp", x) if _recorded(x) else dr.exp(x)


def log(x):
    return _g.call1("log", x) if _recorded(x) else dr.log(x)


def sinh(x):
    return _g.call1("sinh", x) if _recorded(x) else dr.sinh(x)


def sincos(x):
    if _recorded(x):
        return _g.call1("sin", x), _g.call1("cos", x)
    return dr.sincos(x)


def atan2(y, x):
    return _g.call2("atan", y, x) if _recorded(y, x) else dr.atan2(y, x)


#: :func:`remainder` is exact for dividends below this (indices of yarns and grid cells are).
REMAINDER_RANGE = 1 << 24


def remainder(x, n, inv_n):
    """x mod n of unsigned integers below :data:`REMAINDER_RANGE` (larger x, such as an index
    made from a non-finite coordinate, are clamped: the result stays in [0, n)), for a divisor
    ``n`` >= 1 that is data, with ``inv_n`` = 1 / n (float data).

    Dr.Jit: a vector integer division by a value that is not a constant is a scalar ``div`` per
    lane on x86 (tens of cycles each), and traps on a zero divisor even in a masked-off lane of a
    symbolic call (which reads its inputs as 0). So the quotient comes from a float multiply,
    exact to +-1 below 2^24, and the remainder from integer arithmetic, corrected once either way.
    GLSL: ``x % n``."""
    if _recorded(x, n):
        return x % maximum(n, 1)
    xi = minimum(x, REMAINDER_RANGE - 1)
    q = to_uint(floor(to_float(xi) * inv_n))
    ni = to_int(n)
    r = to_int(xi) - to_int(q) * ni
    r = select(r < 0, r + ni, r)
    r = select(r >= ni, r - ni, r)
    return to_uint(r)


def fma(a, b, c):
    """a * b + c with one rounding (GLSL: ``fma`` where the target has it, else a * b + c)."""
    return _g.fma(a, b, c) if _recorded(a, b, c) else dr.fma(a, b, c)


def isfinite(x):
    return _g.isfinite(x) if _recorded(x) else dr.isfinite(x)


def select(mask, a, b):
    if _recorded(mask, a, b):
        return _g.select(mask, a, b)
    return dr.select(mask, a, b)


def lerp(a, b, t):
    return a + (b - a) * t


# ------------------------------------------------------------------------------------------------
# Conversions (a float converted to an integer is truncated; a non-finite float never is:
# see :func:`mitsuba_fabric.plugins.bsdfs.lobes.lattice_cell`)


def to_float(x):
    if _recorded(x):
        return _g.convert(x, "float")
    import mitsuba as mi
    return mi.Float(x)


def to_uint(x):
    if _recorded(x):
        return _g.convert(x, "uint")
    import mitsuba as mi
    return mi.UInt32(x)


def to_int(x):
    if _recorded(x):
        return _g.convert(x, "int")
    import mitsuba as mi
    return mi.Int32(x)


_DR_TYPES = {"float": "Float", "uint": "UInt32", "int": "Int32", "bool": "Bool"}


def full(kind: str, value, like):
    """A ``kind`` ("float", "uint", "int", "bool") value equal to ``value`` with the width of
    ``like`` (loop state, results that must not stay literals)."""
    if _recorded(like):
        return _g.as_expr(value, kind)
    import mitsuba as mi
    return dr.full(getattr(mi, _DR_TYPES[kind]), value, dr.width(like))


# ------------------------------------------------------------------------------------------------
# Tables, calls, control flow


def gather(table, index, active=True):
    """Element ``index`` of a table made by a back-end (:meth:`Backend.table`)."""
    return table.read(index, active)


def call(fn, *args):
    """``fn(*args)`` behind a function boundary: Dr.Jit compiles the body once for all its call
    sites (a symbolic call; identical bodies are merged), GLSL writes it as one function. ``fn``
    reads nothing from the enclosing scope's values but its arguments (scalars, flat), and
    returns a scalar or a tuple of scalars."""
    if _recorded(*args):
        return _g.function_call(fn, args)
    import mitsuba as mi
    if args and dr.is_mask_v(args[-1]):
        # dr.switch takes a trailing mask argument as the call's active mask (lanes where it is
        # False are skipped and get zeros): a mask argument is an ordinary one here
        return dr.switch(_zero(mi), [lambda *a: fn(*a[:-1])], *args, _zero(mi))
    return dr.switch(_zero(mi), [fn], *args)


def subroutine(fn, *args):
    """``fn(*args)`` as a function of its own in GLSL (one definition for all call sites, as
    :func:`call`), inlined in Dr.Jit: Dr.Jit merges identical symbolic calls only when they
    contain no calls themselves (a nested call's data lies at an offset that differs per call
    site), so the Dr.Jit code keeps one level of calls (:func:`call`) and inlines what is inside."""
    if _recorded(*args):
        return _g.function_call(fn, args)
    return fn(*args)


def _zero(mi):
    # an opaque index: a literal one would let Dr.Jit inline the body at every call site
    return dr.opaque(mi.UInt32, 0)


def if_stmt(args, cond, true_fn, false_fn, label=None):
    """``true_fn(*args)`` where ``cond`` else ``false_fn(*args)``: a real branch (work is skipped,
    per SIMD packet in Dr.Jit). Both return the same tuple structure."""
    if _recorded(cond, *args):
        return _g.if_stmt(tuple(args), cond, true_fn, false_fn)
    return dr.if_stmt(args=tuple(args), cond=cond, true_fn=true_fn, false_fn=false_fn, label=label)


def while_loop(state, cond, body, labels=None, label=None):
    """``while cond(*state): state = body(*state)``; returns the final state tuple."""
    if _recorded(*state):
        return _g.while_loop(tuple(state), cond, body)
    kw = {} if labels is None else {"labels": labels}
    # Dr.Jit's loop optimisation treats state that stays a literal while the body is recorded as
    # loop invariant and re-records once; state that starts as literals (flags, counters) and
    # depends on other such state for more than one recording makes it fail ("presumed to be
    # constant"). The model's loops carry real state only (invariants are read, not carried).
    with dr.scoped_set_flag(dr.JitFlag.OptimizeLoops, False):
        return dr.while_loop(tuple(state), cond, body, label=label, **kw)


def repeat(count: int, state, body, like=None):
    """``for k in range(count): state = body(k, *state)`` for a structural ``count``; returns the
    final state tuple (``like``: a value of the back-end, where ``state`` may be Python numbers). Dr.Jit unrolls it (``k`` a Python int: no loop, the iterations' code
    interleaves); GLSL writes a ``for`` loop (``k`` an int): shader compilers inline every
    function, so only a loop keeps a single copy of code that runs more than once. Pick
    per-iteration values with :func:`pick`."""
    state = tuple(state)
    if _recorded(like, *state):
        return _g.repeat(count, state, body)
    for k in range(count):
        state = tuple(body(k, *state))
    return state


def pick(k, *options):
    """``options[k]`` for the iteration index ``k`` of :func:`repeat`."""
    if isinstance(k, int):
        return options[k]
    out = options[-1]
    for i in range(len(options) - 2, -1, -1):
        out = select(k == i, options[i], out)
    return out


# ------------------------------------------------------------------------------------------------
# Small vectors of scalars


class Vec3:
    """Three scalars with vector arithmetic (both back-ends)."""

    __slots__ = ("x", "y", "z")

    def __init__(self, x, y, z):
        self.x, self.y, self.z = x, y, z

    def __iter__(self):
        return iter((self.x, self.y, self.z))

    def __add__(self, o):
        return Vec3(self.x + o.x, self.y + o.y, self.z + o.z)

    def __sub__(self, o):
        return Vec3(self.x - o.x, self.y - o.y, self.z - o.z)

    def __neg__(self):
        return Vec3(-self.x, -self.y, -self.z)

    def __mul__(self, s):
        return Vec3(self.x * s, self.y * s, self.z * s)

    __rmul__ = __mul__

    def __truediv__(self, s):
        return Vec3(self.x / s, self.y / s, self.z / s)

    def scaled(self, o):
        """Componentwise product."""
        return Vec3(self.x * o.x, self.y * o.y, self.z * o.z)


def dot(a: Vec3, b: Vec3):
    return a.x * b.x + a.y * b.y + a.z * b.z


def norm(a: Vec3):
    return sqrt(dot(a, a))


def vselect(mask, a: Vec3, b: Vec3) -> Vec3:
    return Vec3(select(mask, a.x, b.x), select(mask, a.y, b.y), select(mask, a.z, b.z))


TWO_PI = 2.0 * math.pi
