"""Rough metal and glass (GGX) and alpha in the native renderer: roughness 0 and alpha 1
render bit for bit as before; rough lobes keep energy (white furnace against a quadrature
of the single-scatter model), their light sampling agrees with their sampled rays, and the
strategies, thread counts and tile sizes render them the same; alpha passes through,
shadows included, up to Cycles' bound; the film's alpha counts what the camera sees."""

import math

import numpy as np
import pytest
from meshes import box, grid, merge, uv_sphere
from render_inputs import make_job, mean_and_standard_error, ortho_down_camera, render_image, render_with_passes
from test_coupled import SHOWCASE_MATERIALS, perspective_camera, render_showcase

import tandem_core

# Alpha surfaces a path may cross (native kMaxTransparentBounces, Cycles' default).
TRANSPARENT_BOUNCES = 8


def f32(values):
    return np.array(values, np.float32)


# --- roughness 0 and alpha 1 are the surfaces that were there before ---


def test_roughness_zero_and_alpha_one_render_bit_for_bit_as_without_them():
    reference, _ = render_showcase("coupled")
    count = len(SHOWCASE_MATERIALS["base_colors"])
    for roughness in (0.0, 0.003):  # 0.003^4 is below Cycles' smooth threshold 2e-10
        image, stats = render_showcase(
            "coupled", roughness=np.full(count, roughness, np.float32), alpha=np.ones(count, np.float32)
        )
        assert np.array_equal(image, reference), roughness
        assert "transparent shadows: no material has alpha below 1" in stats["left_out"]


def test_multiscatter_changes_only_rough_metal_and_glass_and_builds_only_the_tables_they_need():
    """Multiscatter GGX on every material of the showcase (diffuse, emissive, mirror, ideal
    glass: nothing rough) renders it bit for bit, and fills no albedo table; with rough
    metal and glass it brightens them, and the plan says each table is needed."""
    reference, _ = render_showcase("coupled")
    count = len(SHOWCASE_MATERIALS["base_colors"])
    image, stats = render_showcase("coupled", multiscatter=np.ones(count, bool))
    assert np.array_equal(image, reference)
    tables = {
        "metal albedo table: no rough metal or specular layer with Multiscatter GGX",
        "glass albedo table: no rough glass with Multiscatter GGX",
    }
    assert tables <= set(stats["left_out"])
    rough = np.full(count, 0.5, np.float32)
    single, _ = render_showcase("coupled", roughness=rough)
    multi, stats = render_showcase("coupled", roughness=rough, multiscatter=np.ones(count, bool))
    assert not tables & set(stats["left_out"])
    assert multi[..., :3].mean() > single[..., :3].mean()
    # Only the rough lobes change: with alpha 0 on every material nothing is left to scale.
    clear = {"alpha": np.zeros(count, np.float32), "roughness": rough}
    assert np.array_equal(
        render_showcase("coupled", **clear)[0],
        render_showcase("coupled", multiscatter=np.ones(count, bool), **clear)[0],
    )


# --- GGX energy: a white furnace against a quadrature of the model ---


def ggx_lambda(alpha2, cos):
    cos2 = cos * cos
    return 0.5 * (np.sqrt(1.0 + alpha2 * np.maximum(0.0, 1.0 - cos2) / cos2) - 1.0)


def fresnel_dielectric(cos_i, eta):
    """As scatter.h: eta = n_incident / n_transmitted; 1 under total internal reflection."""
    sin2_t = eta * eta * np.maximum(0.0, 1.0 - cos_i * cos_i)
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - sin2_t))
    rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return np.where(sin2_t >= 1.0, 1.0, 0.5 * (rs * rs + rp * rp))


def _microfacet_grid(roughness, mu, n):
    """The quadrature grid of single_scatter_albedo: n x n microfacet normals distributed
    as D(h) cos(h) (uniform in u = alpha^-2 tan^2 / (1 + alpha^-2 tan^2), so narrow lobes are
    resolved too, and in phi), seen from wi at cosine mu; returns alpha^2, the normals h,
    wi, their cosines to wi and the weight (wi.h) / (mu cos h) that turns a mean over the
    grid into one over normals seen from wi (0 where h faces away)."""
    alpha2 = roughness**4
    u = (np.arange(n) + 0.5) / n
    phi = (np.arange(n) + 0.5) / n * 2 * math.pi
    u, phi = np.meshgrid(u, phi, indexing="ij")
    tan2 = alpha2 * u / (1.0 - u)
    cos_h = 1.0 / np.sqrt(1.0 + tan2)
    sin_h = np.sqrt(tan2) * cos_h
    h = np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h], axis=-1)
    wi = np.array([math.sqrt(1.0 - mu * mu), 0.0, mu])
    cos_hi = h @ wi
    return alpha2, h, wi, cos_hi, np.where(cos_hi > 0, cos_hi / (mu * cos_h), 0.0)


def single_scatter_albedo(roughness, mu, eta=None, n=1500, f0=None):
    """Energy a GGX surface (alpha = roughness^2) returns for light from cosine mu: metal
    with F = 1 (or, given `f0`, Schlick's Fresnel from F0: Tandem's and Cycles' metal, F82-tint
    with a white tint), or with `eta` (n_incident / n_transmitted) glass, reflected plus refracted.
    A midpoint quadrature over microfacet normals distributed as D(h) cos(h) (uniform in
    u = alpha^-2 tan^2 / (1 + alpha^-2 tan^2), so narrow lobes are resolved too) of
    (wi.h) / (mu cos h) * [F G2(wi, wo_r) + (1 - F) G2(wi, wo_t)]."""
    alpha2, h, wi, cos_hi, weight = _microfacet_grid(roughness, mu, n)
    lambda_i = ggx_lambda(alpha2, mu)

    def g2(cos_o):
        ok = cos_o > 0
        return np.where(ok, 1.0 / (1.0 + lambda_i + ggx_lambda(alpha2, np.where(ok, cos_o, 1.0))), 0.0)

    wo_r = 2.0 * cos_hi[..., None] * h - wi
    if eta is None:
        fresnel = 1.0 if f0 is None else f0 + (1.0 - f0) * np.clip(1.0 - cos_hi, 0.0, 1.0) ** 5
        return float((weight * fresnel * g2(wo_r[..., 2])).mean())
    f = fresnel_dielectric(np.abs(cos_hi), eta)
    # Refraction about h: t = -eta wi + (eta cos_hi - cos_t) h.
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - eta * eta * (1.0 - cos_hi * cos_hi)))
    wo_t = -eta * wi + (eta * cos_hi - cos_t)[..., None] * h
    return float((weight * (f * g2(wo_r[..., 2]) + (1.0 - f) * g2(-wo_t[..., 2]))).mean())


def tilted_ortho_camera(theta, half_size=1.0):
    """Orthographic, looking at the origin from polar angle theta (in the x-z plane)."""
    back = f32([math.sin(theta), 0.0, math.cos(theta)])
    return {
        "position": back * 10.0,
        "right": f32([0.0, -1.0, 0.0]),
        "up": f32([-math.cos(theta), 0.0, math.sin(theta)]),
        "back": back,
        "window": f32([-half_size, half_size, -half_size, half_size]),
        "orthographic": True,
        "clip_start": 0.01,
        "clip_end": 100.0,
    }


def _furnace(theta, samples=512, **material):
    """A wide one-sided sheet under a white world, seen at angle theta: what it shows is
    its albedo for that view (every child ray escapes to the world)."""
    vertices, indices = grid(4, size=20.0)
    job = make_job(
        vertices,
        indices,
        8,
        8,
        camera=tilted_ortho_camera(theta),
        lights=[],
        world_color=(1.0, 1.0, 1.0),
        albedo=(1.0, 1.0, 1.0),
        samples=samples,
        **material,
    )
    image, _ = render_image(job, 8, 8)
    return image[..., :3]


