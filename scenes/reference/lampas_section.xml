<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "lampas_section": the lampas of scenes/lampas_section.xml (satin ground,
     binding warp of one end per 4 main ends, two pattern wefts on their own picks; masks from
     scenes/masks/), cut by the plane y = 0.25 mm through the centre of ground pick 16 (section =
     y>=0.25: the near half removed, the cut face towards the camera). Exercises: the clip plane
     through a lampas (the binding ends over and under the pattern wefts in section, the ground weft
     along its length); path traced, box filter, 256 x 192. Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="256"/>
    <default name="resy" value="192"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="1, -3.5, 2.5" target="0, 0.5, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="fabric" id="lampas">
        <string name="section" value="y>=0.25"/>
        <integer name="warp.count" value="48"/>
        <float name="warp.spacing" value="0.4"/>
        <string name="warp.yarns" value="main"/>
        <integer name="weft.count" value="32"/>
        <float name="weft.spacing" value="0.5"/>
        <string name="weft.yarns" value="ground"/>
        <string name="weave" value="satin(n=5)"/>

        <string name="technique" value="lampas"/>
        <string name="zones" value="gold cream"/>
        <string name="gold.mask" value="../masks/lampas_rose.png"/>
        <string name="cream.mask" value="../masks/lampas_vine.png"/>
        <string name="zones.pick_position" value="between"/>
        <integer name="binding.ratio" value="4"/>
        <integer name="binding.offset" value="1"/>
        <string name="binding.weave" value="tabby"/>
        <string name="binding.yarns" value="binder"/>

        <float name="main.radius_width" value="0.13"/>
        <float name="main.radius_height" value="0.09"/>
        <integer name="main.fibres" value="7"/>
        <float name="main.fibre_twist" value="0.5"/>
        <bsdf type="yarn" name="main.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.05, 0.08, 0.3"/>
        </bsdf>
        <float name="binder.radius_width" value="0.065"/>
        <float name="binder.radius_height" value="0.05"/>
        <bsdf type="yarn" name="binder.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.55, 0.45, 0.25"/>
        </bsdf>
        <float name="ground.radius_width" value="0.08"/>
        <float name="ground.radius_height" value="0.07"/>
        <bsdf type="yarn" name="ground.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.04, 0.06, 0.22"/>
        </bsdf>

        <float name="gold.radius_width" value="0.075"/>
        <float name="gold.radius_height" value="0.06"/>
        <integer name="gold.fibres" value="5"/>
        <float name="gold.cover_bandwidth" value="0.9"/>
        <float name="gold.cover_twist" value="3.0"/>
        <float name="gold.cover_thickness" value="0.007"/>
        <bsdf type="metal_cover" name="gold.cover_bsdf">
            <string name="material" value="gilt_silver"/>
        </bsdf>
        <float name="cream.radius_width" value="0.083"/>
        <float name="cream.radius_height" value="0.06"/>
        <integer name="cream.fibres" value="9"/>
        <float name="cream.fibre_twist" value="0.2"/>
        <bsdf type="yarn" name="cream.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.8, 0.75, 0.62"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world"><scale value="40"/><translate z="-0.6"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.2, 0.2"/></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.3, 0.32, 0.38"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="6"/><lookat origin="-6, -10, 20" target="0, 0, 0" up="0, 0, 1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4.8, 4.5"/></emitter>
    </shape>
</scene>
