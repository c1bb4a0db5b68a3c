"""The GLSL back-end of :mod:`.ops`: a recorder that writes each operation as a line of GLSL.

Inside ``with Recorder() as rec:`` the model code runs on :class:`Expr` values; every operation
appends ``T tN = ...;`` to the current block and returns the new temporary. :func:`function_call`
records a function's body once per distinct text (identical bodies share one GLSL function),
:func:`if_stmt` and :func:`while_loop` write ``if`` / ``while`` blocks. :meth:`Recorder.define`
names an entry point (``float fabric_dist(vec3 p, ...)``), and :meth:`Recorder.source` returns
every function in definition order. The code is the common subset of ``#version 330 core`` and
WebGL2's ``#version 300 es`` (no ``fma``, no ``precise``, integer textures read by ``texelFetch``).

Values reach the code only as data: :meth:`Recorder.parameter` reads slot ``i`` of one float
texture of parameters (``prm(i)``), :meth:`Recorder.table` an integer or float texture, so an
edit re-uploads numbers and compiles nothing. A function body may read its arguments, parameters
and tables, never a temporary of the caller (checked: the Dr.Jit back-end has no such limit, so
the model code keeps this rule for both).
"""
from __future__ import annotations

import hashlib
import math

import numpy as np

TYPES = ("float", "int", "uint", "bool")
#: Parameter and table textures wrap into rows of this many texels (within GL / WebGL2 limits).
TEX_WIDTH = 4096

_STACK: list["Recorder"] = []


def current() -> "Recorder":
    if not _STACK:
        raise RuntimeError("no GLSL recorder is active (use `with Recorder():`)")
    return _STACK[-1]


def literal(x, kind: str) -> str:
    """A GLSL literal of type ``kind`` for the Python number ``x``."""
    if kind == "bool":
        return "true" if x else "false"
    if kind == "uint":
        return f"{int(x) % (1 << 32)}u"
    if kind == "int":
        return str(int(x))
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite constant {x} in generated GLSL")
    s = repr(x)
    if "e" in s or "E" in s:
        m, e = s.lower().split("e")
        if "." not in m:
            m += ".0"
        return f"{m}e{e}"
    return s if "." in s else s + ".0"


def fl(x: float) -> str:
    """A GLSL float literal (for hand-written GLSL around the recorded code)."""
    return literal(x, "float")


class Expr:
    """A recorded scalar: its GLSL type, the code that names it, and the function it belongs to
    (None: valid anywhere -- literals, parameters, uniforms)."""

    __slots__ = ("kind", "code", "scope")

    def __init__(self, kind: str, code: str, scope):
        self.kind, self.code, self.scope = kind, code, scope

    def __bool__(self):
        raise TypeError("a recorded GLSL value has no truth value: branch with ops.select / ops.if_stmt")

    # arithmetic --------------------------------------------------------------------------------
    def __add__(self, o):
        return _binary("+", self, o)

    def __radd__(self, o):
        return _binary("+", o, self)

    def __sub__(self, o):
        return _binary("-", self, o)

    def __rsub__(self, o):
        return _binary("-", o, self)

    def __mul__(self, o):
        return _binary("*", self, o)

    def __rmul__(self, o):
        return _binary("*", o, self)

    def __truediv__(self, o):
        return _binary("/", self, o)

    def __rtruediv__(self, o):
        return _binary("/", o, self)

    def __mod__(self, o):
        return _binary("%", self, o, integer=True)

    def __rshift__(self, o):
        return _binary(">>", self, o, integer=True)

    def __lshift__(self, o):
        return _binary("<<", self, o, integer=True)

    def __neg__(self):
        return current().temp(self.kind, f"-{self.code}", (self,))

    # comparisons ---------------------------------------------------------------------------------
    def __lt__(self, o):
        return _compare("<", self, o)

    def __le__(self, o):
        return _compare("<=", self, o)

    def __gt__(self, o):
        return _compare(">", self, o)

    def __ge__(self, o):
        return _compare(">=", self, o)

    def __eq__(self, o):  # noqa: D105  (elementwise, as Dr.Jit's)
        return _compare("==", self, o)

    def __ne__(self, o):
        return _compare("!=", self, o)

    __hash__ = None

    # logic / bits ----------------------------------------------------------------------------------
    def __and__(self, o):
        return _logic("&&", "&", self, o)

    __rand__ = __and__

    def __or__(self, o):
        return _logic("||", "|", self, o)

    __ror__ = __or__

    def __xor__(self, o):
        return _logic("^^", "^", self, o)

    def __invert__(self):
        if self.kind == "bool":
            return current().temp("bool", f"!{self.code}", (self,))
        return current().temp(self.kind, f"~{self.code}", (self,))


