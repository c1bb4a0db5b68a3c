"""``<shape type="fabric">``: parse the XML parameters into a :class:`FabricDescription`
(:func:`mitsuba_fabric.model.params.parse_fabric`) and return a native ``cube`` proxy bounding it
(Mitsuba 3.9.1 cannot subclass ``mi.Shape`` from Python). The ``fabric_path`` integrator finds the
fabric behind the proxy in :mod:`mitsuba_fabric.tracing.registry` and sphere-traces it.
The parameter table is in :func:`create_fabric`'s docstring (rendered into docs/scene_reference.md).
"""
from __future__ import annotations

import numpy as np

from ..model.errors import FabricError
from ..model.params import parse_fabric
from ..tracing.registry import FabricInstance, register
from .create import create_plugin
from .fabric_params import FabricEdit, proxy_bsdf_class


def canonical_values(props) -> dict:
    """Mitsuba Properties -> plain dict with dotted keys (``to_world`` as a 4x4 matrix).
    ``mi.load_dict`` forbids '.' in keys, so ``warp__count`` is accepted as a spelling of
    ``warp.count`` (first ``__`` only)."""
    values = {}
    for k in props.keys():
        canon = k if "." in k or "__" not in k else k.replace("__", ".", 1)
        if canon in values:
            raise FabricError(f"fabric: parameter '{canon}' given twice")
        values[canon] = props.get(k)
    if "to_world" in values:
        values["to_world"] = np.array(values["to_world"].matrix, dtype=np.float64)
    return values


def _default_fibre_bsdf():
    return create_plugin("diffuse", reflectance={"type": "uniform", "value": 0.5})


def _default_cover_bsdf():
    return create_plugin("roughconductor", material="Au", distribution="ggx", alpha=0.15)


