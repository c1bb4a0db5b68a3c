<?xml version="1.0" encoding="utf-8"?>
<!-- Reference scene "espolin_section": the espolín of scenes/espolin_section.xml (every
     supplementary weft on its own pick between two ground picks, masks from scenes/masks/), cut by
     the plane y = 0.25 mm through the centre of ground pick 18 (section = y>=0.25: the near half
     removed, the cut face towards the camera). Exercises: the clip plane through a brocaded fabric
     (cut faces of the ground weft along its length, of the ends and the pictorial wefts in section,
     with their yarn_index and component), supplementary wefts on their own picks, the binding ties;
     path traced, box filter, 256 x 192. Units: mm. -->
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

    <shape type="fabric" id="espolin">
        <string name="section" value="y>=0.25"/>
        <integer name="warp.count" value="48"/>
        <float name="warp.spacing" value="0.4"/>
        <string name="warp.yarns" value="ground"/>
        <integer name="weft.count" value="36"/>
        <float name="weft.spacing" value="0.5"/>
        <string name="weft.yarns" value="pick"/>
        <string name="weave" value="tabby"/>

        <string name="technique" value="espolin"/>
        <string name="zones.pick_position" value="between"/>
        <string name="zones" value="petals leaves heart"/>
        <string name="petals.mask" value="../masks/espolin_petals.png"/>
        <string name="leaves.mask" value="../masks/espolin_leaves.png"/>
        <string name="heart.mask" value="../masks/espolin_heart.png"/>
        <integer name="zones.binding_step" value="6"/>
        <integer name="zones.binding_shift" value="2"/>

        <float name="ground.radius_width" value="0.17"/>
        <float name="ground.radius_height" value="0.1"/>
        <integer name="ground.fibres" value="7"/>
        <float name="ground.fibre_twist" value="0.6"/>
        <bsdf type="yarn" name="ground.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.45, 0.03, 0.07"/>
        </bsdf>

        <float name="pick.radius_width" value="0.08"/>
        <float name="pick.radius_height" value="0.07"/>
        <integer name="pick.fibres" value="7"/>
        <float name="pick.fibre_twist" value="0.6"/>
        <bsdf type="yarn" name="pick.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.45, 0.03, 0.07"/>
        </bsdf>

        <float name="petals.radius_width" value="0.075"/>
        <float name="petals.radius_height" value="0.06"/>
        <integer name="petals.fibres" value="9"/>
        <float name="petals.fibre_twist" value="0.2"/>
        <bsdf type="yarn" name="petals.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.8, 0.42, 0.45"/>
        </bsdf>

        <float name="leaves.radius_width" value="0.075"/>
        <float name="leaves.radius_height" value="0.06"/>
        <integer name="leaves.fibres" value="9"/>
        <float name="leaves.fibre_twist" value="0.2"/>
        <bsdf type="yarn" name="leaves.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.15, 0.38, 0.12"/>
        </bsdf>

        <float name="heart.radius_width" value="0.066"/>
        <float name="heart.radius_height" value="0.06"/>
        <integer name="heart.fibres" value="5"/>
        <float name="heart.cover_bandwidth" value="0.85"/>
        <float name="heart.cover_twist" value="3.0"/>
        <float name="heart.cover_thickness" value="0.008"/>
        <bsdf type="yarn" name="heart.bsdf">
            <string name="preset" value="silk"/>
            <rgb name="reflectance" value="0.7, 0.55, 0.25"/>
        </bsdf>
        <bsdf type="metal_cover" name="heart.cover_bsdf">
            <string name="material" value="gilt_silver"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world"><scale value="40"/><translate z="-0.4"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.2, 0.2"/></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.3, 0.32, 0.38"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="6"/><lookat origin="6, -10, 20" target="0, 0, 0" up="0, 0, 1"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4.8, 4.5"/></emitter>
    </shape>
</scene>
