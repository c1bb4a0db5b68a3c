<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "satin_damask_direct": the "satin_damask" damask lit by ONE directional
     light (sun-like, from behind the fabric at 40 degrees elevation, so the float direction
     decides the sheen) plus a constant ambient environment, direct lighting only (fabric_path
     max_depth = 2). The weave unit is the same damask(satin(n=5), diamond) matrix. Units: mm. -->
<!-- Reference scene "satin_damask_direct_wide": this scene at 16:9 (320 x 180), the aspect of a real-time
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
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, -15, 20" target="0, 0.3, 0" up="0, 0, 1"/>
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

    <shape type="fabric" id="damask">
        <integer name="warp.count" value="40"/>
        <float name="warp.spacing" value="0.3"/>
        <string name="warp.yarns" value="warp_silk"/>
        <integer name="weft.count" value="40"/>
        <float name="weft.spacing" value="0.3"/>
        <string name="weft.yarns" value="weft_silk"/>
        <!-- crimp 0.075 mm = 1.25 x the default 0.06 mm (the mean of the layers' half-heights: crossing
             yarns then touch at the crossing point but overlap beside it; benchmarks/overlap.py) -->
        <float name="crimp" value="0.075"/>
        <string name="weave" value="11101111011110111101;
                                    10111101111011110111;
                                    11110111101111011110;
                                    11011110111101111011;
                                    01111011101111101111;
                                    11101111100010111101;
                                    10111100000101110111;
                                    11110100010000011110;
                                    11011001000010011011;
                                    01110100001000011111;
                                    11100000100001001101;
                                    10111010000100010111;
                                    11110100010000011110;
                                    11011111000011111011;
                                    01111011001011101111;
                                    11101111000110111101;
                                    10111101111011110111;
                                    11110111101111011110;
                                    11011110111101111011;
                                    01111011110111101111"/>

        <float name="warp_silk.radius_width" value="0.14"/>
        <float name="warp_silk.radius_height" value="0.06"/>
        <integer name="warp_silk.fibres" value="7"/>
        <float name="warp_silk.fibre_twist" value="0.3"/>
        <bsdf type="yarn" name="warp_silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.12, 0.25, 0.1"/>
        </bsdf>

        <float name="weft_silk.radius_width" value="0.14"/>
        <float name="weft_silk.radius_height" value="0.06"/>
        <integer name="weft_silk.fibres" value="7"/>
        <float name="weft_silk.fibre_twist" value="0.3"/>
        <bsdf type="yarn" name="weft_silk.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.5, 0.38, 0.1"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="40"/>
            <translate z="-0.2"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.2, 0.2, 0.2"/>
        </bsdf>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.25, 0.28, 0.34"/>
    </emitter>

    <emitter type="directional">
        <vector name="direction" x="0" y="-0.77" z="-0.64"/>
        <rgb name="irradiance" value="1.4, 1.34, 1.25"/>
    </emitter>
</scene>
