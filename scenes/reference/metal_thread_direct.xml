<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "metal_thread_direct": the "metal_thread" gilt thread lit by ONE point light
     plus a constant ambient environment, direct lighting only (fabric_path max_depth = 2): the
     gold strip's highlight from a delta light is noise-free apart from pixel coverage, so a
     real-time port of the cover geometry and of `metal_cover` can be checked tightly. The dark
     board is kept (it receives the thread's shadow). Units: mm. -->
<!-- Reference scene "metal_thread_direct_wide": this scene at 16:9 (320 x 180), the aspect of a real-time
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

    <emitter type="constant">
        <rgb name="radiance" value="0.25, 0.27, 0.32"/>
    </emitter>

    <emitter type="point">
        <point name="position" x="-4" y="-2" z="6"/>
        <rgb name="intensity" value="40, 38, 36"/>
    </emitter>
</scene>