def create_fabric(props):
    """``register_shape`` factory of ``<shape type="fabric">``: returns the proxy cube and records
    the fabric instance.

    The fabric frame: warp end j runs along +y at x = (j + 1/2) ``warp.spacing`` - X/2, weft pick i
    runs along +x at y = (i + 1/2) ``weft.spacing`` - Y/2; the fabric is centred on the origin in the
    z = 0 plane and seen from +z (the face). The shape is a native ``cube`` proxy bounding the
    fabric; ``fabric_path`` sphere-traces the yarns inside it (Mitsuba 3.9.1 cannot subclass
    ``mi.Shape`` in Python). Any number of fabrics may appear in a scene, each with its own
    ``to_world``; their bounding boxes must not overlap. Relative file names (weave files, masks)
    resolve against the scene file. Every yarn type named in ``warp.yarns``, ``weft.yarns`` or
    ``zones`` is described by parameters prefixed with its name (``<y>.radius_width``, ...).

    .. pluginparameters::

     * - warp.count, weft.count
       - |int|
       - [1, 2^24]
       - required
       - number of warp ends / weft picks
     * - warp.spacing, weft.spacing
       - |float|
       - mm, > 0
       - (one of spacing / density)
       - distance between neighbouring yarn centres
     * - warp.density, weft.density
       - |float|
       - yarns/cm, > 0
       - (one of spacing / density)
       - alternative to ``spacing`` (exactly one of the two)
     * - warp.yarns, weft.yarns
       - |string|
       - yarn-type names
       - required
       - repeating sequence (warping plan / weft order), e.g. ``"silk silk gilt"``
     * - warp.visible, weft.visible
       - |bool|
       -
       - true
       - hide a layer (exploded views); a hidden layer generates no code
     * - warp.crimp, weft.crimp
       - |float|
       - mm, >= 0
       - ``crimp``
       - crimp amplitude of that layer: its centre line is +-crimp from the layer plane at a crossing
     * - warp.compression, weft.compression
       - |float|
       - [0, 1)
       - ``compression``
       - flattening of that layer at interlacing points
     * - warp.z_offset, weft.z_offset
       - |float|
       - mm, any
       - 0
       - rigid z displacement of the layer after the interlacing is computed (exploded views)
     * - weave
       - |string|
       - name, matrix text or file
       - ``plain``
       - weave unit: ``"satin(n=8, step=3)"``, ``"1 0; 0 1"``, ``draft.wif``, ``unit.png``
     * - weave_convention
       - |string|
       - ``point_paper``, ``virtual_loom``
       - ``point_paper``
       - colour meaning of weave *images* (also ``figure_weave``, ``binding.weave``): point paper = black is warp over; Virtual Loom = white is warp over
     * - weave_threshold
       - |int|
       - [0, 254]
       - none
       - grey weave images: light when grey > threshold (without it, only pure black/white pixels are accepted)
     * - crimp
       - |float|
       - mm, >= 0
       - (R2_warp + R2_weft) / 2
       - centre-line offset of a yarn above/below the layer plane at a crossing; the default (the
         real-time viewers' rule) lets crossing sections touch at the crossing point and overlap
         beside it, about 1.25 x keeps them apart (see docs/weaves_and_techniques.md, "Yarn
         interpenetration")
     * - compression
       - |float|
       - [0, 1)
       - 0
       - flattening of both layers at interlacing points (the yarn section is flattened to 1 - c of its height there, fading out as cos^2 half-way to the next crossing)
     * - gap
       - |float|
       - mm, >= 0
       - 0
       - extra separation between the warp (+gap/2) and weft (-gap/2) layers
     * - to_world
       - |transform|
       - invertible
       - identity
       - fabric frame (mm) -> world
     * - section
       - |string|
       - x=c, x<=c, x>=c (or y, z); c in mm
       - none
       - section view: keep the fabric on that side of the plane (x=c is x<=c); the cut faces show the yarns they cut, with their yarn_index and component
     * - clip.point, clip.normal
       - |point|, |vector| or "a, b, c"
       - mm; normal non-zero
       - none
       - section view by any plane: the side the normal points to is removed (not with section)
     * - <y>.radius
       - |float|
       - mm, > 0
       - --
       - circular section (sets R1 = R2)
     * - <y>.radius_width
       - |float|
       - mm, > 0
       - --
       - R1: half-width in the cloth plane (required unless ``radius``)
     * - <y>.radius_height
       - |float|
       - mm, > 0
       - R1
       - R2: half-height perpendicular to the cloth (compression)
     * - <y>.plies
       - |int|
       - [1, 64]
       - 1
       - plies twisted into the yarn; 1 = no ply level (not generated)
     * - <y>.ply_twist
       - |float|
       - turns/mm, S > 0, [-1e4, 1e4]
       - 0
       - twist of the plies about the yarn axis (needs plies >= 2)
     * - <y>.ply_radius
       - |float|
       - mm, (0, R1]
       - touching ring
       - radius of each ply (needs plies >= 2)
     * - <y>.fibres
       - |int|
       - [1, 1024]
       - 1
       - fibres per ply, on a ring (polar repetition); 1 = solid ply
     * - <y>.fibre_twist
       - |float|
       - turns/mm, S > 0, [-1e4, 1e4]
       - 0
       - twist of the fibres about the ply axis
     * - <y>.fibre_radius
       - |float|
       - mm, (0, ply radius]
       - touching ring
       - radius of each fibre
     * - <y>.cover_bandwidth
       - |float|
       - [0, 1]
       - 0
       - metal strip: share of the surface covered (0 none: no code; 1 closed tube hiding the core)
     * - <y>.cover_twist
       - |float|
       - turns/mm, S > 0, [-1e4, 1e4]
       - 0
       - winding of the strip around the core
     * - <y>.cover_thickness
       - |float|
       - mm, (0, R1]
       - R1 / 8
       - strip thickness; the strip lies on the core (centre radius R1 + t/2); needs a cover
     * - <y>.bsdf
       - |bsdf|
       - ``<bsdf name="y.bsdf">``
       - diffuse 0.5
       - BSDF of the fibres (any Mitsuba BSDF or ``yarn``)
     * - <y>.cover_bsdf
       - |bsdf|
       - ``<bsdf name="y.cover_bsdf">``
       - rough gold
       - BSDF of the strip (e.g. ``metal_cover``); needs a cover
     * - technique
       - |string|
       - ``none``, ``damask`` (alias ``damasse``), ``espolin``, ``lampas``, ``damasse_metallic``, ``freestyle``
       - ``none``
       - the weaving technique; sets what is required and the defaults of the zone options (table below)
     * - background
       - |string|
       - mask image
       - --
       - damask background mask: inside (white) the base ``weave``, outside (black, the figure) its inverse
     * - figure_weave
       - |string|
       - like ``weave``
       - inverse of ``weave``
       - the weave of the figure (damasse with two weaves); needs ``background``
     * - mask_fit
       - |string|
       - ``exact``, ``nearest``, ``tile``
       - ``exact``
       - how masks meet the yarn counts
     * - zones
       - |string|
       - yarn-type names
       - --
       - the pictorial zones, in stacking order (a later zone is on top where zones overlap); each zone is also the yarn type of its supplementary weft (``<zone>.radius_width``, ``<zone>.bsdf``, ...)
     * - <zone>.mask
       - |string|
       - mask image
       - required (except ``damasse_metallic``: the figure)
       - the zone's mask
     * - zones.runs
       - |string|
       - ``brocaded``, ``continuous``
       - by technique
       - brocaded: on each pick a zone's weft runs only from the zone's first to its last crossing; continuous: selvage to selvage
     * - zones.binding
       - |string|
       - ``none``, ``diagonal``, ``binding_warp``
       - by technique
       - how supplementary wefts are tied: not at all, by main ends on a diagonal, or by a separate binding warp (``binding.*``)
     * - zones.tie_faces
       - |string|
       - ``face``, ``both``
       - by technique
       - tie only where the weft is on the face, or also where it is on the back
     * - zones.binding_step
       - |int|
       - >= 2
       - 6
       - diagonal: one tie every ``step`` ends ...
     * - zones.binding_shift
       - |int|
       - any
       - 2
       - ... moving ``shift`` ends per pick
     * - zones.binding_offset
       - |int|
       - any
       - 0
       - diagonal: ties where (j - offset - shift i) mod step = 0
     * - zones.margin
       - |int|
       - >= 0
       - 0
       - brocaded runs widened by this many ends on each side
     * - zones.min_length
       - |int|
       - >= 1
       - 1
       - brocaded runs shorter than this (in crossings) are dropped
     * - zones.split_components
       - |bool|
       -
       - false
       - every 8-connected motif of a zone gets its own weft (as Virtual Loom's one spool per motif)
     * - zones.pick_position
       - |string|
       - shared, between
       - by technique (lampas: between, else shared)
       - shared: a supplementary weft lies on its row's ground pick line; between: each slot's weft on its own pick between the row's ground pick and the next, placed against the ends it crosses (docs/weaves_and_techniques.md, Structure and sections)
     * - zones.visible
       - |bool|
       -
       - true
       - hide every supplementary weft (exploded views); hidden = no code
     * - zones.z_offset
       - |float|
       - mm, any
       - 0
       - rigid z displacement of the supplementary wefts
     * - binding.yarns
       - |string|
       - yarn-type names
       - required with ``zones.binding = binding_warp``
       - the binding warp (lampas): its repeating sequence of yarn types; it interlaces with the supplementary wefts only (docs/weaves_and_techniques.md, Structure and sections); needs ``zones.pick_position = between``
     * - binding.ratio
       - |int|
       - [2, 64]
       - 4
       - main ends per binding end; the binding ends are ``ratio`` x ``warp.spacing`` apart
     * - binding.offset
       - |int|
       - [0, ratio - 1]
       - 0
       - binding end b lies half way between main ends b ratio + offset and b ratio + offset + 1
     * - binding.weave
       - |string|
       - like ``weave``
       - ``tabby``
       - the binding weave (rows = picks, columns = binding ends; 1 = binding end over the supplementary wefts of that row)
     * - binding.visible
       - |bool|
       -
       - true
       - hide the binding warp (exploded views); hidden = no code
     * - binding.z_offset
       - |float|
       - mm, any
       - 0
       - rigid z displacement of the binding warp

    Constraints checked at load time: each layer's widest yarn (R1 + cover) must be narrower than
    twice its spacing; a binding end and a main end (half-widths) must fit in half a warp spacing
    (the binding ends lie between the main ends); ``ply_twist`` / ``ply_radius`` need ``plies >= 2``; ``cover_thickness`` /
    ``cover_bsdf`` need a cover. ``mi.load_dict`` forbids '.' in keys, so ``warp__count`` is
    accepted as a spelling of ``warp.count``.

    Defaults of the zone options per technique:

    | technique | background | zones | runs | binding | tie_faces |
    |---|---|---|---|---|---|
    | ``none`` | not allowed | not allowed | | | |
    | ``damask`` | required | not allowed | | | |
    | ``espolin`` | optional (espolin on a damask ground) | required | brocaded | diagonal | face |
    | ``lampas`` | optional | required (and ``binding.yarns``) | continuous | binding_warp | both |
    | ``damasse_metallic`` | required | required (mask defaults to the figure) | continuous | diagonal | both |
    | ``freestyle`` | optional | optional | brocaded | none | face |

    Yarn indices (AOV ``yarn_index``): warp end j -> j, weft pick i -> n_ends + i, the supplementary
    weft of zone k (0-based, in ``zones`` order; with ``split_components`` per motif) on pick i ->
    n_ends + n_picks (1 + k) + i, binding end b -> n_ends + n_picks (1 + n_zones) + b. At most 2^24
    indices in all (float32 AOV), at most 63 zones.
    """
    import mitsuba as mi

    # files are resolved against the scene's folder while it loads; an edit re-parses later
    resolved: dict = {}

    def resolve(name):
        if name not in resolved:
            resolved[name] = str(mi.file_resolver().resolve(name))
        return resolved[name]

    defaults: dict = {}

    def default_bsdf(type_name, part):
        if (type_name, part) not in defaults:
            defaults[type_name, part] = _default_fibre_bsdf() if part == "fibre" else _default_cover_bsdf()
        return defaults[type_name, part]

    values = canonical_values(props)
    desc, fibre_bsdfs, cover_bsdfs, matrix = parse_fabric(
        values, resolve=resolve, is_bsdf=lambda obj: isinstance(obj, mi.BSDF))
    to_world = mi.ScalarTransform4f(mi.ScalarMatrix4f(matrix))
    fb = [fibre_bsdfs.get(t.name) or default_bsdf(t.name, "fibre") for t in desc.yarn_types]
    cb = [(cover_bsdfs.get(t.name) or default_bsdf(t.name, "cover")) if t.has_cover else None
          for t in desc.yarn_types]
    inst = FabricInstance(desc, fb, cb, to_world)
    inst.edited()
    hx, hy, hz = inst.box_half_extents
    parameters = proxy_bsdf_class()(mi.Properties("fabric_parameters"))
    cube = create_plugin("cube", to_world=to_world @ mi.ScalarTransform4f().scale([hx, hy, hz]),
                         bsdf=parameters)
    if props.id():
        cube.set_id(props.id())
    inst.proxy = cube
    inst.remember_proxy_box()
    # the proxy's BSDF owns the edit state, the instance holds the proxy: the state refers to the
    # instance weakly (a strong reference would be a cycle through C++ that nothing collects)
    parameters.attach(FabricEdit(inst, values, resolve, default_bsdf), props.id() or "fabric")
    register(inst)
    return cube
