"""The BSDF lobes written once (mitsuba_fabric.optics), judged on the Dr.Jit back-end against
Mitsuba's own implementations (an independent truth): GGX D, Smith G and the visible-normal
density against ``mi.MicrofacetDistribution``, the Fresnel terms against ``mi.fresnel`` and
``mi.fresnel_conductor``, and the sampler against its density by Mitsuba's chi-square test. Each
comparison trips on a planted defect (swapped alphas, a wrong index, a biased sampler)."""
from __future__ import annotations

import numpy as np
import pytest

N = 20000


def _directions(rng, n, upper=0.9):
    """Unit directions, most above the surface, some below and some grazing."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.where(rng.random(n) < upper, np.abs(v[:, 2]), v[:, 2])
    return v


def _vec(mi, a):
    from mitsuba_fabric.field.ops import Vec3
    return Vec3(*(mi.Float(a[:, k].astype(np.float32)) for k in range(3)))


def _native_reflection(mi, wi, wo, au, av):
    import drjit as dr
    d = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, au, av, True)
    Wi, Wo = mi.Vector3f(wi.T.astype(np.float32)), mi.Vector3f(wo.T.astype(np.float32))
    h = dr.normalize(Wi + Wo)
    ok = (Wi.z > 0) & (Wo.z > 0) & (dr.dot(Wi, h) > 0) & (dr.dot(Wo, h) > 0)
    base = dr.select(ok, d.eval(h) * d.G(Wi, Wo, h) / (4 * Wi.z), 0.0)
    pdf = dr.select(ok, d.pdf(Wi, h) / (4 * dr.dot(Wo, h)), 0.0)
    return np.array(base), np.array(pdf)


def _mismatch(ours, truth, rtol=2e-4):
    """Share of values off by more than ``rtol`` relative (to the larger of truth and 1e-3)."""
    scale = np.maximum(np.abs(truth), 1e-3)
    return float(np.mean(np.abs(ours - truth) > rtol * scale))


@pytest.mark.parametrize("au, av", [(0.05, 0.4), (0.3, 0.3), (0.9, 0.12)])
def test_microfacet_lobe_matches_mitsuba(mi, au, av):
    from mitsuba_fabric.optics import microfacet as M
    rng = np.random.default_rng(7)
    wi, wo = _directions(rng, N), _directions(rng, N)
    truth_base, truth_pdf = _native_reflection(mi, wi, wo, au, av)
    base, _ = M.reflection(_vec(mi, wi), _vec(mi, wo), au, av)
    pdf = M.reflection_pdf(_vec(mi, wi), _vec(mi, wo), au, av)
    assert np.count_nonzero(truth_base) > N // 2
    # the gate (2e-4) was set before any run; measured at most 1.4e-6 (base) and 7.7e-5 (pdf)
    assert _mismatch(np.array(base), truth_base) == 0.0
    assert _mismatch(np.array(pdf), truth_pdf) == 0.0
    # planted: the alphas swapped (the fibre's direction lost) differ on most directions
    swapped, _ = M.reflection(_vec(mi, wi), _vec(mi, wo), av, au)
    if au != av:
        assert _mismatch(np.array(swapped), truth_base) > 0.3


def test_fresnel_dielectric_matches_mitsuba(mi):
    from mitsuba_fabric.optics import fresnel as F
    c = np.linspace(0.0, 1.0, 4001).astype(np.float32)
    # the yarn allows (1, 3]; 0.7 is light from inside. At 1.0001 both formulas lose digits to the
    # transmitted cosine's cancellation (8e-4 apart), so the low end tried is 1.01 (1e-5)
    for eta in (1.01, 1.33, 1.55, 2.4, 3.0, 0.7):
        truth = np.array(mi.fresnel(mi.Float(c), eta)[0])
        assert _mismatch(np.array(F.dielectric(mi.Float(c), eta)), truth, 1e-4) == 0.0, eta   # measured 1.0e-5
    # planted: a wrong index
    truth = np.array(mi.fresnel(mi.Float(c), 1.55)[0])
    assert _mismatch(np.array(F.dielectric(mi.Float(c), 1.45)), truth, 1e-4) > 0.9


def test_fresnel_conductor_matches_mitsuba(mi):
    from mitsuba_fabric.optics import fresnel as F
    c = np.linspace(0.0, 1.0, 4001).astype(np.float32)
    for eta, k in ((0.18, 3.4), (1.66, 8.1), (0.05, 4.2), (2.9, 3.1)):
        truth = np.array(mi.fresnel_conductor(mi.Float(c), mi.Complex2f(eta, k)))
        assert _mismatch(np.array(F.conductor(mi.Float(c), eta, k)), truth, 1e-4) == 0.0, (eta, k)  # measured 3.0e-6
    truth = np.array(mi.fresnel_conductor(mi.Float(c), mi.Complex2f(0.18, 3.4)))
    assert _mismatch(np.array(F.conductor(mi.Float(c), 0.18, 3.0)), truth, 1e-4) > 0.9


def _chi2_sampler(mi, sample_fn, au, av, wi):
    from mitsuba_fabric.field.ops import Vec3
    from mitsuba_fabric.optics import microfacet as M
    w = Vec3(*[float(x) for x in wi])

    def sample_func(s):
        d = sample_fn(w, au, av, s.x, s.y)
        # a reflection below the surface is a failed sample (the BSDFs give it weight 0)
        return mi.Vector3f(d.x, d.y, d.z), mi.Float(d.z > 0.0)

    def pdf_func(v):
        return M.reflection_pdf(w, Vec3(v.x, v.y, v.z), au, av)

    chi2 = mi.chi2.ChiSquareTest(domain=mi.chi2.SphericalDomain(), sample_func=sample_func,
                                 pdf_func=pdf_func, sample_dim=2, res=101, ires=16,
                                 sample_count=400_000)
    return chi2.run(significance_level=0.01, quiet=True), chi2.messages


@pytest.mark.parametrize("au, av, wi", [(0.1, 0.5, (0.6, 0.3, 0.742)), (0.35, 0.35, (0.0, 0.95, 0.312))])
def test_visible_normal_sampler_matches_its_density(mi, au, av, wi):
    from mitsuba_fabric.optics import microfacet as M
    wi = np.asarray(wi) / np.linalg.norm(wi)
    ok, messages = _chi2_sampler(mi, M.sample_reflection, au, av, wi)
    assert ok, messages

    # planted: the second number's half turn lost (normals from one half of the disc only)
    def biased(w, a, b, u1, u2):
        return M.sample_reflection(w, a, b, u1, 0.5 * u2)
    assert not _chi2_sampler(mi, biased, au, av, wi)[0]


LOBE_MAIN = """
const float PI = 3.14159265358979;
void main() {
  ivec2 q = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(u_in0, q, 0), b = texelFetch(u_in1, q, 0), c = texelFetch(u_in2, q, 0);
  float wih;
  float base = mf_base(a.xyz, b.xyz, c.x, c.y, wih);
  vec3 m = ggx_sample_visible(a.xyz, c.x, c.y, vec2(c.z, c.w));
  o0 = vec4(base, wih, ggx_pdf_visible(a.xyz, b.xyz, c.x, c.y), fresnel_diel(max(a.z, 0.0), a.w));
  o1 = vec4(m, fresnel_cond(max(a.z, 0.0), vec3(b.w), vec3(3.4)).x);
  o2 = vec4(schlick(vec3(0.04, 0.5, b.w), max(a.z, 0.0)), 0.0);
  float d = coupled_diffuse(c.x, c.y, max(b.z, 0.0), 0.4);
  vec3 rho = vec3(b.w, 0.3, 0.7);
  o3 = vec4(surface_yarn_mgd(rho, c.z, base, wih, a.w, d), surface_layer_0gd(rho, c.z, base, wih, a.w, d).x);
  o2.w = d;
}
"""


def _lobe_cases(n=4096):
    rng = np.random.default_rng(11)
    wi, wo = _directions(rng, n), _directions(rng, n)
    a = np.concatenate([wi, rng.uniform(1.01, 2.5, (n, 1))], 1)
    b = np.concatenate([wo, rng.uniform(0.05, 1.0, (n, 1))], 1)
    c = np.concatenate([rng.uniform(0.01, 1.0, (n, 2)), rng.random((n, 2))], 1)
    return [x.astype(np.float32) for x in (a, b, c)]


def _lobes_drjit(mi, a, b, c, weights_swapped=False):
    import drjit as dr
    from mitsuba_fabric.field.ops import Vec3
    from mitsuba_fabric.optics import fresnel as F, microfacet as M, surface as S
    f = [mi.Float(x) for x in (*a.T, *b.T, *c.T)]
    wi, wo, au, av = Vec3(*f[0:3]), Vec3(*f[4:7]), f[8], f[9]
    base, wih = M.reflection(wi, wo, au, av)
    m = M.visible_normal(wi, au, av, f[10], f[11])
    ci = dr.maximum(wi.z, 0.0)
    d = S.coupled_diffuse(f[8], f[9], dr.maximum(wo.z, 0.0), 0.4)
    m_w = 1.0 - f[10] if weights_swapped else f[10]      # planted: metal and dielectric weights swapped
    yarn = [S.yarn(r, m_w, base, wih, f[3], d, S.Lobes()) for r in (f[7], 0.3, 0.7)]
    layer = S.dielectric_layer(f[7], f[10], base, wih, f[3], d, S.Lobes(metal=False))
    out = [base, wih, M.reflection_pdf(wi, wo, au, av), F.dielectric(ci, f[3]), m.x, m.y, m.z,
           F.conductor(ci, f[7], 3.4), F.schlick(0.04, ci), F.schlick(0.5, ci), F.schlick(f[7], ci), d,
           *yarn, layer]
    return np.stack([np.array(x) for x in out], 1)


def _lobes_glsl(a, b, c, no_fresnel=False):
    from mitsuba_fabric.realtime.lobes import glsl_lobes
    from mitsuba_fabric.realtime.probe import run_fragment
    from mitsuba_fabric.optics.surface import Lobes
    code = glsl_lobes(fibre=False, no_fresnel=no_fresnel, surfaces=[("yarn", Lobes()), ("layer", Lobes(metal=False))])
    r0, r1, r2, r3 = run_fragment(code, LOBE_MAIN, [a, b, c], 4)
    return np.concatenate([r0, r1, r2, r3], 1)


def test_port_lobes_are_the_reference_functions(mi):
    """The port's lobes and their surface sums (the same functions recorded as GLSL, run by
    llvmpipe) agree with the Dr.Jit ones value by value; the planted Fresnel-free port differs,
    and so does a yarn sum with its metal and dielectric weights swapped."""
    pytest.importorskip("moderngl")
    a, b, c = _lobe_cases()
    ours, truth = _lobes_glsl(a, b, c), _lobes_drjit(mi, a, b, c)
    scale = np.maximum(np.abs(truth), 1e-3)
    rel = np.abs(ours - truth) / scale
    assert np.count_nonzero(truth[:, 0]) > 1000
    # float32 in both; llvmpipe's transcendentals differ from Dr.Jit's in the last bits
    assert np.quantile(rel, 0.999, axis=0).max() < 1e-4, np.quantile(rel, 0.999, axis=0)
    assert rel.max() < 1e-3, rel.max(axis=0)
    planted = _lobes_glsl(a, b, c, no_fresnel=True)
    assert np.mean(np.abs(planted[:, 3] - truth[:, 3]) > 1e-3) > 0.9
    swapped = _lobes_drjit(mi, a, b, c, weights_swapped=True)[:, 12:15]
    assert np.mean(np.abs(ours[:, 12:15] - swapped) / np.maximum(np.abs(swapped), 1e-3) > 1e-3) > 0.5


@pytest.mark.parametrize("roughness, azimuthal, tilt, eta, sigma_a", [
    (0.3, 0.3, 2.0, 1.55, (0.4, 0.8, 1.6)),
    (0.05, 0.5, 3.0, 1.55, (0.05, 0.1, 0.2)),      # a narrow longitudinal lobe (kappa > 10)
    (0.6, 0.2, -1.0, 1.33, (2.0, 1.0, 0.5)),
])
def test_fibre_lobes_match_mitsuba_hair(mi, roughness, azimuthal, tilt, eta, sigma_a):
    """The port's fibre model (optics.hair on Dr.Jit) against Mitsuba's own ``hair`` plugin, which
    the reference renders; a planted defect (no cuticle tilt) differs."""
    import drjit as dr
    from mitsuba_fabric.field.ops import Vec3
    from mitsuba_fabric.optics import hair
    hair_bsdf = mi.load_dict({"type": "hair", "sigma_a": {"type": "rgb", "value": list(sigma_a)},
                              "longitudinal_roughness": roughness, "azimuthal_roughness": azimuthal,
                              "scale_tilt": tilt, "int_ior": eta, "ext_ior": 1.0})
    rng = np.random.default_rng(5)
    n = 20000
    wi, wo = _directions(rng, n, upper=0.5), _directions(rng, n, upper=0.5)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(-wi[:, 1], wi[:, 0], wi[:, 2])          # our local frame -> the hair's
    truth = hair_bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(-wo[:, 1], wo[:, 0], wo[:, 2]))
    truth = np.stack([np.array(truth[c]) for c in range(3)], 1)

    def ours(tilt_deg):
        v0, s, sn, cs = hair.constants(roughness, azimuthal, tilt_deg)
        v = hair.evaluate(_vec(mi, wi), _vec(mi, wo), Vec3(*sigma_a), eta, v0, s, Vec3(*sn), Vec3(*cs))
        return np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], 1)

    scale = np.maximum(np.abs(truth), 1e-3 * max(truth.max(), 1e-3))
    rel = np.abs(ours(tilt) - truth) / scale
    assert np.count_nonzero(truth) > n
    assert np.quantile(rel, 0.999) < 1e-3, np.quantile(rel, [0.5, 0.99, 0.999, 1.0])
    planted = np.abs(ours(0.0) - truth) / scale
    assert np.quantile(planted, 0.9) > 1e-2


#: the fibre parameters of the GLSL probe (the tilt of a 2 degree scale, sigma_a, eta)
HAIR_SIGMA_A, HAIR_ETA = (0.4, 0.8, 1.6), 1.55
HAIR_TILT_SIN, HAIR_TILT_COS = (0.035, 0.07, 0.139), (0.9994, 0.9976, 0.9903)


def _glsl_vec3(v):
    return "vec3(" + ", ".join(repr(float(x)) for x in v) + ")"


HAIR_MAIN = f"""
const float PI = 3.14159265358979;
void main() {{
  ivec2 q = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(u_in0, q, 0), b = texelFetch(u_in1, q, 0);
  o0 = vec4(hair_eval(a.xyz, b.xyz, {_glsl_vec3(HAIR_SIGMA_A)}, {HAIR_ETA!r}, a.w, b.w, {_glsl_vec3(HAIR_TILT_SIN)},
                      {_glsl_vec3(HAIR_TILT_COS)}), 0.0);
}}
"""


def test_port_fibre_lobes_are_the_reference_functions(mi):
    """The port's fibre model (optics.hair recorded as GLSL) agrees with its Dr.Jit evaluation."""
    pytest.importorskip("moderngl")
    from mitsuba_fabric.field.ops import Vec3
    from mitsuba_fabric.optics import hair
    from mitsuba_fabric.realtime.lobes import glsl_lobes
    from mitsuba_fabric.realtime.probe import run_fragment
    rng = np.random.default_rng(3)
    n = 4096
    wi, wo = _directions(rng, n, upper=0.5), _directions(rng, n, upper=0.5)
    v0 = rng.uniform(0.002, 0.5, n)                  # both sides of the narrow-lobe switch
    s = rng.uniform(0.1, 0.8, n)
    a = np.concatenate([wi, v0[:, None]], 1).astype(np.float32)
    b = np.concatenate([wo, s[:, None]], 1).astype(np.float32)
    glsl = run_fragment(glsl_lobes(fibre=True), HAIR_MAIN, [a, b], 1)[0][:, :3]
    v = hair.evaluate(_vec(mi, a), _vec(mi, b), Vec3(*HAIR_SIGMA_A), HAIR_ETA, mi.Float(a[:, 3]),
                      mi.Float(b[:, 3]), Vec3(*HAIR_TILT_SIN), Vec3(*HAIR_TILT_COS))
    truth = np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], 1)
    rel = np.abs(glsl - truth) / np.maximum(np.abs(truth), 1e-3 * truth.max())
    assert np.count_nonzero(truth) > n
    assert np.quantile(rel, 0.999) < 1e-3, np.quantile(rel, [0.5, 0.99, 0.999, 1.0])
