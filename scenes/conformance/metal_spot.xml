<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "conformance_metal_spot": a port conformance scene. A gilt metal thread (metal_cover strip over a silk core) lit by
     one spot light (its cone edge crosses the view), no ambient light, direct lighting only (fabric_path
     max_depth = 2), box pixel filter, 16:9. Lit so that the brightest 1 % of the pixels exceed 1 (clipped highlights show). Judged by
     mitsuba-fabric conformance. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="192"/>
    <default name="resy" value="108"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="2"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="26"/>
        <transform name="to_world">
            <lookat origin="1.2, -1.4, 2.4" target="0, 0, 0" up="0, 1, 0"/>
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

    <shape type="fabric" id="thread">
        <integer name="warp.count" value="1"/>
        <float name="warp.spacing" value="0.6"/>
        <string name="warp.yarns" value="gilt"/>
        <integer name="weft.count" value="1"/>
        <float name="weft.spacing" value="4.0"/>
        <string name="weft.yarns" value="gilt"/>
        <boolean name="weft.visible" value="false"/>
        <float name="crimp" value="0"/>

        <float name="gilt.radius_width" value="0.2"/>
        <float name="gilt.radius_height" value="0.2"/>
        <integer name="gilt.fibres" value="7"/>
        <float name="gilt.fibre_twist" value="1.0"/>
        <float name="gilt.cover_bandwidth" value="0.7"/>
        <float name="gilt.cover_twist" value="2.5"/>
        <float name="gilt.cover_thickness" value="0.025"/>
        <bsdf type="yarn" name="gilt.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.6, 0.45, 0.15"/>
        </bsdf>
        <bsdf type="metal_cover" name="gilt.cover_bsdf">
            <string name="material" value="gold"/>
            <float name="roughness_along" value="0.06"/>
            <float name="roughness_across" value="0.2"/>
        </bsdf>
    </shape>

    <!-- dark velvet-like board behind the thread -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="10"/>
            <translate z="-0.5"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.08, 0.1, 0.16"/>
        </bsdf>
    </shape>

    <emitter type="spot">
        <transform name="to_world">
            <lookat origin="-4, -2, 6" target="0.3, 0, 0" up="0, 0, 1"/>
        </transform>
        <rgb name="intensity" value="300, 285, 270"/>
        <float name="cutoff_angle" value="14"/>
        <float name="beam_width" value="9"/>
    </emitter>
</scene>