@pytest.mark.parametrize("roughness", [0.3, 0.6, 1.0])
@pytest.mark.parametrize("theta", [0.0, 1.0])
def test_rough_metal_white_furnace_keeps_the_single_scatter_albedo(roughness, theta):
    image = _furnace(theta, metallic=f32([1.0]), roughness=f32([roughness]))
    expected = single_scatter_albedo(roughness, math.cos(theta))
    assert image.max() <= 1.0  # each sampled reflection weighs G2 / G1 <= 1: no energy made
    assert image.mean() == pytest.approx(expected, rel=5e-3)


@pytest.mark.parametrize(("roughness", "theta"), [(0.3, 0.0), (0.5, 1.0)])
def test_rough_glass_white_furnace_keeps_the_single_scatter_albedo(roughness, theta):
    """Reflection up and refraction down both escape to the white world."""
    image = _furnace(theta, transmission=f32([1.0]), ior=f32([1.5]), roughness=f32([roughness]))
    expected = single_scatter_albedo(roughness, math.cos(theta), eta=1.0 / 1.5)
    assert image.max() <= 1.0
    assert image.mean() == pytest.approx(expected, rel=5e-3)


@pytest.mark.parametrize("roughness", [0.3, 0.6, 1.0])
@pytest.mark.parametrize("theta", [0.0, 1.0])
def test_multiscatter_metal_white_furnace_returns_all_the_light(roughness, theta):
    """Multiscatter GGX gives back what single scattering loses: a white rough metal under a
    white world shows 1 (the single-scatter albedo E divided by the albedo table's E at the
    view's cosine, so this checks the table against the renderer's own sampling). The
    table is bilinear between Cycles' grid of 32 roughnesses and cosines, as Cycles reads
    its own: measured within 0.05 % of 1 (noise at these samples: about 0.03 %)."""
    image = _furnace(theta, samples=1024, metallic=f32([1.0]), roughness=f32([roughness]), multiscatter=[True])
    single = _furnace(theta, samples=1024, metallic=f32([1.0]), roughness=f32([roughness]))
    assert single.mean() == pytest.approx(single_scatter_albedo(roughness, math.cos(theta)), rel=5e-3)
    assert image.mean() == pytest.approx(1.0, abs=0.003)


@pytest.mark.parametrize(
    ("roughness", "theta", "ior"), [(0.3, 0.0, 1.5), (0.5, 1.0, 1.5), (1.0, 0.0, 1.45), (0.5, 0.5, 2.4)]
)
def test_multiscatter_clear_glass_white_furnace_returns_all_the_light(roughness, theta, ior):
    """Clear rough glass with Multiscatter GGX under a white world: reflection up and
    refraction down both escape, and the lobe scaled by 1 / E (the glass albedo table at the
    view's cosine and the IOR) returns all the light. The glass table is trilinear in
    roughness, cosine and IOR coordinate on Cycles' 16^3 grid: measured within 0.1 % of 1
    (single scattering: 0.1-10 % short here)."""
    glass = {"transmission": f32([1.0]), "ior": f32([ior]), "roughness": f32([roughness])}
    image = _furnace(theta, samples=1024, multiscatter=[True], **glass)
    assert image.mean() == pytest.approx(1.0, abs=0.003)


@pytest.mark.parametrize(("roughness", "f0"), [(0.6, 0.5), (1.0, 0.2), (0.4, 0.9)])
def test_multiscatter_coloured_metal_follows_the_kulla_conty_factor(roughness, f0):
    """A metal of F0 < 1 under a white world: its single-scatter albedo (a quadrature with
    Schlick's Fresnel) times Cycles' factor 1 + F_ms (1 - E) / E, with F_ms = F_avg E_avg /
    (1 - F_avg (1 - E_avg)), F_avg = F0 + (1 - F0) / 21, and E, E_avg from quadratures of
    the model here (not from Tandem's table). Measured within 0.04 %."""
    mu = 1.0
    image = _furnace(
        0.0, samples=1024, metallic=f32([1.0]), roughness=f32([roughness]), multiscatter=[True], base_colors=[(f0,) * 3]
    )
    e = single_scatter_albedo(roughness, mu)
    mus = (np.arange(48) + 0.5) / 48
    e_avg = float(np.mean([2.0 * m * single_scatter_albedo(roughness, m, n=400) for m in mus]))
    f_avg = f0 + (1.0 - f0) / 21.0
    f_ms = f_avg * e_avg / (1.0 - f_avg * (1.0 - e_avg))
    expected = single_scatter_albedo(roughness, mu, f0=f0, n=600) * (1.0 + f_ms * (1.0 - e) / e)
    assert image.mean() == pytest.approx(expected, rel=0.003)


# --- the Principled specular layer over the diffuse base ---

# An IOR whose Cycles table coordinate sqrt((ior - 1) / (ior + 1)) is the grid point 6/15.
GRID_IOR = 1.16 / 0.84


def layer_fresnel(cos_i, ior, level=0.5, tint=(1.0, 1.0, 1.0)):
    """The layer's Fresnel factor as Cycles' Principled BSDF has it: F0 scaled by 2 * level
    (the IOR adjusted to match), tinted, mixed toward 1 as the real dielectric factor runs
    from its F0 to 1."""
    f0 = ((ior - 1.0) / (ior + 1.0)) ** 2
    eta = ior
    if level != 0.5:
        f0 *= 2.0 * level
        root = math.sqrt(min(max(f0, 0.0), 0.99))
        eta = (1.0 + root) / (1.0 - root)
    f0_real = ((eta - 1.0) / (eta + 1.0)) ** 2
    s = np.clip((fresnel_dielectric(np.asarray(cos_i, float), 1.0 / eta) - f0_real) / (1.0 - f0_real), 0.0, 1.0)
    f0_tinted = np.clip(np.array(tint) * f0, 0.0, 1.0)
    return f0_tinted + (1.0 - f0_tinted) * s


def layer_interpolation_mean(roughness, mu, ior, n=1500):
    """Cycles' ggx_gen_schlick_ior_s, independently of Tandem's disk quadrature: the mean,
    over GGX's normals visible from cosine mu, of where the real Fresnel factor lies
    between its F0 and 1, counting 0 where the reflection leaves below the surface.
    Midpoint quadrature over normals distributed as D(h) cos(h) (as single_scatter_albedo),
    weighted to the visible-normal density G1(wi) (wi.h) D(h) / mu."""
    alpha2, h, wi, cos_hi, weight = _microfacet_grid(roughness, mu, n)
    density = weight / (1.0 + ggx_lambda(alpha2, mu))
    above = (2.0 * cos_hi[..., None] * h - wi)[..., 2] > 0
    f0 = ((ior - 1.0) / (ior + 1.0)) ** 2
    s = np.clip((fresnel_dielectric(np.abs(cos_hi), 1.0 / ior) - f0) / (1.0 - f0), 0.0, 1.0)
    return float((density * np.where(above, s, 0.0)).mean())


