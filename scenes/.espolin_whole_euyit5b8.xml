<?xml version="1.0" encoding="utf-8"?>
<!-- espolin.xml: an espolín (brocaded silk, as the 18th-century Valencian ones), 48 x 36 yarns at
     0.4 mm: a crimson taffeta (tabby) ground with a flower brocaded in three pictorial zones, each
     with its own discontinuous supplementary weft and yarn type: pink silk petals (a ring with a
     hole: the weft passes on the back under the centre), two green leaves on the same picks (one
     weft runs from the first leaf to the second, floating on the back between them), and a gilt
     heart (silk core wound with a silver-gilt strip). On each pick a zone's weft runs only between
     the zone's first and last crossing of that pick, floats on the face inside the zone and is tied
     by a binding warp end every 6 ends, the ties moving 2 ends per pick (zones.binding_*).
     The masks are the project's own (masks/espolin_*.png, drawn by masks/make_masks.py).
     technique = espolin. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="320"/>
    <default name="resy" value="240"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0, -2293.8, 4587.5" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="fabric" id="espolin">
        <integer name="warp.count" value="8192"/>
        <float name="warp.spacing" value="0.4"/>
        <string name="warp.yarns" value="ground"/>
        <integer name="weft.count" value="5346"/>
        <float name="weft.spacing" value="0.4"/>
        <string name="weft.yarns" value="ground"/>
        <string name="weave" value="tabby"/>

        <string name="mask_fit" value="nearest"/>
        <string name="technique" value="espolin"/>
        <string name="zones" value="petals leaves heart"/>
        <string name="petals.mask" value="masks/espolin_petals.png"/>
        <string name="leaves.mask" value="masks/espolin_leaves.png"/>
        <string name="heart.mask" value="masks/espolin_heart.png"/>
        <integer name="zones.binding_step" value="6"/>
        <integer name="zones.binding_shift" value="2"/>

        <float name="ground.radius_width" value="0.17"/>
        <float name="ground.radius_height" value="0.1"/>
        <integer name="ground.fibres" value="7"/>
        <float name="ground.fibre_twist" value="0.6"/>
        <bsdf type="yarn" name="ground.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.45, 0.03, 0.07"/>
        </bsdf>

        <float name="petals.radius_width" value="0.2"/>
        <float name="petals.radius_height" value="0.08"/>
        <integer name="petals.fibres" value="9"/>
        <float name="petals.fibre_twist" value="0.2"/>
        <bsdf type="yarn" name="petals.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.8, 0.42, 0.45"/>
        </bsdf>

        <float name="leaves.radius_width" value="0.2"/>
        <float name="leaves.radius_height" value="0.08"/>
        <integer name="leaves.fibres" value="9"/>
        <float name="leaves.fibre_twist" value="0.2"/>
        <bsdf type="yarn" name="leaves.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.15, 0.38, 0.12"/>
        </bsdf>

        <float name="heart.radius_width" value="0.17"/>
        <float name="heart.radius_height" value="0.1"/>
        <integer name="heart.fibres" value="5"/>
        <float name="heart.cover_bandwidth" value="0.85"/>
        <float name="heart.cover_twist" value="3.0"/>
        <float name="heart.cover_thickness" value="0.02"/>
        <bsdf type="yarn" name="heart.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.7, 0.55, 0.25"/>
        </bsdf>
        <bsdf type="metal_cover" name="heart.cover_bsdf">
            <string name="material" value="gilt_silver"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world"><scale value="40"/><translate z="-0.4"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.2, 0.2"/></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.3, 0.32, 0.38"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="6"/><lookat origin="0, -2293.8, 4587.5" target="0, 0, 0" up="0, 0, 1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4.8, 4.5"/></emitter>
    </shape>
</scene>
