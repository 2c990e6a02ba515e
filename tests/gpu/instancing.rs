//! Meshes placed several times are stored once and traced through their own
//! BVH: the image must be the one the world-space copies give.

use crate::common::{load, render_checked, repo, settings};
use caustic::integrator::IntegratorKind;
use caustic::layout::{self, BvhWidth, Instancing, LayoutOptions};
use caustic::render::RenderSettings;
use caustic::scene::{Mesh, Scene, Shape};
use glam::{DMat4, DQuat, DVec3};
use std::sync::Arc;

/// A smooth octahedron (vertex normals point away from its centre).
fn octahedron() -> Mesh {
    let positions = vec![
        DVec3::X,
        DVec3::NEG_X,
        DVec3::Y,
        DVec3::NEG_Y,
        DVec3::Z,
        DVec3::NEG_Z,
    ];
    let mut triangles = Vec::new();
    for (a, b) in [(0, 4), (4, 1), (1, 5), (5, 0)] {
        triangles.push([a, b, 2]);
        triangles.push([b, a, 3]);
    }
    Mesh {
        normals: Some(positions.clone()),
        positions,
        triangles,
        ..Default::default()
    }
}

/// The glass-and-mirror Cornell box with one octahedron placed three times:
/// rotated, squashed and mirrored (which reverses its winding), in glass and
/// a diffuse material, so inside and outside must survive every placement.
fn scene() -> Scene {
    let mut scene = load(&repo("scenes/cornell_box.json"));
    let material = |name: &str| scene.materials.iter().position(|m| m.name == name).unwrap();
    let (glass, red) = (material("glass"), material("red"));
    let mesh = Arc::new(octahedron());
    let placements = [
        (
            DMat4::from_scale_rotation_translation(
                DVec3::splat(0.2),
                DQuat::from_rotation_y(0.7),
                DVec3::new(-0.5, 1.5, 0.2),
            ),
            glass,
        ),
        (
            DMat4::from_translation(DVec3::new(0.1, 1.1, 0.3))
                * DMat4::from_scale(DVec3::new(0.3, 0.12, 0.2)),
            red,
        ),
        (
            DMat4::from_translation(DVec3::new(0.5, 1.5, 0.1))
                * DMat4::from_rotation_z(0.4)
                * DMat4::from_scale(DVec3::new(-0.18, 0.25, 0.18)),
            glass,
        ),
    ];
    for (object_to_world, material) in placements {
        scene.shapes.push(Shape::Mesh {
            mesh: mesh.clone(),
            object_to_world,
            material,
        });
    }
    scene
}

#[test]
fn shared_meshes_are_stored_once_unless_instancing_is_off() {
    let scene = scene();
    let octahedra = 3 * 8;
    let cornell = scene.triangle_count() - octahedra;
    let always = LayoutOptions {
        instancing: Instancing::Always,
        ..LayoutOptions::default()
    };
    // 16 triangles saved: not worth a second BVH level by default.
    assert_eq!(layout::build(&scene).unwrap().instance_count, 0);
    let instanced = layout::build_with(&scene, &always).unwrap();
    assert_eq!(instanced.instance_count, 3);
    assert_eq!(instanced.triangle_count, cornell + 8);
    let flat = layout::build_with(
        &scene,
        &LayoutOptions {
            instancing: Instancing::Never,
            ..LayoutOptions::default()
        },
    )
    .unwrap();
    assert_eq!(flat.instance_count, 0);
    assert_eq!(flat.triangle_count, cornell + octahedra);
    // An emitting placement is a light of its own: it stays in world space.
    let mut lit = scene.clone();
    let light = lit
        .materials
        .iter()
        .position(|m| m.name == "light")
        .unwrap();
    let Some(Shape::Mesh { material, .. }) = lit.shapes.last_mut() else {
        unreachable!()
    };
    *material = light;
    let lit = layout::build_with(&lit, &always).unwrap();
    assert_eq!(lit.instance_count, 2);
    assert_eq!(lit.triangle_count, cornell + 2 * 8);
}

/// In either BVH layout's two-level tree.
#[test]
fn instances_render_what_world_space_copies_render() {
    for bvh in [BvhWidth::Wide, BvhWidth::Binary] {
        instances_render_what_world_space_copies_render_with(bvh);
    }
}

fn instances_render_what_world_space_copies_render_with(bvh: BvhWidth) {
    let scene = scene();
    let base = RenderSettings {
        instancing: Instancing::Always,
        bvh,
        ..settings(48, 48, 16)
    };
    let flat_settings = RenderSettings {
        instancing: Instancing::Never,
        ..base.clone()
    };
    let (instanced, stats) = render_checked(&scene, base.clone());
    let (flat, flat_stats) = render_checked(&scene, flat_settings);
    assert!(stats.scene_bytes < flat_stats.scene_bytes);
    // Same seed, same paths up to rounding in the instance transforms.
    let (a, b) = (instanced.mean(), flat.mean());
    let differing = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .filter(|(p, q)| (0..3).any(|c| (p[c] - q[c]).abs() > 1e-3 * (1.0 + q[c].abs())))
        .count();
    assert!(
        differing * 100 <= a.pixels.len(),
        "{bvh:?}: {differing} of {} pixels differ",
        a.pixels.len()
    );
    // The wavefront carries the hit's instance between its kernels.
    let (wave, _) = render_checked(
        &scene,
        RenderSettings {
            integrator: IntegratorKind::Wavefront,
            ..base
        },
    );
    let same = wave
        .mean()
        .pixels
        .iter()
        .zip(&a.pixels)
        .filter(|(p, q)| (0..3).all(|c| (p[c] - q[c]).abs() <= 1e-4 * (1.0 + q[c].abs())))
        .count();
    assert!(
        same * 100 >= 99 * a.pixels.len(),
        "{bvh:?}: wavefront vs megakernel: {same} pixels agree"
    );
}
