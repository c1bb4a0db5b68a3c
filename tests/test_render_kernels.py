"""A fabric_path render launches the same kernels whether or not the unresolved-ray counts of
earlier renders are still pending: the counters ride along with the image, they never make Dr.Jit
run the render again."""
import numpy as np

SCENE = """<scene version="3.0.0">
    <integrator type="fabric_path"><integer name="max_depth" value="3"/>
        <integer name="max_steps" value="{max_steps}"/><boolean name="aovs" value="false"/></integrator>
    <sensor type="perspective"><float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, -3, 3" target="0, 0, 0" up="0, 0, 1"/></transform>
        <sampler type="independent"><integer name="sample_count" value="2"/></sampler>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>
            <rfilter type="box"/></film></sensor>
    <shape type="fabric">
        <integer name="warp.count" value="4"/><integer name="weft.count" value="4"/>
        <float name="warp.spacing" value="1"/><float name="weft.spacing" value="1"/>
        <string name="weave" value="plain"/><float name="crimp" value="0.3"/>
        <float name="y.radius" value="0.38"/>
        <integer name="y.fibres" value="3"/><float name="y.fibre_radius" value="0.17"/>
        <float name="y.fibre_twist" value="-2"/>
        <string name="warp.yarns" value="y"/><string name="weft.yarns" value="y"/>
    </shape>
    <emitter type="constant"/>
</scene>"""


def _render_kernels(mi, scene, seed):
    """JIT kernels of the sample wavefront's width launched by one warm render."""
    import drjit as dr
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        np.array(mi.render(scene, spp=2, seed=seed))
        width = 16 * 16 * 2
        return [h for h in dr.kernel_history()
                if h["type"] == dr.KernelType.JIT and h.get("size") == width]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


class _EagerCounts(list):
    """The planted defect: each render's counters added to the previous ones inside the render."""

    def append(self, counts):
        if self:
            counts = self.pop() + counts
        super().append(counts)


def test_kernels_per_render_and_counts_summed_over_renders(mi):
    # a small sphere-tracing budget so that some rays sign-march and the counters are written
    scene = mi.load_string(SCENE.format(max_steps=8))
    integrator = scene.integrator()
    np.array(mi.render(scene, spp=2, seed=0))                       # compilation
    integrator.reset_budget_counts()
    kernels = len(_render_kernels(mi, scene, 1))
    assert kernels == 1                       # a render this small runs as one symbolic loop
    first = integrator.budget_exhausted
    assert len(_render_kernels(mi, scene, 2)) == kernels           # also with counts pending
    integrator.reset_budget_counts()
    assert len(_render_kernels(mi, scene, 2)) == kernels
    second = integrator.budget_exhausted
    integrator.reset_budget_counts()
    _render_kernels(mi, scene, 1)
    _render_kernels(mi, scene, 2)
    both = integrator.budget_exhausted
    assert both == {k: first[k] + second[k] for k in first}
    # the check trips on the planted defect (the whole render runs again for the counters)
    integrator._exhausted = _EagerCounts()
    _render_kernels(mi, scene, 1)
    assert len(_render_kernels(mi, scene, 2)) == 2 * kernels


def test_evaluated_bounces_match_the_symbolic_loop(mi, monkeypatch):
    """The bounce-at-a-time path over live paths only gives the image of the single symbolic
    loop bit for bit (same random numbers, same arithmetic per sample; the box filter's footprints
    do not overlap, so the film's sums do not depend on the order of the samples), and counts the
    same unresolved rays; the check fails when the evaluated bounces drop the shadow rays'
    contributions."""
    from mitsuba_fabric.plugins import integrator as I
    scene = mi.load_string(SCENE.format(max_steps=8))
    integ = scene.integrator()

    def render(threshold):
        monkeypatch.setattr(I, "EVALUATED_MIN_PATHS", threshold)
        integ.reset_budget_counts()
        img = np.array(mi.render(scene, spp=2, seed=4))
        return img, integ.budget_exhausted

    symbolic, counts_s = render(1 << 30)
    evaluated, counts_e = render(1)            # every bounce evaluated, down to the last path
    assert np.array_equal(symbolic, evaluated), np.abs(symbolic - evaluated).max()
    assert counts_s == counts_e
    monkeypatch.setattr(type(integ), "_compacted_shadows",
                        lambda self, scene, tracer, exhausted, L, *a: L)
    dropped, _ = render(1)
    assert not np.allclose(dropped, symbolic)
