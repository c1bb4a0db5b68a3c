<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "yarn_closeup_direct": the "yarn_closeup" geometry, camera and BSDF, lit
     the way a real-time port can match it exactly: ONE point light plus a constant ambient
     environment, direct lighting only (fabric_path max_depth = 2: emission seen by the camera plus
     one bounce with next-event estimation and MIS against BSDF sampling; no interreflection).
     Shadows of fibres on fibres are included (they are direct lighting). Units: mm. -->
<!-- Reference scene "yarn_closeup_direct_wide": this scene at 16:9 (320 x 180), the aspect of a real-time
     port's 1280 x 720 frame, which compare box-downsamples 4x onto it; same camera and horizontal
     field of view, so the view is the 4:3 one cut at the top and bottom. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="128"/>
    <default name="resy" value="96"/>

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

    <emitter type="constant">
        <rgb name="radiance" value="0.3, 0.34, 0.42"/>
    </emitter>

    <emitter type="point">
        <point name="position" x="5" y="-1" z="3"/>
        <rgb name="intensity" value="45, 42, 39"/>
    </emitter>
</scene>