@pytest.mark.parametrize("theta", [0.0, 1.0, 1.4])
@pytest.mark.parametrize(("level", "tint"), [(0.5, (1.0, 1.0, 1.0)), (1.0, (1.0, 0.5, 0.25)), (0.2, (1.0, 1.0, 1.0))])
def test_smooth_specular_layer_over_black_reflects_its_fresnel_factor(theta, level, tint):
    """Over a black base in a white furnace a smooth layer shows its Fresnel factor at the
    view's angle, exactly (one mirror child, escaping)."""
    image = _furnace(
        theta,
        samples=1,
        base_colors=[(0.0, 0.0, 0.0)],
        ior=f32([1.5]),
        specular_ior_level=f32([level]),
        specular_tint=f32([tint]),
    )
    expected = layer_fresnel(math.cos(theta), 1.5, level, tint)
    assert image.mean(axis=(0, 1)) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize(
    ("roughness", "mu"), [(0.0, 10 / 15), (1 / 15, 3 / 15), (5 / 15, 10 / 15), (10 / 15, 5 / 15), (1.0, 14 / 15)]
)
def test_specular_layer_darkens_the_base_by_its_estimated_albedo(roughness, mu):
    """In a white furnace with one diffuse bounce, a white base adds 1 - A to what a black
    one shows: its GI rays all escape, with the base's weight, which the layer darkens by
    its estimated albedo A = F0 + (1 - F0) S (Cycles' estimate; S on the table's grid here,
    against an independent quadrature: measured within 4e-5, a nearly smooth layer at a
    grazing view included; between grid points the table interpolates, as Cycles')."""
    theta = math.acos(mu)
    material = {"ior": f32([GRID_IOR]), "roughness": f32([roughness]), "specular_ior_level": f32([0.5])}
    white = _furnace(theta, samples=4, base_colors=[(1.0, 1.0, 1.0)], gi_bounces=1, **material)
    black = _furnace(theta, samples=4, base_colors=[(0.0, 0.0, 0.0)], gi_bounces=1, **material)
    f0 = ((GRID_IOR - 1.0) / (GRID_IOR + 1.0)) ** 2
    if roughness == 0.0:  # a delta: S is the Fresnel factor's interpolation at mu itself
        s = (layer_fresnel(mu, GRID_IOR)[0] - f0) / (1.0 - f0)
    else:
        s = layer_interpolation_mean(roughness, mu, GRID_IOR)
    assert (white - black).mean() == pytest.approx(1.0 - (f0 + (1.0 - f0) * s), abs=2e-4)


@pytest.mark.parametrize(("roughness", "mu"), [(5 / 15, 10 / 15), (12 / 15, 4 / 15)])
def test_multiscatter_specular_layer_darkens_the_base_by_its_lobe_s_darkening_too(roughness, mu):
    """With Multiscatter GGX the base's weight is 1 - A * scale * E: the estimated albedo
    times the lobe's Fresnel darkening (Kulla-Conty's factor scale with Cycles' dielectric
    F_avg, times the single-scatter E; not its energy gain 1 / E), all from quadratures here
    and Cycles' fit of the dielectric Fresnel average. Measured within 2e-5 and 1.2e-4; the
    darkening moves the weight by 9e-4 and 1.7e-2."""
    theta = math.acos(mu)
    material = {
        "ior": f32([GRID_IOR]),
        "roughness": f32([roughness]),
        "specular_ior_level": f32([0.5]),
        "multiscatter": [True],
    }
    white = _furnace(theta, samples=4, base_colors=[(1.0, 1.0, 1.0)], gi_bounces=1, **material)
    black = _furnace(theta, samples=4, base_colors=[(0.0, 0.0, 0.0)], gi_bounces=1, **material)
    f0 = ((GRID_IOR - 1.0) / (GRID_IOR + 1.0)) ** 2
    albedo = f0 + (1.0 - f0) * layer_interpolation_mean(roughness, mu, GRID_IOR)
    e = single_scatter_albedo(roughness, mu)
    mus = (np.arange(48) + 0.5) / 48
    e_avg = float(np.mean([2.0 * m * single_scatter_albedo(roughness, m, n=400) for m in mus]))
    f_avg_real = (GRID_IOR - 1.0) / (4.08567 + 1.00071 * GRID_IOR)  # Cycles' fresnel_dielectric_Fss
    f_avg = f0 + (1.0 - f0) * min(max((f_avg_real - f0) / (1.0 - f0), 0.0), 1.0)
    f_ms = f_avg * e_avg / (1.0 - f_avg * (1.0 - e_avg))
    darkening = (1.0 + f_ms * (1.0 - e) / e) * e
    assert darkening < 1.0
    assert (white - black).mean() == pytest.approx(1.0 - albedo * darkening, abs=3e-4)


def test_specular_layer_level_zero_and_a_base_without_weight_render_bit_for_bit_as_without_it():
    """Level 0 (Tandem's default) is no layer, and a layer over nothing (here alpha 0
    surfaces) neither; the tint alone changes nothing."""
    reference, _ = render_showcase("coupled")
    count = len(SHOWCASE_MATERIALS["base_colors"])
    image, stats = render_showcase(
        "coupled", specular_ior_level=np.zeros(count, np.float32), specular_tint=np.full((count, 3), 0.3, np.float32)
    )
    assert np.array_equal(image, reference)
    assert "specular layer table: no diffuse base under a specular layer" in stats["left_out"]
    clear = {"alpha": np.zeros(count, np.float32)}
    assert np.array_equal(
        render_showcase("coupled", **clear)[0],
        render_showcase("coupled", specular_ior_level=np.full(count, 0.5, np.float32), **clear)[0],
    )


def test_specular_layer_shares_its_points_shadow_rays_and_builds_only_the_tables_it_needs():
    """A layered base at roughness 0.5 is lit through one shadow ray per light and point
    (its diffuse and glossy parts together): as many as without the layer; the layer's
    table is filled, and Multiscatter GGX's metal table with it only where asked."""
    count = len(SHOWCASE_MATERIALS["base_colors"])
    rough = {"roughness": np.full(count, 0.5, np.float32), "max_depth": 0, "gi_bounces": 0, "ao_samples": 0}
    # Every material but the black emitter, whose layer (glossy black plastic) would be lit on its own.
    levels = f32([0.5, 0.5, 0.5, 0.5, 0.0])
    _, plain = render_showcase("coupled", **rough)
    image, layered = render_showcase("coupled", specular_ior_level=levels, **rough)
    assert np.isfinite(image).all()
    assert layered["ray_types"]["shadow"]["rays"] == plain["ray_types"]["shadow"]["rays"]
    assert "specular layer table: no diffuse base under a specular layer" not in layered["left_out"]
    metal_table = "metal albedo table: no rough metal or specular layer with Multiscatter GGX"
    assert metal_table in layered["left_out"]
    _, multi = render_showcase("coupled", specular_ior_level=levels, multiscatter=np.ones(count, bool), **rough)
    assert metal_table not in multi["left_out"]


@pytest.mark.parametrize("glass", [False, True], ids=["plastic", "rough glass"])
def test_a_light_lights_only_the_scattering_its_visibility_allows(glass):
    """Cycles' ray visibility of a light (Diffuse, Glossy, Transmission): a layered plastic,
    or a half-glass one, under an area light renders, sample for sample, as the sum of what
    its Diffuse and its Glossy visibility show alone; Glossy lights the specular layer and
    glass (reflecting and refracting), Transmission glass alone (Cycles leaves a glass
    closure out only when both are off)."""
    vertices, indices = grid(4, size=4.0)
    lights = {
        "type": ["area", "area"],
        "position": f32([(0.5, 0.0, 1.5), (0.0, 0.3, -1.0)]),  # one above, one below the sheet
        "color": f32([(2.0, 2.0, 2.0), (1.0, 1.0, 1.0)]),
        "direction": f32([(0.0, 0.0, -1.0), (0.0, 0.0, 1.0)]),
        "axis_u": f32([(1.0, 0.0, 0.0), (1.0, 0.0, 0.0)]),
        "size": f32([(1.0, 1.0), (1.0, 1.0)]),
    }
    material = {
        "albedo": (0.8, 0.35, 0.1),
        "roughness": f32([0.4]),
        "specular_ior_level": f32([0.5]),
        "ior": f32([1.5]),
        "transmission": f32([0.5 if glass else 0.0]),
        "world_color": (0.0, 0.0, 0.0),
        "samples": 16,
    }

    def render(diffuse, glossy, transmission):
        flags = {"diffuse": [diffuse] * 2, "glossy": [glossy] * 2, "transmission": [transmission] * 2}
        # Light sampling alone, so the parts add up sample for sample (with Multiple
        # Importance the rough rays see the light where it lights their kind).
        flags["mis"] = [False] * 2
        job = make_job(vertices, indices, 16, 16, camera=tilted_ortho_camera(0.5), lights=lights | flags, **material)
        return render_image(job, 16, 16)[0][..., :3].astype(np.float64)

    diffuse, glossy, transmission = render(True, False, False), render(False, True, False), render(False, False, True)
    assert diffuse.max() > 0.0 and glossy.max() > 0.0
    assert np.allclose(diffuse + glossy, render(True, True, True), rtol=1e-5, atol=1e-7)
    if glass:  # the glass alone: less than the glass and the layer
        assert 0.0 < transmission.sum() < glossy.sum()
    else:
        assert not transmission.any()
    assert not render(False, False, False).any()