def _kind_of(x) -> str:
    if isinstance(x, Expr):
        return x.kind
    if isinstance(x, bool):
        return "bool"
    if isinstance(x, int):
        return "int"
    return "float"


def as_expr(x, kind: str | None = None) -> Expr:
    """``x`` as an Expr of ``kind`` (Python numbers become literals; ints and uints convert to
    float where a float is wanted, as Dr.Jit promotes them)."""
    if isinstance(x, Expr):
        if kind is None or kind == x.kind:
            return x
        return convert(x, kind)
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    k = kind or _kind_of(x)
    return Expr(k, literal(x, k), None)


def _common(a, b) -> str:
    ka, kb = _kind_of(a), _kind_of(b)
    if isinstance(a, Expr) and not isinstance(b, Expr):
        return ka if not (ka in ("int", "uint") and isinstance(b, float)) else "float"
    if isinstance(b, Expr) and not isinstance(a, Expr):
        return kb if not (kb in ("int", "uint") and isinstance(a, float)) else "float"
    if ka == kb:
        return ka
    if "float" in (ka, kb):
        return "float"
    raise TypeError(f"GLSL: mixing {ka} and {kb}; convert explicitly")


def _binary(op, a, b, integer=False) -> Expr:
    k = _common(a, b)
    if integer and k not in ("int", "uint"):
        raise TypeError(f"GLSL: '{op}' needs integers, got {k}")
    ea, eb = as_expr(a, k), as_expr(b, k)
    return current().temp(k, f"{ea.code} {op} {eb.code}", (ea, eb))


def _compare(op, a, b) -> Expr:
    k = _common(a, b)
    ea, eb = as_expr(a, k), as_expr(b, k)
    return current().temp("bool", f"{ea.code} {op} {eb.code}", (ea, eb))


def _logic(bool_op, bit_op, a, b) -> Expr:
    k = _common(a, b)
    ea, eb = as_expr(a, k), as_expr(b, k)
    if k == "bool":
        return current().temp("bool", f"{ea.code} {bool_op} {eb.code}", (ea, eb))
    if k not in ("int", "uint"):
        raise TypeError(f"GLSL: '{bit_op}' needs integers or booleans, got {k}")
    return current().temp(k, f"{ea.code} {bit_op} {eb.code}", (ea, eb))


def call1(name, x) -> Expr:
    e = as_expr(x, "float" if name not in ("abs", "sign") else None)
    return current().temp(e.kind, f"{name}({e.code})", (e,))


def call2(name, a, b) -> Expr:
    k = _common(a, b)
    if name == "atan":
        k = "float"
    ea, eb = as_expr(a, k), as_expr(b, k)
    return current().temp(k, f"{name}({ea.code}, {eb.code})", (ea, eb))


def fma(a, b, c) -> Expr:
    return as_expr(a, "float") * b + c


def isfinite(x) -> Expr:
    e = as_expr(x, "float")
    return current().temp("bool", f"!(isinf({e.code}) || isnan({e.code}))", (e,))


def select(mask, a, b) -> Expr:
    m = as_expr(mask, "bool")
    k = _common(a, b)
    ea, eb = as_expr(a, k), as_expr(b, k)
    return current().temp(k, f"{m.code} ? {ea.code} : {eb.code}", (m, ea, eb))


