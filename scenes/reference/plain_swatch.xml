<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "plain_swatch": a small tabby (plain-weave) swatch, 10 x 10 yarns at 0.5 mm,
     seen at yarn scale (about 50 um per pixel): 2-ply silk (plies S 0.8 turns/mm, 9 fibres Z per
     ply), red warp, yellow weft, elliptic sections R1 0.22 / R2 0.12 mm, default crimp. Exercises:
     the weave layout (over/under at every crossing), crimp (half-cosine centre lines, sheared
     field), yarn ends cut at the fabric edge, shadows of yarns on yarns and on the board, the
     `yarn` BSDF; path traced (max_depth 6) with a constant environment and a rectangular light.
     Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="128"/>
    <default name="resy" value="96"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="6"/>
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

    <emitter type="constant">
        <rgb name="radiance" value="0.3, 0.34, 0.42"/>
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
