"""Where the fields' values come from: parameters and tables as data of a back-end.

A field is built for one back-end. Every number it reads that a scene can change (radii, twists,
counts, spacings, heights, Lipschitz factors derived from them, ...) is a *parameter*: a scalar
the back-end passes as data (Dr.Jit: an opaque variable, GLSL: a slot of the parameter texture),
so the generated code is the same for any values and only its structure (which features exist)
is code. Per-yarn-type values are rows of a table read by the yarn's type index
(:class:`TypeParams`), so yarn types of one structure share one code path.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import drjit as dr
import numpy as np

from . import glsl


class DrJitBackend:
    """Values of the current Mitsuba variant: opaque scalars and evaluated arrays."""

    kind = "drjit"

    def __init__(self):
        import mitsuba as mi
        self.mi = mi

    def param(self, value: float, name: str = ""):
        return dr.opaque(self.mi.Float, float(value))

    def uparam(self, value: int, name: str = ""):
        return dr.opaque(self.mi.UInt32, int(value) % (1 << 32))

    def table(self, data, kind: str, name: str = "", shape=None) -> "DrJitTable":
        return DrJitTable(self.mi, data, kind)


class DrJitTable:
    TYPES = {"float": ("Float", np.float32), "uint": ("UInt32", np.uint32), "int": ("Int32", np.int32)}

    def __init__(self, mi, data, kind: str):
        tname, dtype = self.TYPES[kind]
        self.mi, self.kind = mi, kind
        self.type = getattr(mi, tname)
        arr = np.ascontiguousarray(np.asarray(data).ravel().astype(dtype))
        if arr.size == 0:
            arr = np.zeros(1, dtype)
        self.size = arr.size
        self.array = self.type(arr)

    def read(self, index, active=True):
        idx = index if isinstance(index, self.mi.UInt32) else self.mi.UInt32(index)
        return dr.gather(self.type, self.array, idx, active)

    def read_row(self, index, stride: int) -> list:
        """The ``stride`` values of row ``index`` (stride a multiple of 4), by packets of four: one
        vector load per lane and packet instead of one gather per value."""
        packet = self.mi.Vector4f
        idx = index if isinstance(index, self.mi.UInt32) else self.mi.UInt32(index)
        out = []
        for k in range(stride // 4):
            v = dr.gather(packet, self.array, idx * (stride // 4) + k)
            out += [self.type(v[c]) for c in range(4)]
        return out


class GlslBackend:
    """Values of a GLSL recorder: slots of its parameter textures and its tables."""

    kind = "glsl"

    def __init__(self, recorder: glsl.Recorder):
        self.rec = recorder

    def param(self, value: float, name: str = ""):
        return self.rec.parameter(value, name)

    def uparam(self, value: int, name: str = ""):
        return self.rec.uparameter(value, name)

    def table(self, data, kind: str, name: str = "", shape=None):
        """``name`` and ``shape`` say what the table holds (tools read them, the code does not)."""
        return self.rec.table(data, kind, name, shape)


class Params:
    """Named scalar parameters: ``p.name`` is the back-end's value (a float, or a uint for the
    names in ``uints``). ``values`` keeps the host numbers (for metadata and bounds)."""

    def __init__(self, backend, values: Mapping[str, float], uints: Sequence[str] = (), scope: str = ""):
        self.values = dict(values)
        for name, v in self.values.items():
            tag = f"{scope}.{name}" if scope else name       # the name tools see (the viewer's controls)
            setattr(self, name, backend.uparam(v, tag) if name in uints else backend.param(v, tag))


#: Up to this many yarn types a layer selects among its types' parameters (plain parameters, a
#: select per type); more types gather a row of a table by the type index, so the code stops
#: growing there. Measured: a select costs one instruction, a gather of one value (8 lanes) about
#: as much as ten; see docs/model.md, "Parameters as data".
SELECT_TYPES = 4


class TypeParams:
    """Per-yarn-type parameters of one layer: ``rows[t]`` maps names to the host numbers of the
    layer's type ``t`` (its position in the layer's type list). With one type the values are plain
    parameters; with up to :data:`SELECT_TYPES`, plain parameters per type chosen by the type index;
    with more, one float table and one uint table hold them row by row and :meth:`at` gathers a row
    by a type index (a back-end uint), inside the function that uses it."""

    def __init__(self, backend, rows: Sequence[Mapping[str, float]], uints: Sequence[str] = (),
                 shared: Sequence[Params] | None = None):
        own = [dict(r) for r in rows]
        # ``shared``: each type's parameters kept elsewhere (the fabric's), read through this view
        self.rows = [r | (shared[t].values if shared else {}) for t, r in enumerate(own)]
        self.names = list(self.rows[0])
        self.uints = [n for n in self.names if n in uints]
        self.floats = [n for n in self.names if n not in uints]
        self.single = len(self.rows) == 1
        self.per_type = None
        if len(self.rows) <= SELECT_TYPES:
            views = [Params(backend, r, uints) for r in own]
            if shared:
                views = [_Merged(v, sh) for v, sh in zip(views, shared)]
            if self.single:
                self.scalars = views[0]
            else:
                self.per_type = views
        else:
            # rows padded to a multiple of four values (packet loads, see DrJitTable.read_row)
            self.fstride, self.ustride = _pad4(len(self.floats)), _pad4(len(self.uints))
            f = np.zeros((len(self.rows), self.fstride))
            u = np.zeros((len(self.rows), self.ustride), np.uint32)
            for t, r in enumerate(self.rows):
                f[t, :len(self.floats)] = [r[n] for n in self.floats]
                u[t, :len(self.uints)] = [int(r[n]) % (1 << 32) for n in self.uints]
            self.ftab = backend.table(f, "float") if self.floats else None
            self.utab = backend.table(u, "uint") if self.uints else None
            # Dr.Jit gathers packets of floats only: the uints also as float bit patterns
            self.ubits = backend.table(u.view(np.float32), "float") \
                if self.uints and hasattr(self.ftab, "read_row") else None

    def at(self, index):
        """The parameters of type ``index`` (ignored with one type)."""
        if self.single:
            return self.scalars
        if self.per_type is not None:
            return _Selected(self.per_type, index)
        return _Row(self, index)

    def host(self, name: str) -> list[float]:
        return [r[name] for r in self.rows]


def _pad4(n: int) -> int:
    return max(4, -(-n // 4) * 4)


class _Row:
    """One type's parameters, read on first use: a whole row by packets where the back-end has
    them (Dr.Jit), else value by value (GLSL texel fetches)."""

    def __init__(self, tp: TypeParams, index):
        self._tp, self._index, self._cache = tp, index, {}

    def _load(self, names, table, stride, bits=False):
        if hasattr(table, "read_row"):
            values = table.read_row(self._index, stride)
            if bits:
                values = [dr.reinterpret_array(table.mi.UInt32, v) for v in values]
            self._cache.update(zip(names, values))

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        cache = self._cache
        if name not in cache:
            tp = self._tp
            if name in tp.floats:
                self._load(tp.floats, tp.ftab, tp.fstride)
                if name not in cache:
                    cache[name] = tp.ftab.read(self._index * tp.fstride + tp.floats.index(name))
            elif name in tp.uints:
                if tp.ubits is not None:
                    self._load(tp.uints, tp.ubits, tp.ustride, bits=True)
                if name not in cache:
                    cache[name] = tp.utab.read(self._index * tp.ustride + tp.uints.index(name))
            else:
                raise AttributeError(f"no yarn-type parameter {name!r}")
        return cache[name]


class _Merged:
    """A layer's own parameters of a type, then the type's shared ones."""

    def __init__(self, own: Params, shared: Params):
        self._own, self._shared = own, shared

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self._own.values:
            return getattr(self._own, name)
        return getattr(self._shared, name)


class _Selected:
    """One type's parameters chosen among a few types' plain parameters by the type index."""

    def __init__(self, per_type, index):
        self._per, self._index, self._cache = per_type, index, {}

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._cache:
            from . import ops
            v = getattr(self._per[-1], name)
            for t in range(len(self._per) - 2, -1, -1):
                v = ops.select(self._index == t, getattr(self._per[t], name), v)
            self._cache[name] = v
        return self._cache[name]