def convert(x, kind: str) -> Expr:
    e = as_expr(x)
    if e.kind == kind:
        return e
    if e.kind == "bool" or kind == "bool":
        raise TypeError(f"GLSL: no conversion between {e.kind} and {kind}")
    return current().temp(kind, f"{kind}({e.code})", (e,))


# ------------------------------------------------------------------------------------------------
# Data


class Table:
    """A texture of one scalar per texel read by index (``float``, ``uint`` or ``int``)."""

    def __init__(self, rec: "Recorder", name: str, data: np.ndarray, kind: str, hint: str = "", shape=None):
        self.rec, self.name, self.kind = rec, name, kind
        self.data = np.asarray(data).ravel()
        self.size = max(self.data.size, 1)
        self.name_hint, self.shape_hint = hint, shape      # what the table holds (for tools)

    @property
    def sampler(self) -> str:
        return {"float": "sampler2D", "uint": "usampler2D", "int": "isampler2D"}[self.kind]

    def texture(self) -> np.ndarray:
        """(rows, width) array to upload: width min(n, TEX_WIDTH), zero padded."""
        dtype = {"float": np.float32, "uint": np.uint32, "int": np.int32}[self.kind]
        width = min(self.size, TEX_WIDTH)
        rows = -(-self.size // width)
        out = np.zeros(rows * width, dtype)
        out[:self.data.size] = self.data.astype(dtype)
        return out.reshape(rows, width)

    def read(self, index, active=True) -> Expr:
        i = as_expr(index, "uint" if isinstance(index, int) else None)
        if i.kind == "float":
            i = convert(i, "uint")
        elif i.kind == "int":
            i = convert(i, "uint")
        return self.rec.temp(self.kind, f"{self.name}_at({i.code})", (i,))

    def declaration(self) -> str:
        """The sampler, its entry count ``{name}_n`` and the read function. The table's size is
        data (a uniform and the texture's own width), so a table that grows compiles nothing."""
        return (f"uniform highp {self.sampler} {self.name};\n"
                f"uniform uint {self.name}_n;\n"
                f"{self.kind} {self.name}_at(uint i) {{ i = min(i, {self.name}_n - 1u); "
                f"uint w = uint(textureSize({self.name}, 0).x); "
                f"return texelFetch({self.name}, ivec2(int(i % w), int(i / w)), 0).r; }}")


class Recorder:
    """One GLSL program part: parameters, tables, functions, and the block being written."""

    def __init__(self, prefix: str = "p"):
        self.prefix = prefix
        self.n = 0
        self.block: list[str] = []
        self.scope = None                 # the function being recorded (None: global)
        self.functions: dict[str, str] = {}   # name -> definition, in order
        self._bodies: dict[str, str] = {}     # body hash -> function name
        self.params: list[float] = []
        self.param_names: list[str] = []
        self.uparams: list[int] = []
        self.uparam_names: list[str] = []
        self.tables: list[Table] = []
        self._indent = 1

    def __enter__(self):
        _STACK.append(self)
        return self

    def __exit__(self, *exc):
        _STACK.pop()

    # temporaries -----------------------------------------------------------------------------
    def temp(self, kind: str, code: str, uses=()) -> Expr:
        for u in uses:
            if isinstance(u, Expr) and u.scope is not None and u.scope is not self.scope:
                raise ValueError(f"GLSL: a function body reads {u.code}, a value of its caller; pass it "
                                 "as an argument (see mitsuba_fabric.field.glsl)")
        self.n += 1
        name = f"{self.prefix}t{self.n}"
        self.block.append("  " * self._indent + f"{kind} {name} = {code};")
        return Expr(kind, name, self.scope)

    def emit(self, line: str):
        self.block.append("  " * self._indent + line)

    # data ----------------------------------------------------------------------------------------
    def parameter(self, value: float, name: str = "") -> Expr:
        """Slot i of the parameter texture (``u_{prefix}_params``) holding ``value`` now."""
        i = len(self.params)
        self.params.append(float(value))
        self.param_names.append(name)
        return Expr("float", f"{self.prefix}_prm({i}u)", None)

    def uparameter(self, value: int, name: str = "") -> Expr:
        """Slot i of the integer parameter texture (``u_{prefix}_uparams``)."""
        i = len(self.uparams)
        self.uparams.append(int(value) % (1 << 32))
        self.uparam_names.append(name)
        return Expr("uint", f"{self.prefix}_uprm({i}u)", None)

    def table(self, data, kind: str, name: str = "", shape=None) -> Table:
        t = Table(self, f"u_{self.prefix}_tab{len(self.tables)}", data, kind, name, shape)
        self.tables.append(t)
        return t

    def parameter_tables(self) -> tuple[Table, Table]:
        """The float and the integer parameter textures (their current values)."""
        return (Table(self, f"u_{self.prefix}_params", np.asarray(self.params, np.float32), "float"),
                Table(self, f"u_{self.prefix}_uparams", np.asarray(self.uparams, np.uint32), "uint"))

    # functions -----------------------------------------------------------------------------------
    def _record(self, fn, arg_kinds):
        """Record ``fn`` on fresh arguments: (parameter list, body lines, results)."""
        saved = (self.block, self.scope, self._indent, self.n)
        scope = object()
        self.block, self.scope, self._indent, self.n = [], scope, 1, 0   # names are per function
        try:
            args = [Expr(k, f"a{i}", scope) for i, k in enumerate(arg_kinds)]
            out = fn(*args)
            outs = out if isinstance(out, tuple) else (out,)
            outs = tuple(as_expr(o) for o in outs)
            for o in outs:
                if o.scope is not None and o.scope is not scope:
                    raise ValueError("GLSL: a function returns a value of its caller")
            body = self.block
        finally:
            self.block, self.scope, self._indent, self.n = saved
        return args, body, outs, isinstance(out, tuple)

    def function(self, fn, arg_kinds, name=None) -> tuple[str, tuple[str, ...], bool]:
        args, body, outs, is_tuple = self._record(fn, arg_kinds)
        params = [f"{a.kind} {a.code}" for a in args] + [f"out {o.kind} r{i}" for i, o in enumerate(outs)]
        lines = body + [f"  r{i} = {o.code};" for i, o in enumerate(outs)]
        text = "(" + ", ".join(params) + ") {\n" + "\n".join(lines) + "\n}"
        key = hashlib.sha1(text.encode()).hexdigest()
        if name is None:
            if key in self._bodies:
                return self._bodies[key], tuple(o.kind for o in outs), is_tuple
            name = f"{self.prefix}_f{len(self._bodies)}"
            self._bodies[key] = name
        self.functions[name] = f"void {name}{text}"
        return name, tuple(o.kind for o in outs), is_tuple

    def define(self, name: str, fn, arg_kinds) -> None:
        """An entry point ``void name(args..., out results...)`` called by the shader."""
        self.function(fn, arg_kinds, name=name)

    def source(self) -> str:
        pf, pu = self.parameter_tables()
        decl = [pf.declaration().replace(f"{pf.name}_at(", f"{self.prefix}_prm("),
                pu.declaration().replace(f"{pu.name}_at(", f"{self.prefix}_uprm(")]
        decl += [t.declaration() for t in self.tables]
        return "\n".join(decl) + "\n" + "\n\n".join(self.functions.values()) + "\n"


def function_call(fn, args):
    rec = current()
    es = [as_expr(a) for a in args]
    name, out_kinds, is_tuple = rec.function(fn, [e.kind for e in es])
    outs = []
    for k in out_kinds:
        rec.n += 1
        outs.append(Expr(k, f"{rec.prefix}t{rec.n}", rec.scope))
    for o in outs:
        rec.emit(f"{o.kind} {o.code};")
    for e in es:
        if e.scope is not None and e.scope is not rec.scope:
            raise ValueError(f"GLSL: call argument {e.code} is a value of another function")
    rec.emit(f"{name}({', '.join([e.code for e in es] + [o.code for o in outs])});")
    return tuple(outs) if is_tuple else outs[0]


def _record_branch(rec, fn, args):
    """Run ``fn`` into a block of its own: (lines, results)."""
    saved = rec.block
    rec.block = []
    rec._indent += 1
    try:
        res = fn(*args)
        lines = rec.block
    finally:
        rec.block = saved
        rec._indent -= 1
    return lines, res


def if_stmt(args, cond, true_fn, false_fn):
    rec = current()
    c = as_expr(cond, "bool")
    lines_t, res_t = _record_branch(rec, true_fn, args)
    is_tuple = isinstance(res_t, tuple)
    res_t = res_t if is_tuple else (res_t,)
    kinds = [as_expr(r).kind for r in res_t]

    def false_converted(*a):
        r = false_fn(*a)
        r = r if isinstance(r, tuple) else (r,)
        return tuple(as_expr(x, k) for x, k in zip(r, kinds))
    lines_f, res_f = _record_branch(rec, false_converted, args)
    outs = []
    for r in res_t:
        rec.n += 1
        outs.append(Expr(as_expr(r).kind, f"{rec.prefix}t{rec.n}", rec.scope))
    pad = "  " * (rec._indent + 1)
    for o in outs:
        rec.emit(f"{o.kind} {o.code};")
    rec.emit(f"if ({c.code}) {{")
    rec.block += lines_t + [f"{pad}{o.code} = {as_expr(r, o.kind).code};" for o, r in zip(outs, res_t)]
    rec.emit("} else {")
    rec.block += lines_f + [f"{pad}{o.code} = {as_expr(r, o.kind).code};" for o, r in zip(outs, res_f)]
    rec.emit("}")
    return tuple(outs) if is_tuple else outs[0]


def while_loop(state, cond, body):
    rec = current()
    vars_ = _state_vars(rec, state)
    rec.emit("while (true) {")
    rec._indent += 1
    try:
        c = as_expr(cond(*vars_), "bool")
        rec.emit(f"if (!{c.code}) break;")
        _assign(rec, vars_, body(*vars_))
    finally:
        rec._indent -= 1
    rec.emit("}")
    return tuple(vars_)


def repeat(count: int, state, body):
    """``for (int k = 0; k < count; ++k)`` over loop variables initialised from ``state``."""
    rec = current()
    vars_ = _state_vars(rec, state)
    rec.n += 1
    k = Expr("int", f"{rec.prefix}k{rec.n}", rec.scope)
    rec.emit(f"for (int {k.code} = 0; {k.code} < {int(count)}; ++{k.code}) {{")
    rec._indent += 1
    try:
        _assign(rec, vars_, body(k, *vars_))
    finally:
        rec._indent -= 1
    rec.emit("}")
    return tuple(vars_)


def _state_vars(rec, state):
    vars_ = []
    for s in state:
        e = as_expr(s)
        rec.n += 1
        v = Expr(e.kind, f"{rec.prefix}s{rec.n}", rec.scope)
        rec.emit(f"{e.kind} {v.code} = {e.code};")
        vars_.append(v)
    return vars_


def _assign(rec, vars_, new):
    """Loop variables := new values, as one parallel assignment (a new value may be another
    loop variable, read before it is overwritten)."""
    new = new if isinstance(new, tuple) else (new,)
    if len(new) != len(vars_):
        raise ValueError(f"GLSL: a loop body returns {len(new)} values for {len(vars_)} loop variables")
    new = [as_expr(x, v.kind) for x, v in zip(new, vars_)]
    names = {v.code for v in vars_}
    changed = [(v, x) for v, x in zip(vars_, new) if x.code != v.code]
    if any(x.code in names for _, x in changed):
        changed = [(v, rec.temp(x.kind, x.code, (x,))) for v, x in changed]
    for v, x in changed:
        rec.emit(f"{v.code} = {x.code};")
