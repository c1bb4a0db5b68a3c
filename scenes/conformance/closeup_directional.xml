<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "conformance_closeup_directional": a port conformance scene. A close-up of plied silk yarns with their fibres,
     one directional light at a low angle (long shadows), no ambient light, direct lighting only
     (fabric_path max_depth = 2), box pixel filter, 16:9. Lit so that the brightest 1 % of the pixels exceed 1 (clipped highlights show). Judged by
     mitsuba-fabric conformance. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="192"/>
    <default name="resy" value="108"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="2"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="24"/>
        <transform name="to_world">
            <lookat origin="0.4, -1.9, 2.6" target="0, 0, 0" up="0, 1, 0"/>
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

    <shape type="fabric" id="yarn">
        <integer name="warp.count" value="1"/>
        <float name="warp.spacing" value="0.6"/>
        <string name="warp.yarns" value="silk"/>
        <integer name="weft.count" value="1"/>
        <float name="weft.spacing" value="4.0"/>
        <string name="weft.yarns" value="silk"/>
        <boolean name="weft.visible" value="false"/>
        <float name="crimp" value="0"/>

        <float name="silk.radius_width" value="0.25"/>
        <float name="silk.radius_height" value="0.2"/>
        <integer name="silk.plies" value="3"/>
        <float name="silk.ply_twist" value="0.6"/>
        <integer name="silk.fibres" value="12"/>
        <float name="silk.fibre_twist" value="-1.2"/>
        <bsdf type="yarn" name="silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.55, 0.12, 0.08"/>
        </bsdf>
    </shape>

    <emitter type="directional">
        <vector name="direction" x="-0.8" y="0.25" z="-0.55"/>
        <rgb name="irradiance" value="6.6, 6.2, 5.85"/>
    </emitter>
</scene>
