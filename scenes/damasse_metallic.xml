<?xml version="1.0" encoding="utf-8"?>
<!-- damasse_metallic.xml: a damassé with a metallic weft, 40 x 40 passes at 0.35 mm. The ground is a
     silk damask (5-end satin, inverted in the figure of masks/damask_lily.png); a continuous
     ("lancé") silver-gilt weft follows every ground pick on its own pick, half a pick spacing later
     (zones.pick_position = between), floating on the face in the figure and on the back in the
     ground, bound on both faces by a binding end every 6 ends (ties moving 2 ends per pick). The
     fine ground weft and the gilt weft fit side by side on their picks (0.075 + 0.085 mm half-widths,
     cover included, within 0.175 mm). Its zone has no mask of its own: with technique =
     damasse_metallic the zone's mask defaults to the figure (outside the background). Units: mm. -->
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

    <shape type="fabric" id="damasse">
        <integer name="warp.count" value="40"/>
        <float name="warp.spacing" value="0.35"/>
        <string name="warp.yarns" value="silk"/>
        <integer name="weft.count" value="40"/>
        <float name="weft.spacing" value="0.35"/>
        <string name="weft.yarns" value="silk_weft"/>
        <string name="weave" value="satin(n=5)"/>
        <string name="technique" value="damasse_metallic"/>
        <string name="background" value="masks/damask_lily.png"/>
        <string name="zones" value="gilt"/>
        <string name="zones.pick_position" value="between"/>

        <float name="silk.radius_width" value="0.16"/>
        <float name="silk.radius_height" value="0.07"/>
        <integer name="silk.fibres" value="9"/>
        <float name="silk.fibre_twist" value="0.3"/>
        <bsdf type="yarn" name="silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.1, 0.25, 0.2"/>
        </bsdf>

        <float name="silk_weft.radius_width" value="0.075"/>
        <float name="silk_weft.radius_height" value="0.06"/>
        <integer name="silk_weft.fibres" value="7"/>
        <float name="silk_weft.fibre_twist" value="0.3"/>
        <bsdf type="yarn" name="silk_weft.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.1, 0.25, 0.2"/>
        </bsdf>

        <float name="gilt.radius_width" value="0.07"/>
        <float name="gilt.radius_height" value="0.06"/>
        <integer name="gilt.fibres" value="5"/>
        <float name="gilt.cover_bandwidth" value="0.9"/>
        <float name="gilt.cover_twist" value="3.5"/>
        <float name="gilt.cover_thickness" value="0.015"/>
        <bsdf type="yarn" name="gilt.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.7, 0.55, 0.25"/>
        </bsdf>
        <bsdf type="metal_cover" name="gilt.cover_bsdf">
            <string name="material" value="gilt_silver"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world"><scale value="40"/><translate z="-0.5"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.2, 0.2"/></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.25, 0.28, 0.34"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="6"/><lookat origin="0, 14, 18" target="0, 0, 0" up="0, 0, 1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4.8, 4.5"/></emitter>
    </shape>
</scene>
