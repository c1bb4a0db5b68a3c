<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "conformance_swatch_point": a port conformance scene. A plain-weave silk swatch over a grey board, one point light
     (hard shadows of the yarns on the board and on each other), no ambient light, direct lighting only
     (fabric_path max_depth = 2), box pixel filter, 16:9. Everything here a real-time port draws exactly.
     Lit so that the brightest 1 % of the pixels exceed 1 (clipped highlights show). Judged by
     mitsuba-fabric conformance. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="192"/>
    <default name="resy" value="108"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="2"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="2, -8.5, 10" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="fabric" id="swatch">
        <integer name="warp.count" value="10"/>
        <float name="warp.spacing" value="0.5"/>
        <string name="warp.yarns" value="warp_silk"/>
        <integer name="weft.count" value="10"/>
        <float name="weft.spacing" value="0.5"/>
        <string name="weft.yarns" value="weft_silk"/>
        <!-- crimp 0.15 mm = 1.25 x the default 0.12 mm (the mean of the layers' half-heights: crossing
             yarns then touch at the crossing point but overlap beside it; benchmarks/overlap.py) -->
        <float name="crimp" value="0.15"/>
        <string name="weave" value="plain"/>

        <float name="warp_silk.radius_width" value="0.22"/>
        <float name="warp_silk.radius_height" value="0.12"/>
        <integer name="warp_silk.plies" value="2"/>
        <float name="warp_silk.ply_twist" value="0.8"/>
        <integer name="warp_silk.fibres" value="9"/>
        <float name="warp_silk.fibre_twist" value="-1.5"/>
        <bsdf type="yarn" name="warp_silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.5, 0.05, 0.06"/>
        </bsdf>

        <float name="weft_silk.radius_width" value="0.22"/>
        <float name="weft_silk.radius_height" value="0.12"/>
        <integer name="weft_silk.plies" value="2"/>
        <float name="weft_silk.ply_twist" value="0.8"/>
        <integer name="weft_silk.fibres" value="9"/>
        <float name="weft_silk.fibre_twist" value="-1.5"/>
        <bsdf type="yarn" name="weft_silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.6, 0.45, 0.12"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="20"/>
            <translate z="-0.3"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.22, 0.22, 0.25"/>
        </bsdf>
    </shape>

    <emitter type="point">
        <point name="position" x="6" y="-4" z="12"/>
        <rgb name="intensity" value="1350, 1260, 1125"/>
    </emitter>
</scene>
