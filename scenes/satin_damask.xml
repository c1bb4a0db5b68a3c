<?xml version="1.0" encoding="utf-8"?>
<!-- satin_damask.xml: a silk damask, 40 x 40 yarns at 0.35 mm: an 8-end satin (step 3) with warp
     floats on the ground and the same satin inverted (weft floats) in the figure, a lozenge with
     a four-petalled flower. The figure comes from the project's background mask
     masks/damask_lily.png (one pixel per crossing; white = ground = the base weave, black = figure);
     warp and weft differ only slightly in colour, so the figure reads mostly by the direction of
     the floats and their sheen, as in a real damask. technique = damask. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="320"/>
    <default name="resy" value="240"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="0, -16, 19" target="0, 0.4, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="fabric" id="damask">
        <integer name="warp.count" value="40"/>
        <float name="warp.spacing" value="0.35"/>
        <string name="warp.yarns" value="warp_silk"/>
        <integer name="weft.count" value="40"/>
        <float name="weft.spacing" value="0.35"/>
        <string name="weft.yarns" value="weft_silk"/>
        <!-- crimp 0.0875 mm = 1.25 x the default 0.07 mm (the mean of the layers' half-heights: crossing
             yarns then touch at the crossing point but overlap beside it; benchmarks/overlap.py) -->
        <float name="crimp" value="0.0875"/>
        <string name="weave" value="satin(n=8, step=3)"/>
        <string name="technique" value="damask"/>
        <string name="background" value="masks/damask_lily.png"/>

        <float name="warp_silk.radius_width" value="0.17"/>
        <float name="warp_silk.radius_height" value="0.07"/>
        <integer name="warp_silk.fibres" value="9"/>
        <float name="warp_silk.fibre_twist" value="0.3"/>
        <bsdf type="yarn" name="warp_silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.5, 0.05, 0.08"/>
        </bsdf>

        <float name="weft_silk.radius_width" value="0.17"/>
        <float name="weft_silk.radius_height" value="0.07"/>
        <integer name="weft_silk.fibres" value="9"/>
        <float name="weft_silk.fibre_twist" value="0.3"/>
        <bsdf type="yarn" name="weft_silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.6, 0.12, 0.1"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world"><scale value="40"/><translate z="-0.3"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.2, 0.2"/></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.25, 0.28, 0.34"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="6"/><lookat origin="0, 14, 18" target="0, 0, 0" up="0, 0, 1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4.8, 4.5"/></emitter>
    </shape>
</scene>
