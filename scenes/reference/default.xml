<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "default": scenes/default.xml unchanged except for the box reconstruction filter
     (pixels independent, as the multi-scale Z-test of the oracle requires), mask paths relative
     to this folder and the reference resolution. -->
<!-- Default scene: close-up of a small tabby (plain-weave) swatch of twisted two-ply silk with
     every fourth weft a gilt metallic thread (silk core wrapped by a flat gold strip), lit by a sky
     environment and a rectangular area light, path traced. Units: millimetres. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="128"/>
    <default name="resy" value="96"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="0, -7.5, 7.5" target="0, 0, 0" up="0, 0, 1"/>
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
        <integer name="warp.count" value="12"/>
        <float name="warp.spacing" value="0.5"/>
        <string name="warp.yarns" value="silk"/>
        <integer name="weft.count" value="12"/>
        <float name="weft.spacing" value="0.5"/>
        <string name="weft.yarns" value="silk_weft silk_weft silk_weft gilt"/>
        <!-- crimp 0.1575 mm = 1.25 x the default 0.126 mm (the mean of the layers' half-heights: crossing
             yarns then touch at the crossing point but overlap beside it; benchmarks/overlap.py) -->
        <float name="crimp" value="0.1575"/>
        <string name="weave" value="plain"/>

        <float name="silk.radius_width" value="0.22"/>
        <float name="silk.radius_height" value="0.12"/>
        <integer name="silk.plies" value="2"/>
        <float name="silk.ply_twist" value="0.8"/>
        <integer name="silk.fibres" value="9"/>
        <float name="silk.fibre_twist" value="-1.5"/>
        <bsdf type="yarn" name="silk.bsdf">
            <string name="preset" value="silk"/>
            <string name="reflectance" value="#9b0c2b"/>   <!-- crimson silk (sRGB) -->
        </bsdf>

        <float name="silk_weft.radius_width" value="0.22"/>
        <float name="silk_weft.radius_height" value="0.12"/>
        <integer name="silk_weft.plies" value="2"/>
        <float name="silk_weft.ply_twist" value="-0.8"/>
        <integer name="silk_weft.fibres" value="9"/>
        <float name="silk_weft.fibre_twist" value="1.5"/>
        <bsdf type="yarn" name="silk_weft.bsdf">
            <string name="preset" value="silk"/>
            <string name="reflectance" value="#c8a050"/>   <!-- straw-gold silk (sRGB) -->
        </bsdf>

        <float name="gilt.radius_width" value="0.2"/>
        <float name="gilt.radius_height" value="0.12"/>
        <integer name="gilt.fibres" value="7"/>
        <float name="gilt.fibre_twist" value="1.0"/>
        <float name="gilt.cover_bandwidth" value="0.8"/>
        <float name="gilt.cover_twist" value="2.0"/>
        <float name="gilt.cover_thickness" value="0.02"/>
        <bsdf type="yarn" name="gilt.bsdf">              <!-- yellow silk core -->
            <string name="preset" value="silk"/>
            <string name="reflectance" value="#d8b060"/>
        </bsdf>
        <bsdf type="metal_cover" name="gilt.cover_bsdf">  <!-- silver-gilt strip -->
            <string name="material" value="gilt_silver"/>
            <float name="roughness_along" value="0.06"/>
            <float name="roughness_across" value="0.18"/>
        </bsdf>
    </shape>

    <!-- a plain board under the swatch -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="20"/>
            <translate z="-0.4"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.25, 0.25, 0.28"/>
        </bsdf>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.35, 0.4, 0.5"/>
    </emitter>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <lookat origin="6, -4, 12" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="6, 5.6, 5"/>
        </emitter>
    </shape>
</scene>
