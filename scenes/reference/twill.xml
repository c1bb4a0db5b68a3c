<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "twill": scenes/twill.xml unchanged except for the box reconstruction filter
     (pixels independent, as the multi-scale Z-test of the oracle requires), mask paths relative
     to this folder and the reference resolution. -->
<!-- twill.xml: a 3/1 Z twill (the diagonal rises to the right on the face), 32 x 24 yarns, like a
     denim: indigo two-ply warp over an ecru weft. Shows the yarn-path parameters: a stiff warp with
     little crimp (warp.crimp) and a weft that bends more (weft.crimp), and yarns flattened where they
     interlace (compression = 0.25) while the 3-crossing warp floats stay round and flat on top.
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
            <lookat origin="0, -13, 12" target="0, 0.5, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="fabric" id="twill">
        <integer name="warp.count" value="32"/>
        <float name="warp.spacing" value="0.5"/>
        <string name="warp.yarns" value="indigo"/>
        <float name="warp.crimp" value="0.1225"/>
        <integer name="weft.count" value="24"/>
        <float name="weft.spacing" value="0.55"/>
        <string name="weft.yarns" value="ecru"/>
        <float name="weft.crimp" value="0.28"/>
        <float name="compression" value="0.25"/>
        <string name="weave" value="twill(up=3, down=1, direction=Z)"/>

        <float name="indigo.radius_width" value="0.24"/>
        <float name="indigo.radius_height" value="0.15"/>
        <integer name="indigo.plies" value="2"/>
        <float name="indigo.ply_twist" value="-0.9"/>
        <integer name="indigo.fibres" value="7"/>
        <float name="indigo.fibre_twist" value="1.8"/>
        <bsdf type="yarn" name="indigo.bsdf">
            <string name="preset" value="cotton"/>
            <rgb name="reflectance" value="0.06, 0.1, 0.32"/>
        </bsdf>

        <float name="ecru.radius_width" value="0.26"/>
        <float name="ecru.radius_height" value="0.13"/>
        <integer name="ecru.fibres" value="9"/>
        <float name="ecru.fibre_twist" value="1.2"/>
        <bsdf type="yarn" name="ecru.bsdf">
            <string name="preset" value="cotton"/>
            <rgb name="reflectance" value="0.75, 0.7, 0.58"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world"><scale value="40"/><translate z="-0.5"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.2, 0.22"/></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.3, 0.33, 0.4"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="5"/><lookat origin="8, -6, 16" target="0, 0, 0" up="0, 0, 1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4.8, 4.5"/></emitter>
    </shape>
</scene>
