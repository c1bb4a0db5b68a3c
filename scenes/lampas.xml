<?xml version="1.0" encoding="utf-8"?>
<!-- lampas.xml: a lampas, 48 x 32 yarns. The ground is a 5-end satin woven by the main warp
     (0.4 mm apart) with a dark blue ground weft (0.5 mm apart). A separate, finer binding warp
     (binding.yarns = "binder", one end per 4 main ends, half way between main ends 1|2, 5|6, ...)
     interlaces only with the two pattern wefts, in tabby. The pattern wefts run selvage to
     selvage (continuous, "lance") on their own picks between the ground picks (gold at 1/3,
     cream at 2/3 of the pick spacing): a gold metallic one on the face inside the rose
     (masks/lampas_rose.png) and a cream silk one inside the vine (masks/lampas_vine.png);
     elsewhere they lie on the back. Where a pattern weft is on the face the binding ends rise
     over it on the rows the binding weave raises them (ties on the face); on the back they pass
     under it on the other rows (ties on the back); elsewhere they lie between the weft and the
     ground (technique = lampas: zones.runs = continuous, zones.binding = binding_warp,
     zones.pick_position = between). Units: mm. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="resx" value="320"/>
    <default name="resy" value="240"/>

    <integrator type="fabric_path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0, -15, 18" target="0, 0.5, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="fabric" id="lampas">
        <integer name="warp.count" value="48"/>
        <float name="warp.spacing" value="0.4"/>
        <string name="warp.yarns" value="main"/>
        <integer name="weft.count" value="32"/>
        <float name="weft.spacing" value="0.5"/>
        <string name="weft.yarns" value="ground"/>
        <string name="weave" value="satin(n=5)"/>

        <string name="technique" value="lampas"/>
        <string name="zones" value="gold cream"/>
        <string name="gold.mask" value="masks/lampas_rose.png"/>
        <string name="cream.mask" value="masks/lampas_vine.png"/>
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