@pytest.mark.parametrize("glossy", [True, False])
def test_an_ideal_mirror_shows_the_area_light_it_reflects(glossy):
    """A white mirror (F = 1) under an area light of radiance L, seen from above: the
    pixels that see the light's reflection show L exactly, the rest black; with the light's
    Glossy visibility off, nothing (and nothing lights the mirror)."""
    vertices, indices = grid(4, size=8.0)
    lights = {
        "type": ["area"],
        "position": f32([(0.0, 0.0, 3.0)]),
        "color": f32([(2.0, 1.0, 0.5)]),
        "direction": f32([(0.0, 0.0, -1.0)]),
        "axis_u": f32([(1.0, 0.0, 0.0)]),
        "size": f32([(3.0, 2.0)]),
        "glossy": [glossy],
    }
    camera = perspective_camera((0.0, -0.5, 6.0), (0.0, 0.0, 0.0), fov_tan=0.5)
    job = make_job(
        vertices,
        indices,
        32,
        32,
        camera=camera,
        lights=lights,
        albedo=(1.0, 1.0, 1.0),
        metallic=f32([1.0]),
        world_color=(0.0, 0.0, 0.0),
        samples=1,
    )
    rgb = render_image(job, 32, 32)[0][..., :3]
    if not glossy:
        assert not rgb.any()
        return
    # The camera looks through the light (it faces away from it: seen from behind, nothing).
    lit = rgb[..., 0] > 0.0
    assert 0.02 < lit.mean() < 0.5
    assert np.allclose(rgb[lit], (2.0, 1.0, 0.5), rtol=1e-6)
    assert not [reason for reason in job.stats()["left_out"] if reason.startswith("light shapes")]


def test_a_sphere_light_is_seen_once_through_an_alpha_surface_and_the_camera_sees_the_sun():
    """A ray continued past an alpha 0 plane through a sphere light's centre sees the
    sphere once (its near side), not its far side again; and a camera ray that hits nothing
    sees a sun of some angle (its disk's radiance E / (pi sin^2 a)) whatever its clip end."""
    vertices, indices = grid(2, size=4.0)  # at z = 0, under the light's centre
    camera = ortho_down_camera(center=(0.0, 0.0, 5.0), half_size=0.2)
    sphere = {
        "type": ["point"],
        "position": f32([(0.0, 0.0, 0.0)]),
        "color": f32([(1.0, 1.0, 1.0)]),
        "radius": f32([1.0]),
        "sphere": [True],
        "camera": [True],
    }
    job = make_job(vertices, indices, 4, 4, camera=camera, lights=sphere, alpha=f32([0.0]), world_color=(0.0, 0.0, 0.0))
    rgb = render_image(job, 4, 4)[0][..., :3]
    assert np.allclose(rgb, 1.0 / math.pi, rtol=1e-6)  # I / (pi r^2)
    half = math.radians(10.0)
    sun = {
        "type": ["sun"],
        "position": f32([(0.0, 0.0, 0.0)]),
        "color": f32([(2.0, 2.0, 2.0)]),
        "direction": f32([(0.0, 0.0, 1.0)]),  # shining up, into the camera looking down
        "angle": f32([2.0 * half]),
        "camera": [True],
    }
    far = make_job(vertices, indices, 4, 4, camera=camera, lights=sun, alpha=f32([0.0]), world_color=(0.0, 0.0, 0.0))
    rgb = render_image(far, 4, 4)[0][..., :3]
    assert np.allclose(rgb, 2.0 / (math.pi * math.sin(half) ** 2), rtol=1e-5)


@pytest.mark.parametrize("roughness", [0.05, 0.2])
@pytest.mark.parametrize("glass", [False, True], ids=["metal", "glass"])
def test_a_large_light_in_a_narrow_lobe_is_weighted_toward_the_lobe_s_own_rays(roughness, glass):
    """A 12 x 12 area light over rough metal (or under rough glass): light sampling seldom
    draws a direction in a narrow lobe, its reflections (refractions) find the light at once;
    with Multiple Importance the two are weighted against each other and the image is what
    an emitter of the same shape, found by those rays alone, gives, with little noise
    (measured: means within 0.05 %, noise 0.3-1.8 % per pixel; light sampling alone: noise
    1.5-11x the mean)."""
    vertices, indices = grid(4, size=6.0)
    z = -4.0 if glass else 4.0  # the light above the metal, below the glass
    material = {"metallic": f32([0.0 if glass else 1.0]), "transmission": f32([1.0 if glass else 0.0])}
    common = {
        "camera": ortho_down_camera(center=(0.0, 0.0, 3.0), half_size=1.0),
        "world_color": (0.0, 0.0, 0.0),
        "samples": 64,
        "ior": f32([1.5, 1.45]),
    }
    lights = {
        "type": ["area"],
        "position": f32([(0.0, 0.0, z)]),
        "color": f32([(1.0, 1.0, 1.0)]),
        "direction": f32([(0.0, 0.0, 1.0 if glass else -1.0)]),
        "axis_u": f32([(1.0, 0.0, 0.0)]),
        "size": f32([(12.0, 12.0)]),
    }
    job = make_job(
        vertices,
        indices,
        16,
        16,
        lights=lights,
        albedo=(0.9, 0.9, 0.9),
        roughness=f32([roughness]),
        **{key: value for key, value in common.items() if key != "ior"},
        ior=f32([1.5]),
        **material,
    )
    light = render_image(job, 16, 16)[0][..., :3]
    panel = f32([(-6.0, -6.0, z), (6.0, -6.0, z), (6.0, 6.0, z), (-6.0, 6.0, z)])
    both, both_i = merge([(vertices, indices), (panel, np.array([(0, 1, 2), (0, 2, 3)], np.uint32))])
    job = make_job(
        both,
        both_i,
        16,
        16,
        lights=[],
        base_colors=[(0.9, 0.9, 0.9), (0.0, 0.0, 0.0)],
        triangle_material=np.repeat(np.array([0, 1], np.uint32), [len(indices), 2]),
        emission=f32([(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)]),
        emission_sampling=[False, False],
        roughness=f32([roughness, 0.0]),
        **{key: np.concatenate([value, f32([0.0])]) for key, value in material.items()},
        **common,
    )
    emitter = render_image(job, 16, 16)[0][..., :3]
    assert light.mean() == pytest.approx(emitter.mean(), rel=3e-3)
    assert light.std() < 0.03 * light.mean()


