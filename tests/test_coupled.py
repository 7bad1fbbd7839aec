"""The coupled strategy: every ray type, routed per the paper's Fig. 5 with 4-wide SIMD
and to the BVH's wide packets where they measured faster with 8 or 16 lanes, gives the
same image as one tree for everything; trees are built only when a ray type needs them;
and the secondary, AO and GI estimates are the right ones."""

import numpy as np
import pytest
from meshes import grid, sphere
from render_inputs import make_job, ortho_down_camera, render_image

import tandem_core
from tools.scenes import box, merge

STRATEGIES = ("coupled", "bvh", "bsp")


def perspective_camera(position, target, fov_tan=0.6):
    position = np.array(position, np.float32)
    back = position - np.array(target, np.float32)
    back /= np.linalg.norm(back)
    right = np.cross([0, 0, 1], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return {
        "position": position,
        "right": right.astype(np.float32),
        "up": up.astype(np.float32),
        "back": back.astype(np.float32),
        "window": np.array([-fov_tan, fov_tan, -fov_tan, fov_tan], np.float32),
        "clip_start": 0.01,
        "clip_end": 1000.0,
    }


def showcase():
    """A floor (diffuse), a mirror wall (coplanar triangles, one material), a glass
    sphere, a diffuse box and an emissive panel: every ray type occurs."""
    floor_v, floor_i = grid(16, size=6.0)
    mirror_v, mirror_i = grid(8, size=3.0)
    mirror_v = mirror_v[:, [2, 0, 1]] + np.array([4.0, 0.0, 3.0], np.float32)  # the x = 4 plane
    parts = [
        (floor_v, floor_i),
        (mirror_v, mirror_i),
        sphere((0.0, -1.0, 1.2), 1.0, 16, 32),
        box((-2.5, 1.0, 0.0), (-1.0, 2.5, 1.5)),
        box((-1.0, -4.5, 2.5), (1.0, -4.4, 3.5)),
    ]
    materials = np.concatenate([np.full(len(i), k, np.uint32) for k, (_, i) in enumerate(parts)])
    vertices, indices = merge(parts)
    return vertices, indices, materials


SHOWCASE_MATERIALS = {
    "base_colors": [(0.6, 0.6, 0.6), (0.9, 0.9, 0.9), (1.0, 1.0, 1.0), (0.7, 0.3, 0.2), (0.0, 0.0, 0.0)],
    "metallic": [0.0, 1.0, 0.0, 0.0, 0.0],
    "transmission": [0.0, 0.0, 1.0, 0.0, 0.0],
    "ior": [1.45, 1.45, 1.5, 1.45, 1.45],
    "emission": [(0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (4.0, 4.0, 3.0)],
}


def render_showcase(strategy, threads=1, tile_size=32, size=64, **overrides):
    vertices, indices, materials = showcase()
    metallic = overrides.pop("metallic", SHOWCASE_MATERIALS["metallic"])
    transmission = overrides.pop("transmission", SHOWCASE_MATERIALS["transmission"])
    ior = overrides.pop("ior", SHOWCASE_MATERIALS["ior"])
    options = {"samples": 2, "max_depth": 2, "ao_samples": 4, "ao_distance": 3.0, "gi_bounces": 1} | overrides
    job = make_job(
        vertices,
        indices,
        size,
        size,
        camera=perspective_camera((-5.0, -6.0, 4.0), (1.0, 0.0, 1.0)),
        lights=[((0.0, -2.0, 5.0), (40.0, 40.0, 40.0)), ((-3.0, 3.0, 4.0), (20.0, 15.0, 10.0))],
        base_colors=SHOWCASE_MATERIALS["base_colors"],
        triangle_material=materials,
        metallic=np.array(metallic, np.float32),
        transmission=np.array(transmission, np.float32),
        ior=np.array(ior, np.float32),
        emission=np.array(SHOWCASE_MATERIALS["emission"], np.float32),
        strategy=strategy,
        threads=threads,
        tile_size=tile_size,
        **options,
    )
    image, _ = render_image(job, size, size)
    return image, job.stats()


@pytest.fixture(scope="module")
def showcase_renders():
    return {s: render_showcase(s) for s in STRATEGIES}


def test_all_strategies_render_the_same_image(showcase_renders):
    reference, _ = showcase_renders["bvh"]
    assert np.isfinite(reference).all() and reference[..., :3].max() > 0.0
    for strategy in ("coupled", "bsp"):
        image, _ = showcase_renders[strategy]
        assert np.array_equal(image, reference), strategy


def _routes(stats):
    return {name: {(r["tree"], r["mode"]) for r in t["routes"]} for name, t in stats["ray_types"].items()}


def _coupled_route(ray_type, coherent):
    return tandem_core.route("coupled", ray_type, coherent)


def test_coupled_routes_each_ray_type_as_its_dispatcher_says(showcase_renders):
    """Every ray type takes the coupled routes of the kernels in use (tandem_core.route),
    and the trees built are exactly those the routes need."""
    _, stats = showcase_renders["coupled"]
    types = stats["ray_types"]
    assert set(types) == {"primary", "shadow", "secondary", "ao", "gi"}
    assert all(t["rays"] > 0 and t["seconds"] > 0 for t in types.values())
    routes = _routes(stats)
    assert routes["primary"] == {_coupled_route("primary", True)}
    assert routes["ao"] == {_coupled_route("ao", False)}
    assert routes["gi"] == {_coupled_route("gi", False)}
    # The mirror wall is one homogeneous surface: its reflections stay coherent bundles;
    # the sphere's reflections and refractions are incoherent.
    for ray_type in ("secondary", "shadow"):
        assert routes[ray_type] == {_coupled_route(ray_type, True), _coupled_route(ray_type, False)}
    used = {tree for per_type in routes.values() for tree, _ in per_type}
    assert {tree for tree in ("bvh", "bsp") if stats["trees"][tree]["built"]} == used
    # Every ray type is traced: only light shapes (its lights are points), transparent
    # shadows (no alpha material), the tables no material needs, the render passes it was
    # not asked for, and a tree no route needs are left out.
    left_out = [
        "light shapes: no light has a size",
        "transparent shadows: no material has alpha below 1",
        "metal albedo table: no rough metal or specular layer with Multiscatter GGX",
        "glass albedo table: no rough glass with Multiscatter GGX",
        "specular layer table: no diffuse base under a specular layer",
        "depth pass: off",
        "normal pass: off",
        "AO pass: off (no AO rays are traced for it)",
    ]
    assert [reason for reason in stats["left_out"] if " tree: " not in reason] == left_out
    assert any(reason.startswith("bsp tree: ") for reason in stats["left_out"]) == ("bsp" not in used)


def test_coupled_routes_are_figure_5_with_4_wide_simd(restore_isa):
    """With the SSE4.2 kernels (4 lanes) the coupled routes are the paper's Fig. 5: bundles
    on the BVH, every other ray as 2x2 packets on the BSP, and both trees built."""
    tandem_core.use_isa("sse42")
    _, stats = render_showcase("coupled")
    routes = _routes(stats)
    assert routes["primary"] == {("bvh", "bundle")}
    assert routes["ao"] == {("bsp", "simd")} and routes["gi"] == {("bsp", "simd")}
    assert routes["secondary"] == {("bvh", "bundle"), ("bsp", "simd")}
    assert routes["shadow"] == {("bvh", "bundle"), ("bsp", "simd")}
    assert stats["trees"]["bvh"]["built"] and stats["trees"]["bsp"]["built"]
    assert stats["trees"]["bsp"]["bytes"] > 0


def test_coupled_uses_the_wide_packets_where_they_measured_faster(restore_isa):
    """With 8 lanes (AVX2) incoherent rays take the BVH's 8-ray packets and bundles stay
    bundles; with 16 lanes (AVX-512) every ray type takes the 16-ray packets, and a coupled
    render builds no BSP. Same image as every other ISA and strategy."""
    reference, _ = render_showcase("bvh")
    for isa, width in (("avx2", 8), ("avx512", 16)):
        if isa not in tandem_core.build_info()["isa_supported"]:
            continue
        tandem_core.use_isa(isa)
        image, stats = render_showcase("coupled")
        assert np.array_equal(image, reference), isa
        routes = _routes(stats)
        assert routes["ao"] == {("bvh", "wide")} and routes["gi"] == {("bvh", "wide")}
        if width == 16:
            assert all(per_type == {("bvh", "wide")} for per_type in routes.values())
            assert not stats["trees"]["bsp"]["built"]
            assert any("bsp tree" in reason for reason in stats["left_out"])
        else:
            assert routes["primary"] == {("bvh", "bundle")}
            assert routes["secondary"] == {("bvh", "bundle"), ("bvh", "wide")}


@pytest.mark.parametrize("strategy", ["bvh", "bsp"])
def test_single_tree_strategies_build_only_their_tree(showcase_renders, strategy):
    _, stats = showcase_renders[strategy]
    other = "bsp" if strategy == "bvh" else "bvh"
    assert stats["trees"][strategy]["built"] and not stats["trees"][other]["built"]
    assert all(r["tree"] == strategy for t in stats["ray_types"].values() for r in t["routes"])
    assert {r["mode"] for r in stats["ray_types"]["primary"]["routes"]} == {"bundle"}


def test_image_does_not_depend_on_threads_or_tiles(showcase_renders):
    reference, _ = showcase_renders["coupled"]
    for threads, tile in ((2, 32), (2, 24), (1, 16)):
        image, _ = render_showcase("coupled", threads=threads, tile_size=tile)
        assert np.array_equal(image, reference), (threads, tile)


def test_diffuse_scene_without_ao_or_gi_never_builds_the_bsp():
    vertices, indices, _ = showcase()
    job = make_job(vertices, indices, 32, 32, camera=perspective_camera((-5, -6, 4), (1, 0, 1)), samples=1)
    render_image(job, 32, 32)
    stats = job.stats()
    assert stats["trees"]["bvh"]["built"] and not stats["trees"]["bsp"]["built"]
    assert set(stats["ray_types"]) == {"primary", "shadow"}
    left_out = " | ".join(stats["left_out"])
    for reason in ("secondary rays", "AO rays", "GI rays", "bsp tree"):
        assert reason in left_out


def test_no_lights_means_no_shadow_rays():
    vertices, indices, _ = showcase()
    job = make_job(vertices, indices, 16, 16, camera=perspective_camera((-5, -6, 4), (1, 0, 1)), lights=[])
    render_image(job, 16, 16)
    stats = job.stats()
    assert "shadow" not in stats["ray_types"] and stats["shadow_rays"] == 0
    assert any("no lights" in reason for reason in stats["left_out"])


def test_ao_only_builds_the_trees_the_dispatch_requires(restore_isa):
    """Primary and AO rays only: the trees built are those of their routes (both with
    4-wide SIMD, Fig. 5; the BVH alone where wide packets take the AO rays)."""
    vertices, indices, _ = showcase()
    for isa in tandem_core.build_info()["isa_supported"]:
        tandem_core.use_isa(isa)
        job = make_job(
            vertices, indices, 32, 32, camera=perspective_camera((-5, -6, 4), (1, 0, 1)), lights=[], ao_samples=4
        )
        render_image(job, 32, 32)
        stats = job.stats()
        assert set(stats["ray_types"]) == {"primary", "ao"}
        needed = {_coupled_route("primary", True)[0], _coupled_route("ao", False)[0]}
        assert {tree for tree in ("bvh", "bsp") if stats["trees"][tree]["built"]} == needed, isa
        if isa == "sse42":
            assert needed == {"bvh", "bsp"}


def _open_plane_job(**kwargs):
    vertices, indices = grid(8, size=5.0)
    return make_job(vertices, indices, 16, 16, lights=[], world_color=(0.2, 0.4, 0.8), **kwargs)


@pytest.mark.parametrize("option", [{"ao_samples": 8}, {"gi_bounces": 2}])
def test_open_plane_under_the_world_receives_albedo_times_world(option):
    """Nothing occludes a plane from the sky, so AO and one GI bounce both see the whole
    world: the plane's radiance is exactly albedo * world colour."""
    job = _open_plane_job(albedo=(0.5, 0.25, 1.0), **option)
    image, _ = render_image(job, 16, 16)
    assert np.allclose(image[..., :3], np.array([0.5, 0.25, 1.0]) * [0.2, 0.4, 0.8], rtol=1e-6)


def test_glass_sheet_conserves_energy_and_mirror_shows_the_world():
    """Fresnel reflection up and refraction down through a one-sided glass sheet both
    escape to the world, so the sheet shows exactly the world colour; a white mirror too."""
    for material in (
        {"transmission": np.ones(1, np.float32), "ior": np.full(1, 1.5, np.float32)},
        {"metallic": np.ones(1, np.float32)},
    ):
        job = _open_plane_job(albedo=(1.0, 1.0, 1.0), **material)
        image, _ = render_image(job, 16, 16)
        assert np.allclose(image[..., :3], [0.2, 0.4, 0.8], rtol=1e-5), material


def test_glass_reflects_four_percent_at_normal_incidence():
    """Under a white sky, a glass sheet over a black floor shows only its Fresnel
    reflection: ((n - 1) / (n + 1))^2 = 4 % for n = 1.5."""
    vertices, indices = grid(8, size=5.0)
    # A black floor under the glass absorbs the refracted rays.
    under_v, under_i = grid(8, size=5.0, z=-1.0)
    verts, inds = merge([(vertices, indices), (under_v, under_i)])
    materials = np.concatenate([np.zeros(len(indices), np.uint32), np.ones(len(under_i), np.uint32)])
    job = make_job(
        verts,
        inds,
        16,
        16,
        lights=[],
        world_color=(1.0, 1.0, 1.0),
        base_colors=[(1.0, 1.0, 1.0), (0.0, 0.0, 0.0)],
        triangle_material=materials,
        transmission=np.array([1.0, 0.0], np.float32),
        ior=np.array([1.5, 1.45], np.float32),
    )
    image, _ = render_image(job, 16, 16)
    assert np.allclose(image[..., :3], ((1.5 - 1) / (1.5 + 1)) ** 2, rtol=1e-5)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"strategy": "kd"}, "strategy"),
        ({"max_depth": 9}, "max_depth"),
        ({"ao_samples": 100000}, "ao_samples"),
        ({"ao_distance": 0.0}, "ao_distance"),
        ({"metallic": np.full(1, 2.0, np.float32)}, "metallic"),
        ({"ior": np.full(1, 0.5, np.float32)}, "ior"),
        ({"emission": np.full((1, 3), -1.0, np.float32)}, "emission"),
    ],
)
def test_bad_trace_options_raise_value_error(override, message):
    vertices, indices = grid(2)
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, 8, 8, camera=ortho_down_camera(), **override)
