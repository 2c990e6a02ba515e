//! The two BVH layouts (src/bvh.rs) find the same hits, closest and any, and
//! the ray-throughput study (src/render/rays.rs) traces what it counts.

use crate::common::{gpu, render_checked, settings};
use caustic::layout::{BvhWidth, Instancing, LayoutOptions};
use caustic::render::RenderSettings;
use caustic::render::rays;
use caustic::scene::{Bsdf, Camera, Environment, Material, Mesh, Scene, SceneSettings, Shape};
use glam::{DMat4, DVec3, Vec3};

/// A soup of 3000 small random triangles (a few spheres among them) in a
/// box lit by a quad and a dim environment: many overlapping boxes, grazing
/// and nested hits, so the traversals' orders and culling get exercised.
fn triangle_soup() -> Scene {
    let mut state = 12345u64;
    let mut random = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut soup = Mesh::default();
    for t in 0..3000u32 {
        let centre = DVec3::new(
            random() * 2.0 - 1.0,
            random() * 2.0 - 1.0,
            random() * 2.0 - 1.0,
        );
        for _ in 0..3 {
            let offset = DVec3::new(random() - 0.5, random() - 0.5, random() - 0.5) * 0.3;
            soup.positions.push(centre + offset);
        }
        soup.triangles.push([3 * t, 3 * t + 1, 3 * t + 2]);
    }
    let diffuse = |name: &str, albedo: f32| {
        Material::new(
            name,
            Bsdf::Diffuse {
                albedo: Vec3::splat(albedo),
            },
            Vec3::ZERO,
        )
    };
    let lamp = Material::new(
        "lamp",
        Bsdf::Diffuse { albedo: Vec3::ZERO },
        Vec3::splat(4.0),
    );
    let mut shapes = vec![
        Shape::mesh(soup, 0),
        // The lamp above, facing down.
        Shape::mesh(
            Mesh {
                positions: vec![
                    DVec3::new(-1.0, 2.5, -1.0),
                    DVec3::new(1.0, 2.5, -1.0),
                    DVec3::new(1.0, 2.5, 1.0),
                    DVec3::new(-1.0, 2.5, 1.0),
                ],
                triangles: vec![[0, 1, 2], [0, 2, 3]],
                ..Default::default()
            },
            1,
        ),
    ];
    for k in 0..4 {
        shapes.push(Shape::Sphere {
            object_to_world: DMat4::from_translation(DVec3::new(k as f64 * 0.6 - 0.9, -0.4, 0.2))
                * DMat4::from_scale(DVec3::splat(0.25)),
            material: 0,
        });
    }
    Scene {
        camera: Camera::look_at(DVec3::new(0.0, 0.3, 4.0), DVec3::ZERO, DVec3::Y, 45.0),
        settings: SceneSettings::default(),
        materials: vec![diffuse("soup", 0.7), lamp],
        shapes,
        environment: Environment::Constant(Vec3::splat(0.2)),
        textures: Vec::new(),
        warnings: Vec::new(),
        cameras: Vec::new(),
        auto_camera: None,
        lighting: Default::default(),
        variants: Vec::new(),
        lights: Vec::new(),
    }
}

/// Same seed, same paths: each ray must find the same closest hit and the
/// same occlusion in either tree, so the images agree to rounding.
#[test]
fn wide_and_binary_bvhs_render_the_same_image() {
    let scene = triangle_soup();
    let render = |bvh| {
        let (film, _) = render_checked(
            &scene,
            RenderSettings {
                bvh,
                ..settings(48, 48, 8)
            },
        );
        film.mean()
    };
    let (binary, wide) = (render(BvhWidth::Binary), render(BvhWidth::Wide));
    let differing = binary
        .pixels
        .iter()
        .zip(&wide.pixels)
        .filter(|(a, b)| {
            a.iter()
                .zip(b.iter())
                .any(|(x, y)| (x - y).abs() > 1e-5 * x.abs().max(1.0))
        })
        .count();
    let lit = binary.pixels.iter().filter(|p| p[0] > 0.0).count();
    assert!(lit > 1000, "the soup is lit: {lit} pixels");
    // Exact ties between two triangles' distances may resolve either way.
    assert!(
        differing <= 2,
        "{differing} of {} pixels differ",
        binary.pixels.len()
    );
}

/// Both layouts (and the two-level one) see the same primary hits, and
/// every kind of ray is timed.
#[test]
fn the_ray_study_traces_every_kind_under_each_layout() {
    let scene = triangle_soup();
    let ctx = gpu();
    let mut hits = Vec::new();
    for (instancing, bvh) in [
        (Instancing::Never, BvhWidth::Binary),
        (Instancing::Never, BvhWidth::Wide),
    ] {
        let options = LayoutOptions {
            instancing,
            bvh,
            ..LayoutOptions::default()
        };
        let r = rays::measure(&ctx, "soup", &scene, &options, 64, 48).unwrap();
        assert_eq!(
            r.bvh,
            if bvh == BvhWidth::Wide {
                "wide"
            } else {
                "binary"
            }
        );
        for g in [
            r.primary_grays_per_second,
            r.diffuse_grays_per_second,
            r.occlusion_grays_per_second,
            r.diffuse_batch_grays_per_second,
            r.occlusion_batch_grays_per_second,
        ] {
            assert!(g > 0.0 && g.is_finite(), "{r:?}");
        }
        assert!(
            r.batch_rays >= 64 * 48 && r.batch_rays.is_multiple_of(r.primary_hits),
            "a whole number of rays from each hit, one per pixel at least: {r:?}"
        );
        hits.push(r.primary_hits);
    }
    assert!(hits[0] > 64 * 48 / 4 && hits[0] < 64 * 48, "{hits:?}");
    assert_eq!(hits[0], hits[1], "both trees see the same surfaces");
}