@pytest.mark.parametrize("case", ["shadowless light behind a blocker", "light flush with a ceiling", "alpha veil"])
def test_multiple_importance_keeps_every_light_s_light(case):
    """Where light sampling and a rough reflection meet a light differently, Multiple
    Importance must not change the light, only the noise: a light that casts no shadow
    (light sampling shines through the blocker, which the reflection cannot see past: such
    a light is left to light sampling), an area light flush with a ceiling (the shadow ray
    stops short of it, so the reflection sees lights up to its hit / kShadowRayEnd), and an
    alpha 0.5 veil between (each light counted in one segment of the continued ray)."""
    sheet = grid(2, size=6.0)
    parts, materials = [sheet], [0] * len(sheet[1])
    light_z, camera_z, alpha, cast_shadow = 2.0, 3.0, [1.0, 1.0], True
    if case == "shadowless light behind a blocker":
        parts.append(_quad(1.0, 0.4))
        cast_shadow = False
    elif case == "light flush with a ceiling":
        parts.append(_quad(light_z, 3.0))
        camera_z = 1.5
    else:
        parts.append(_quad(1.0, 3.0))
        alpha, camera_z = [1.0, 0.5], 1.5
    materials += [1] * (sum(len(i) for _, i in parts) - len(materials))
    vertices, indices = merge(parts)
    lights = {
        "type": ["area"],
        "position": f32([(0.3, 0.0, light_z)]),
        "color": f32([(1.0, 1.0, 1.0)]),
        "direction": f32([(0.0, 0.0, -1.0)]),
        "axis_u": f32([(1.0, 0.0, 0.0)]),
        "size": f32([(1.5, 1.5)]),
        "cast_shadow": [cast_shadow],
    }

    def render(mis, seed):
        job = make_job(
            vertices,
            indices,
            8,
            8,
            camera=ortho_down_camera(center=(0.0, 0.0, camera_z), half_size=0.8),
            lights={**lights, "mis": [mis]},
            base_colors=[(0.9, 0.9, 0.9), (0.5, 0.5, 0.5)],
            triangle_material=np.array(materials, np.uint32),
            metallic=f32([1.0, 0.0]),
            roughness=f32([0.3, 0.0]),
            alpha=f32(alpha),
            world_color=(0.0, 0.0, 0.0),
            samples=256,
            seed=seed,
        )
        return render_image(job, 8, 8)[0][..., :3].mean()

    weighted, sampled = [render(True, k) for k in range(6)], [render(False, k) for k in range(6)]
    mean_w, error_w = mean_and_standard_error(weighted)
    mean_s, error_s = mean_and_standard_error(sampled)
    assert mean_s > 0.0
    assert abs(mean_w - mean_s) < 4.5 * math.hypot(error_w, error_s) + 1e-4 * mean_s


# --- light sampling (NEE) and sampled rays estimate the same rough lobes ---


def _quad(z, half, cx=0.0):
    vertices = f32([(cx - half, -half, z), (cx + half, -half, z), (cx + half, half, z), (cx - half, half, z)])
    return vertices, np.array([(0, 1, 2), (0, 2, 3)], np.uint32)


LOBE_CASES = {
    # name: (material of the sheet, light height, light centre x, sheet faces down)
    "metal reflection": ({"metallic": f32([1.0])}, 1.5, 2.6, False),
    "glass reflection": ({"transmission": f32([1.0]), "ior": f32([1.5])}, 1.5, 2.3, False),
    "glass refraction into glass": ({"transmission": f32([1.0]), "ior": f32([1.45])}, -1.5, 0.8, False),
    "glass refraction out of glass": ({"transmission": f32([1.0]), "ior": f32([1.5])}, -1.5, 0.6, True),
}


# Each estimate is the mean over seeds of renders at this many samples; seeds are added
# in batches until the two estimates' combined standard error (from the seeds' spread)
# is small enough to test them against each other at a few percent.
LOBE_SAMPLES_PER_SEED = 1024
LOBE_SEED_BATCH = 8
LOBE_MAX_SEEDS = 96
# Agreement within this many standard errors: a chance failure is about 1 in 10^5 on a
# machine whose maths library gives another realization of the same estimates.
LOBE_SIGMAS = 4.5
# The test means something only while that bound stays below this (relative).
LOBE_RESOLUTION = 0.03


@pytest.mark.parametrize("name", list(LOBE_CASES))
@pytest.mark.parametrize("roughness", [0.4, 0.7])
def test_light_sampling_agrees_with_the_sampled_rays(name, roughness):
    """A rough sheet lit by an area light (light sampling: the BSDF evaluated for shadow
    rays) shows the same as when the light is an emissive quad of the same radiance that
    only the sampled reflection or refraction rays find (the camera never sees it: it is
    beside the view or behind the sheet). Lights below the sheet shine through it; a sheet
    facing down is seen from inside the glass. Light sampling alone is noisy on narrow lobes
    (a big light, a small highlight: rough 0.4 refraction is 2 % off at 4096 samples, one
    standard deviation across seeds), so the two are compared within their measured error."""
    material, light_z, cx, faces_down = LOBE_CASES[name]
    radiance, half = 2.0, 0.75
    sheet_v, sheet_i = grid(8, size=4.0)
    if faces_down:
        sheet_i = sheet_i[:, [0, 2, 1]]
    common = {
        "camera": ortho_down_camera(half_size=1.5),
        "world_color": (0.0, 0.0, 0.0),
        "samples": LOBE_SAMPLES_PER_SEED,
        "roughness": f32([roughness]),
        "albedo": (1.0, 1.0, 1.0),
    }
    lights = {
        "type": ["area"],
        "position": f32([(cx, 0.0, light_z)]),
        "color": f32([(radiance,) * 3]),
        "direction": f32([(0.0, 0.0, -1.0 if light_z > 0 else 1.0)]),
        "axis_u": f32([(1.0, 0.0, 0.0)]),
        "size": f32([(2 * half, 2 * half)]),
    }
    emitter_v, emitter_i = _quad(light_z, half, cx)
    vertices, indices = merge([(sheet_v, sheet_i), (emitter_v, emitter_i)])
    # The emitter: not metal, not glass (its IOR is the sheet's, unused).
    two = {key: np.concatenate([value, value if key == "ior" else f32([0.0])]) for key, value in material.items()}

    def sampled_light(seed):
        job = make_job(sheet_v, sheet_i, 8, 8, lights=lights, seed=seed, **material, **common)
        return render_image(job, 8, 8)[0][..., 0].mean()

    def sampled_rays(seed):
        job = make_job(
            vertices,
            indices,
            8,
            8,
            lights=[],
            base_colors=[(1.0, 1.0, 1.0), (0.0, 0.0, 0.0)],
            triangle_material=np.repeat(np.array([0, 1], np.uint32), [len(sheet_i), len(emitter_i)]),
            emission=f32([(0.0, 0.0, 0.0), (radiance,) * 3]),
            emission_sampling=[False, False],  # only the sampled rays find the emitter
            seed=seed,
            **two,
            **{**common, "roughness": f32([roughness, 0.0])},
        )
        return render_image(job, 8, 8)[0][..., 0].mean()

    light_values, ray_values = [], []
    while True:
        seeds = range(len(light_values), len(light_values) + LOBE_SEED_BATCH)
        light_values += [sampled_light(seed) for seed in seeds]
        ray_values += [sampled_rays(seed) for seed in seeds]
        light, light_error = mean_and_standard_error(light_values)
        rays, rays_error = mean_and_standard_error(ray_values)
        bound = LOBE_SIGMAS * math.hypot(light_error, rays_error) / rays
        if bound <= LOBE_RESOLUTION or len(light_values) >= LOBE_MAX_SEEDS:
            break
    assert rays > 0.001
    assert bound <= LOBE_RESOLUTION, f"too noisy to compare: {bound:.3f} after {len(light_values)} seeds"
    # Both are unbiased: over 12 seeds at 4096 samples the mean differences were 0.03-0.35 %.
    assert abs(light / rays - 1.0) <= bound, (light, rays, bound, len(light_values))


# --- strategies, threads, tiles; the render plan ---

ROUGH_AND_ALPHA = {
    # A rough mirror wall, a rough glass sphere, a rough specular layer on the box.
    "roughness": f32([0.0, 0.4, 0.3, 0.3, 0.0]),
    "alpha": f32([1.0, 1.0, 1.0, 0.5, 1.0]),  # the box half-transparent
    "specular_ior_level": f32([0.5, 0.0, 0.0, 0.5, 0.0]),  # a smooth layer on the floor, a rough one on the box
}


