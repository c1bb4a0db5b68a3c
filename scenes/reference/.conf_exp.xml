<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "plain_swatch_direct": the "plain_swatch" tabby swatch lit by ONE point
     light plus a constant ambient environment, direct lighting only (fabric_path max_depth = 2),
     the configuration a real-time SDF shader reproduces: yarn-on-yarn and yarn-on-board shadows
     from the point light, ambient light with its own occlusion (sampled by the path tracer).
     Units: mm. -->
<!-- Reference scene "plain_swatch_direct_wide": this scene at 16:9 (320 x 180), the aspect of a real-time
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
        <rgb name="intensity" value="200, 187, 167"/>
    </emitter>
</scene>
