<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "large_fabric": a large fabric seen whole, 300 x 200 yarns at 0.4 mm
     (120 mm x 80 mm), a 2/1 Z twill with a striped warp (3 colours, repeat of 12 ends) and a
     plain weft, seen from 190 mm: a pixel covers about 2.5 yarns, far coarser than a fibre.
     Exercises: exact tracing of sub-pixel yarns (no footprint band) and the limited-repeat layout at
     large yarn indices, aliasing of the weave into average colour, a shallow view of the far
     edge, the board's shadow; path traced (max_depth 4) under a constant sky and a large soft
     area light. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="128"/>
    <default name="resy" value="96"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="4"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="44"/>
        <transform name="to_world">
            <lookat origin="0, -130, 140" target="0, 4, 0" up="0, 0, 1"/>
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

    <shape type="fabric" id="cloth">
        <integer name="warp.count" value="300"/>
        <float name="warp.spacing" value="0.4"/>
        <string name="warp.yarns" value="red red red red red blue blue blue cream cream cream cream"/>
        <integer name="weft.count" value="200"/>
        <float name="weft.spacing" value="0.4"/>
        <string name="weft.yarns" value="cream"/>
        <!-- crimp 0.125 mm = 1.25 x the default 0.1 mm (the mean of the layers' half-heights: crossing
             yarns then touch at the crossing point but overlap beside it; benchmarks/overlap.py) -->
        <float name="crimp" value="0.125"/>
        <string name="weave" value="twill(up=2, down=1)"/>

        <float name="red.radius_width" value="0.18"/>
        <float name="red.radius_height" value="0.1"/>
        <integer name="red.plies" value="2"/>
        <float name="red.ply_twist" value="1.0"/>
        <bsdf type="yarn" name="red.bsdf">
            <string name="preset" value="wool"/>
            <rgb name="reflectance" value="0.45, 0.05, 0.05"/>
        </bsdf>
        <float name="blue.radius_width" value="0.18"/>
        <float name="blue.radius_height" value="0.1"/>
        <integer name="blue.plies" value="2"/>
        <float name="blue.ply_twist" value="1.0"/>
        <bsdf type="yarn" name="blue.bsdf">
            <string name="preset" value="wool"/>
            <rgb name="reflectance" value="0.05, 0.1, 0.4"/>
        </bsdf>
        <float name="cream.radius_width" value="0.18"/>
        <float name="cream.radius_height" value="0.1"/>
        <integer name="cream.plies" value="2"/>
        <float name="cream.ply_twist" value="-1.0"/>
        <bsdf type="yarn" name="cream.bsdf">
            <string name="preset" value="wool"/>
            <rgb name="reflectance" value="0.7, 0.62, 0.45"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="400"/>
            <translate z="-0.3"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.2, 0.22, 0.2"/>
        </bsdf>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.3, 0.34, 0.42"/>
    </emitter>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="60"/>
            <lookat origin="150, -100, 300" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="4, 3.8, 3.5"/>
        </emitter>
    </shape>
</scene>