@pytest.fixture(scope="module")
def rough_and_alpha_renders():
    return {strategy: render_showcase(strategy, **ROUGH_AND_ALPHA) for strategy in ("coupled", "bvh", "bsp")}


def test_rough_and_alpha_materials_render_the_same_with_every_strategy(rough_and_alpha_renders):
    reference, stats = rough_and_alpha_renders["bvh"]
    smooth, _ = render_showcase("bvh")
    assert np.isfinite(reference).all() and not np.array_equal(reference, smooth)
    for strategy in ("coupled", "bsp"):
        assert np.array_equal(rough_and_alpha_renders[strategy][0], reference), strategy
    assert not any("transparent shadows" in reason for reason in stats["left_out"])


def test_rough_and_alpha_materials_do_not_depend_on_threads_or_tiles(rough_and_alpha_renders):
    reference, _ = rough_and_alpha_renders["coupled"]
    for threads, tile in ((2, 32), (2, 24), (1, 16)):
        image, _ = render_showcase("coupled", threads=threads, tile_size=tile, **ROUGH_AND_ALPHA)
        assert np.array_equal(image, reference), (threads, tile)


def _mirror_routes(roughness):
    """Secondary-ray routes (coupled) of a view filled by a mirror: an 8x8 bundle's
    reflections off a smooth mirror are a bundle again, off a rough one they scatter."""
    vertices, indices = grid(8, size=6.0)
    job = make_job(
        vertices,
        indices,
        32,
        32,
        camera=perspective_camera((0.0, -1.0, 5.0), (0.0, 0.0, 0.0), fov_tan=0.3),
        albedo=(0.9, 0.9, 0.9),
        metallic=f32([1.0]),
        roughness=f32([roughness]),
        lights=[((0.0, 0.0, 8.0), (20.0, 20.0, 20.0))],
    )
    render_image(job, 32, 32)
    stats = job.stats()
    return {(r["tree"], r["mode"]) for r in stats["ray_types"]["secondary"]["routes"]}, stats


def test_rough_reflections_are_incoherent_rays_and_rough_points_get_shadow_rays():
    """Routes as the coupled dispatcher gives them for the kernels in use (tandem_core.route)."""
    smooth, _ = _mirror_routes(0.0)
    rough, stats = _mirror_routes(0.4)
    assert tandem_core.route("coupled", "secondary", True) in smooth
    assert rough == {tandem_core.route("coupled", "secondary", False)}
    # The rough mirror is lit by the light: shadow rays from its points, the camera's, coherent.
    shadow_routes = {(r["tree"], r["mode"]) for r in stats["ray_types"]["shadow"]["routes"]}
    assert tandem_core.route("coupled", "shadow", True) in shadow_routes


def test_a_rough_metal_alone_is_lit_and_smooth_metal_alone_traces_no_shadow_rays():
    vertices, indices = grid(8, size=5.0)
    for roughness, lit in ((0.5, True), (0.0, False)):
        job = make_job(
            vertices,
            indices,
            16,
            16,
            lights=[((0.0, 0.0, 2.0), (10.0,) * 3)],
            world_color=(0.0, 0.0, 0.0),
            albedo=(0.9, 0.6, 0.3),
            metallic=f32([1.0]),
            roughness=f32([roughness]),
        )
        image, _ = render_image(job, 16, 16)
        stats = job.stats()
        assert ("shadow" in stats["ray_types"]) == lit and (image[..., :3].max() > 0.0) == lit
        if not lit:
            assert "shadow rays: no diffuse or rough surface to light" in stats["left_out"]


# --- alpha ---


def _floor_and_veil(veil_alpha, veil_color=(0.9, 0.2, 0.1), with_veil=True, **kwargs):
    """A grey floor and, 1 above it, a coloured square 'veil' (|x|, |y| < 1.5) of alpha
    `veil_alpha` (None: no alpha array), under a point light unless `lights` says otherwise."""
    floor_v, floor_i = grid(8, size=5.0)
    parts, materials = [(floor_v, floor_i)], [np.zeros(len(floor_i), np.uint32)]
    if with_veil:
        veil_v, veil_i = grid(4, size=1.5, z=1.0)
        parts.append((veil_v, veil_i))
        materials.append(np.ones(len(veil_i), np.uint32))
    vertices, indices = merge(parts)
    kwargs.setdefault("lights", [((0.3, 0.2, 3.0), (10.0,) * 3)])
    return make_job(
        vertices,
        indices,
        32,
        32,
        base_colors=[(0.5, 0.5, 0.5), veil_color][: len(parts)],
        triangle_material=np.concatenate(materials),
        **({} if veil_alpha is None else {"alpha": f32([1.0, veil_alpha][: len(parts)])}),
        **kwargs,
    )


SOFT_LIGHT = {
    "type": ["area"],
    "position": f32([(0.3, 0.2, 3.0)]),
    "color": f32([(3.0, 3.0, 3.0)]),
    "direction": f32([(0.0, 0.0, -1.0)]),
    "axis_u": f32([(1.0, 0.0, 0.0)]),
    "size": f32([(1.0, 1.0)]),
}


@pytest.mark.parametrize("strategy", ["coupled", "bsp"])
def test_alpha_zero_is_invisible_and_alpha_one_is_opaque(strategy):
    """An alpha 0 surface is the scene without it, bit for bit, soft shadows, AO and GI
    included: camera, GI, shadow and AO rays go on past it as the same rays, and the path
    behind it draws from the same sample streams. Alpha 1 is the opaque surface."""
    options = {"samples": 4, "strategy": strategy, "lights": SOFT_LIGHT, "ao_samples": 2, "ao_distance": 3.0}
    options["gi_bounces"] = 1
    without, _ = render_image(_floor_and_veil(1.0, with_veil=False, **options), 32, 32)
    invisible, _ = render_image(_floor_and_veil(0.0, **options), 32, 32)
    assert np.array_equal(invisible, without)
    opaque, _ = render_image(_floor_and_veil(1.0, **options), 32, 32)
    assert np.array_equal(opaque, render_image(_floor_and_veil(None, **options), 32, 32)[0])
    assert not np.array_equal(opaque, without)


def lambert_point(albedo, intensity, light, x, y, z):
    """Radiance of a Lambertian point at (x, y, z) facing up, under a point light."""
    d = np.stack([light[0] - x, light[1] - y, light[2] - z * np.ones_like(x)], axis=-1)
    d2 = (d**2).sum(axis=-1)
    return albedo / math.pi * intensity * d[..., 2] / np.sqrt(d2) / d2


def test_half_transparent_veil_shows_half_of_itself_and_half_of_the_floor_in_its_half_shadow():
    """Pixel (x, y) under the veil: 0.5 * veil + 0.5 * floor, and the floor there gets half
    the light (its shadow rays cross the veil); beside it, the floor alone; the exact
    pixel averages by 8x8 supersampling."""
    job = _floor_and_veil(0.5, veil_color=(0.9, 0.9, 0.9), samples=64, camera=ortho_down_camera(half_size=2.0))
    image, _ = render_image(job, 32, 32)
    sub = 8
    centres = (np.arange(32 * sub) + 0.5) / (32 * sub) * 4.0 - 2.0
    x, y = np.meshgrid(centres, centres, indexing="xy")
    light = (0.3, 0.2, 3.0)
    floor = lambert_point(0.5, 10.0, light, x, y, 0.0)
    veil = lambert_point(0.9, 10.0, light, x, y, 1.0)
    under_veil = (np.abs(x) < 1.5) & (np.abs(y) < 1.5)
    # The floor point's shadow ray crosses z = 1 at a third of the way to the light.
    sx, sy = x + (light[0] - x) / 3.0, y + (light[1] - y) / 3.0
    shadowed = (np.abs(sx) < 1.5) & (np.abs(sy) < 1.5)
    floor = floor * np.where(shadowed, 0.5, 1.0)
    expected = np.where(under_veil, 0.5 * veil + 0.5 * floor, floor).reshape(32, sub, 32, sub).mean(axis=(1, 3))

    # Pixels across the veil's or its shadow's edge average a step: left out (64 jittered
    # samples resolve a step only to about a sample's share).
    def uniform(mask):
        blocks = mask.reshape(32, sub, 32, sub)
        return blocks.all(axis=(1, 3)) | ~blocks.any(axis=(1, 3))

    inside = uniform(under_veil) & uniform(shadowed)
    assert inside.mean() > 0.8
    assert np.allclose(image[..., 0][inside], expected[inside], rtol=3e-3)
    assert np.allclose(image[..., 3], 1.0)


def test_ao_rays_see_the_world_through_alpha_surfaces_as_shadow_rays_see_lights():
    """A floor under a wide alpha 0.5 veil, lit by the world through AO alone: the veil
    shows half its albedo times the world, the floor behind it half of that again, as its
    AO rays let half the world's light through the veil (the AO rays that miss the veil
    leave at grazing angles, a negligible share at these sizes)."""
    world = np.array([0.2, 0.4, 0.8])
    vertices, indices = merge([grid(2, size=1000.0), grid(2, size=1000.0, z=1.0)])
    job = make_job(
        vertices,
        indices,
        8,
        8,
        lights=[],
        world_color=tuple(world),
        ao_samples=4,
        ao_distance=1e4,
        base_colors=[(0.5, 0.5, 0.5), (0.8, 0.8, 0.8)],
        triangle_material=np.repeat(np.array([0, 1], np.uint32), [len(indices) // 2, len(indices) // 2]),
        alpha=f32([1.0, 0.5]),
    )
    image, _ = render_image(job, 8, 8)
    expected = world * (0.5 * 0.8 + 0.5 * (0.5 * 0.5))
    assert np.allclose(image[..., :3], expected, rtol=1e-4)


def _stack_over_sky(planes, transparent_background=True):
    """`planes` black alpha 0.5 planes stacked under an orthographic camera, the sky below."""
    vertices, indices = merge([grid(2, size=5.0, z=float(k)) for k in range(planes)])
    job = make_job(
        vertices,
        indices,
        8,
        8,
        camera=ortho_down_camera(center=(0.0, 0.0, 20.0)),
        lights=[],
        albedo=(0.0, 0.0, 0.0),
        alpha=f32([0.5]),
        transparent_background=transparent_background,
    )
    return render_image(job, 8, 8)[0]


def test_film_alpha_counts_what_the_camera_sees_through_alpha_surfaces_up_to_the_bound():
    # Through 8 planes (the bound) the sky still shows: alpha 1 - 2^-8, and no sky colour.
    image = _stack_over_sky(TRANSPARENT_BOUNCES)
    assert np.all(image[..., 3] == 1.0 - 0.5**TRANSPARENT_BOUNCES) and np.all(image[..., :3] == 0.0)
    # The 9th plane is not passed through: it covers the film.
    assert np.all(_stack_over_sky(TRANSPARENT_BOUNCES + 1)[..., 3] == 1.0)
    # Without a transparent film the sky is seen through the planes, and alpha is 1.
    image = _stack_over_sky(1, transparent_background=False)
    assert np.all(image[..., 3] == 1.0) and np.allclose(image[..., :3], 0.5 * np.array([0.1, 0.2, 0.3]))


def test_transparent_shadows_cross_up_to_the_bound():
    """A floor lit through a stack of alpha 0.5 planes above the camera (which looks down,
    so it never sees them): 2^-8 of the light through 8 planes, none through 9."""

    def floor_light(planes):
        floor_v, floor_i = grid(4, size=5.0)
        parts = [(floor_v, floor_i)] + [grid(2, size=5.0, z=6.0 + k) for k in range(planes)]
        vertices, indices = merge(parts)
        job = make_job(
            vertices,
            indices,
            8,
            8,
            camera=ortho_down_camera(center=(0.0, 0.0, 5.0), half_size=1.0),
            lights=[((0.0, 0.0, 20.0), (100.0,) * 3)],
            base_colors=[(0.5, 0.5, 0.5), (0.0, 0.0, 0.0)],
            triangle_material=np.repeat(np.array([0, 1], np.uint32), [len(floor_i), len(indices) - len(floor_i)]),
            alpha=f32([1.0, 0.5]),
        )
        return render_image(job, 8, 8)[0][..., :3]

    lit = floor_light(0)
    assert lit.min() > 0.0
    assert np.allclose(floor_light(TRANSPARENT_BOUNCES), lit * 0.5**TRANSPARENT_BOUNCES, rtol=1e-5)
    assert np.all(floor_light(TRANSPARENT_BOUNCES + 1) == 0.0)


def test_alpha_makes_secondary_rays_and_transparent_shadows_even_at_max_depth_0():
    job = _floor_and_veil(0.5, max_depth=0)
    render_image(job, 32, 32)
    stats = job.stats()
    assert stats["ray_types"]["secondary"]["rays"] > 0
    left_out = " | ".join(stats["left_out"])
    assert "secondary rays" not in left_out and "transparent shadows" not in left_out
    # Shadow rays followed through the veil are traced as incoherent rays.
    shadow_routes = {(r["tree"], r["mode"]) for r in stats["ray_types"]["shadow"]["routes"]}
    assert tandem_core.route("coupled", "shadow", False) in shadow_routes


@pytest.mark.parametrize(
    ("veil_alpha", "threshold", "seen"),
    [(0.3, 0.5, "floor"), (0.7, 0.5, "veil"), (0.3, 0.0, "veil"), (0.5, 0.5, "veil")],
)
def test_depth_and_normal_passes_come_from_the_first_surface_of_alpha_above_the_threshold(veil_alpha, threshold, seen):
    """As Cycles' View Layer Alpha Threshold: a veil below it is looked through (the floor's
    depth, 10 below the camera), one at or above it (or any, at threshold 0) gives its own (9)."""
    job = _floor_and_veil(
        veil_alpha,
        samples=2,
        passes=("depth", "normal"),
        pass_alpha_threshold=threshold,
        camera=ortho_down_camera(half_size=1.0),
    )
    _, passes, _ = render_with_passes(job, 32, 32)
    assert np.all(passes["depth"] == pytest.approx(10.0 if seen == "floor" else 9.0, rel=1e-5))
    assert np.allclose(passes["normal"], (0.0, 0.0, 1.0), atol=1e-6)


# --- bad input ---


@pytest.mark.parametrize("name", ["roughness", "alpha", "pass_alpha_threshold"])
@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan")])
def test_roughness_and_alpha_outside_0_1_raise_value_error(name, value):
    vertices, indices = grid(2)
    with pytest.raises(ValueError, match=name):
        make_job(vertices, indices, 8, 8, **{name: value if name == "pass_alpha_threshold" else f32([value])})


def _schlick(f0, cos):
    return np.asarray(f0) + (1.0 - np.asarray(f0)) * (1.0 - cos) ** 5


@pytest.mark.parametrize("correction", [True, False])
def test_a_mirror_with_bent_normals_reflects_about_the_corrected_normal(correction):
    """A mirror seen straight down, its shading normals bent 60 degrees from the facet's:
    their mirror image of the view points 30 degrees into the surface. With Bump Map
    Correction (Cycles' default) the lobes take the normal in the same plane turned just
    far enough that the reflection leaves at cosine t = min(0.9 * 1, 0.01) = 0.01 to the
    facet's normal (solved here independently: the half angle of arccos t), so the pixel
    shows the world times Schlick's Fresnel at that normal; without it, the mirror image
    about the bent normal, which enters the surface, gives way to the facet's, at the bent
    normal's cosine 0.5."""
    vertices, indices = grid(2, size=4.0)
    bent = np.array([math.sin(math.radians(60.0)), 0.0, math.cos(math.radians(60.0))], np.float32)
    orange, world = (0.9, 0.5, 0.2), np.array([0.25, 0.5, 1.0])
    job = make_job(
        vertices,
        indices,
        8,
        8,
        lights=[],
        albedo=orange,
        metallic=f32([1.0]),
        world_color=tuple(world),
        corner_normals=np.tile(bent, (3 * len(indices), 1)),
        bump_map_correction=[correction],
        samples=1,
    )
    rgb = render_image(job, 8, 8)[0][..., :3]
    cos = math.cos(0.5 * math.acos(0.01)) if correction else 0.5
    assert np.allclose(rgb, world * _schlick(orange, cos), rtol=2e-5), (rgb[0, 0], world * _schlick(orange, cos))


def test_bump_map_correction_must_be_booleans():
    vertices, indices = grid(2, size=4.0)
    with pytest.raises(ValueError, match="bump_map_correction"):
        make_job(vertices, indices, 8, 8, bump_map_correction=np.array([0.5], np.float32))


def _low_poly_sphere_job(terminator_offset, smooth=True, **kwargs):
    """A 12-segment sphere lit from the side (its terminator in view from above), shaded with
    smooth normals (the vertex directions) or its facets' own."""
    vertices, indices = uv_sphere((0.0, 0.0, 0.0), 1.0, 6, 12)
    corners = vertices[indices.reshape(-1)]
    if smooth:
        normals = corners / np.linalg.norm(corners, axis=1, keepdims=True)
    else:
        a, b, c = (corners[k::3] for k in range(3))
        facets = np.cross(b - a, c - a)
        normals = np.repeat(facets / np.linalg.norm(facets, axis=1, keepdims=True), 3, axis=0)
    offsets = (
        {} if terminator_offset is None else {"terminator_offset": np.full(len(indices), terminator_offset, np.float32)}
    )
    return make_job(
        vertices,
        indices,
        48,
        48,
        camera=ortho_down_camera(half_size=1.2),
        lights=[((3.0, 0.0, 0.4), (20.0, 20.0, 20.0))],
        corner_normals=normals.astype(np.float32),
        **offsets,
        **kwargs,
    )


def test_shadow_terminator_offset_lights_what_the_round_surface_sees():
    """On a coarse smooth-shaded sphere a light just below a facet's plane is above the round
    surface its normals describe: with a Geometry Offset the shadow ray leaves from that
    surface and gets past the facet's edge. So the offset only adds light (a convex sphere
    shadows nothing that its facets let through), near the terminator only, and on flat
    facets, whose round surface is the facet itself, it changes nothing."""
    images = {offset: render_image(_low_poly_sphere_job(offset, samples=1), 48, 48)[0] for offset in (None, 0.0, 0.1)}
    assert np.array_equal(images[None], images[0.0])
    gained = images[0.1][..., :3] - images[None][..., :3]
    assert gained.min() >= 0.0 and gained.max() > 0.0
    changed = np.abs(gained).max(axis=-1) > 0.0
    lit = images[None][..., :3].max(axis=-1) > 0.0
    # The terminator's rim: of the lit pixels, the few near the shadow's edge.
    assert 0 < changed.sum() < 0.25 * lit.sum(), (changed.sum(), lit.sum())
    flat = {
        offset: render_image(_low_poly_sphere_job(offset, smooth=False, samples=1), 48, 48)[0] for offset in (None, 0.1)
    }
    assert np.array_equal(flat[None], flat[0.1])


def test_emitters_light_a_coarse_smooth_sphere_alike_sampled_or_found_by_its_bounces():
    """A coarse smooth sphere of albedo 0.8 inside a uniformly emitting sphere, no lights.
    Its GI bounces, cosine-weighted about the bent normals, end where they fall below a
    facet (as in Cycles, so the mean is a little under 0.8), and its emitter samples there
    light nothing either: so the emitters sampled and weighed against the bounces, or found
    by the bounces alone, give the same light, with or without the shadow terminator offset
    (an emitter's light below a facet counted twice once made it 0.8 % brighter)."""
    inner_v, inner_i = uv_sphere((0.0, 0.0, 0.0), 1.0, 6, 12)
    outer_v, outer_i = uv_sphere((0.0, 0.0, 0.0), 20.0, 16, 32)
    vertices = np.concatenate([inner_v, outer_v]).astype(np.float32)
    indices = np.concatenate([inner_i, outer_i[:, ::-1] + len(inner_v)]).astype(np.uint32)
    corners = vertices[indices.reshape(-1)]
    normals = corners / np.linalg.norm(corners, axis=1, keepdims=True)
    inner = len(inner_i)
    normals[3 * inner :] *= -1.0  # the enclosure faces in
    material = np.concatenate([np.zeros(inner), np.ones(len(outer_i))]).astype(np.uint32)
    centres = (np.arange(32) + 0.5) / 32 * 2.4 - 1.2
    on_sphere = np.hypot(*np.meshgrid(centres, centres)) < 0.9

    def mean(offset, sampled):
        job = make_job(
            vertices,
            indices,
            32,
            32,
            camera=ortho_down_camera(half_size=1.2),
            base_colors=[(0.8, 0.8, 0.8), (0.0, 0.0, 0.0)],
            triangle_material=material,
            lights=[],
            emission=f32([(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)]),
            emission_sampling=[sampled, sampled],
            world_color=(0.0, 0.0, 0.0),
            corner_normals=normals.astype(np.float32),
            terminator_offset=np.concatenate([np.full(inner, offset), np.zeros(len(outer_i))]).astype(np.float32),
            gi_bounces=1,
            samples=64,
        )
        return render_image(job, 32, 32)[0][..., :3][on_sphere].mean()

    sampled, found, lifted = mean(0.0, True), mean(0.0, False), mean(0.1, True)
    # Sampling noise about 0.2 %.
    assert abs(sampled / found - 1.0) < 0.004 and abs(lifted / sampled - 1.0) < 0.002, (sampled, found, lifted)
    assert 0.78 < sampled < 0.8, sampled


def test_shadow_terminator_offset_with_non_finite_corner_normals_keeps_shadows():
    """Corner normals given through the API may be NaN (shading falls back to the facet's):
    the lift is then left out too, and a wall's shadow on the floor stays dark."""
    floor_v, floor_i = grid(8, size=2.0)
    vertices, indices = merge([(floor_v, floor_i), box((0.5, -2.0, 0.0), (0.6, 2.0, 0.5))])
    normals = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (3 * len(indices), 1))
    normals[: 3 * len(floor_i)] = np.nan
    job = make_job(
        vertices,
        indices,
        32,
        32,
        lights=[((20.0, 0.0, 0.5), (4000.0, 4000.0, 4000.0))],
        corner_normals=normals,
        terminator_offset=np.full(len(indices), 0.1, np.float32),
        world_color=(0.0, 0.0, 0.0),
    )
    rgb = render_image(job, 32, 32)[0][..., :3]
    x = ((np.arange(32) + 0.5) / 32 * 4.0 - 2.0)[None, :].repeat(32, axis=0)
    assert np.all(rgb[x < 0.3] == 0.0) and rgb[x > 0.8].min() > 0.0


@pytest.mark.parametrize("bad", ["too few", "above 1"])
def test_terminator_offset_must_be_one_factor_per_triangle(bad):
    vertices, indices = grid(2, size=4.0)
    offsets = np.full(3 if bad == "too few" else len(indices), 0.1 if bad == "too few" else 1.5, np.float32)
    with pytest.raises(ValueError, match="terminator_offset"):
        make_job(vertices, indices, 8, 8, terminator_offset=offsets)
