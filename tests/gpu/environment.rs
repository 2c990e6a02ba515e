//! Environment maps: the sampling distribution on the GPU against the map's
//! texels, and a sphere lit by the shared HDRI against a numerical integral.

use crate::common::{
    chi_square, chi_square_p_value, gpu, grand_mean, native, render_checked, settings,
};
use caustic::gpu::probe::Probe;
use caustic::gpu::scene::GpuScene;
use caustic::layout;
use caustic::render::RenderSettings;
use caustic::scene::{Environment, EnvironmentMap};
use glam::Vec3;
use std::f64::consts::PI;

fn studio() -> EnvironmentMap {
    // The HDRI as shipped (the product's studio adds a room's fill to it).
    let path = crate::common::repo("scenes/studio_small_03_1k.hdr");
    let mut map = EnvironmentMap::decode(&std::fs::read(path).unwrap(), "studio").unwrap();
    map.rotation_degrees = 40.0;
    map
}

fn sphere_scene(albedo: f32) -> caustic::scene::Scene {
    native(&format!(
        r#"{{
        "camera": {{ "position": [0, 0, 4], "look_at": [0, 0, 0], "vfov": 0.5 }},
        "materials": {{ "m": {{ "type": "diffuse", "albedo": [{albedo}, {albedo}, {albedo}] }} }},
        "shapes": [ {{ "type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m" }} ]
    }}"#
    ))
}

#[test]
fn environment_sampling_follows_the_map_and_reports_its_pdf() {
    let map = studio();
    let mut scene = sphere_scene(0.5);
    scene.environment = Environment::Map(map.clone());
    let scene_layout = layout::build(&scene).unwrap();
    let ctx = gpu();
    let gpu_scene = GpuScene::upload(&ctx, &scene_layout).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    let count = 400_000;
    let samples = probe
        .sample_environment(&ctx, &gpu_scene, &map, count, 3)
        .unwrap();

    // Expected: each texel's weight max(rgb) sin(theta), summed into coarse bins.
    let (bw, bh) = (32usize, 16usize);
    let (w, h) = (map.width as usize, map.height as usize);
    let mut expected = vec![0.0; bw * bh];
    let mut total = 0.0;
    for y in 0..h {
        let sin_theta = (PI * (y as f64 + 0.5) / h as f64).sin();
        for x in 0..w {
            let t = map.texels[y * w + x];
            let weight = t[0].max(t[1]).max(t[2]) as f64 * sin_theta;
            expected[(y * bh / h) * bw + x * bw / w] += weight;
            total += weight;
        }
    }
    expected.iter_mut().for_each(|e| *e *= count as f64 / total);
    let mut observed = vec![0.0; bw * bh];
    let mut mismatched = 0;
    for &(dir, pdf, radiance, pdf_again) in &samples {
        assert!((dir.length() - 1.0).abs() < 1e-4);
        assert!(pdf > 0.0, "a sample with pdf {pdf}");
        // A direction close to a texel's edge may land in the neighbour when
        // looked up again (lavapipe's acos/atan2 err by up to about 1e-4 rad): that
        // is allowed there, and only there.
        if (pdf / pdf_again - 1.0).abs() > 1e-3
            || (radiance - map.radiance(dir)).length() > 1e-3 * radiance.length().max(1e-3)
        {
            let (u, v) = map.direction_to_uv(dir);
            let edge = |t: f32| (t - t.round()).abs() < 0.05;
            assert!(
                edge(u * map.width as f32) || edge(v * map.height as f32),
                "pdf {pdf} vs {pdf_again} away from texel edges at {u}, {v}"
            );
            mismatched += 1;
        }
        let (u, v) = map.direction_to_uv(dir);
        let bx = ((u * bw as f32) as usize).min(bw - 1);
        let by = ((v * bh as f32) as usize).min(bh - 1);
        observed[by * bw + bx] += 1.0;
    }
    assert!(
        mismatched * 50 < samples.len(),
        "{mismatched} samples disagree with the pdf or radiance lookup"
    );
    // Pool bins the map leaves (nearly) dark.
    let (mut o, mut e) = (Vec::new(), Vec::new());
    let (mut po, mut pe) = (0.0, 0.0);
    for (a, b) in observed.iter().zip(&expected) {
        if *b < 5.0 {
            po += a;
            pe += b;
        } else {
            o.push(*a);
            e.push(*b);
        }
    }
    o.push(po);
    e.push(pe.max(5.0));
    let (stat, dof) = chi_square(&o, &e);
    let p = chi_square_p_value(stat, dof);
    assert!(
        p > 1e-4,
        "environment sampling: chi-square {stat:.1} with {dof} dof, p = {p:.2e}"
    );
}

/// Radiance leaving the point of a diffuse sphere of albedo a whose normal is
/// +z, lit only by the map (a convex object never shadows itself):
/// a / pi * sum over texels of L cos(theta_z) d omega.
fn expected_radiance(map: &EnvironmentMap, albedo: f64) -> f64 {
    let (w, h) = (map.width as usize, map.height as usize);
    let mut sum = 0.0;
    for y in 0..h {
        let v = (y as f64 + 0.5) / h as f64;
        let d_omega = (2.0 * PI / w as f64) * (PI / h as f64) * (PI * v).sin();
        for x in 0..w {
            let u = (x as f64 + 0.5) / w as f64;
            let dir = map.uv_to_direction(u as f32, v as f32);
            let cos = dir.z as f64;
            if cos > 0.0 {
                let t = map.texels[y * w + x];
                sum += (t[0] + t[1] + t[2]) as f64 / 3.0 * map.intensity as f64 * cos * d_omega;
            }
        }
    }
    albedo / PI * sum
}

fn lit_sphere(nee: bool) {
    let map = studio();
    let expected = expected_radiance(&map, 0.8);
    let mut scene = sphere_scene(0.8);
    scene.environment = Environment::Map(map);
    let s = RenderSettings {
        next_event_estimation: nee,
        ..settings(8, 8, if nee { 256 } else { 1024 })
    };
    let (film, _) = render_checked(&scene, s);
    let (m, se) = grand_mean(&film);
    // The 0.5 degree view sees normals within about 1.3 degrees of +z.
    let tolerance = 4.0 * se + 0.01 * expected;
    assert!(
        (m - expected).abs() <= tolerance,
        "nee {nee}: {m} +- {se}, expected {expected}"
    );
}

#[test]
fn the_studio_hdri_lights_a_diffuse_sphere_as_the_integral_predicts_with_nee() {
    lit_sphere(true);
}

#[test]
fn the_studio_hdri_lights_a_diffuse_sphere_as_the_integral_predicts_with_bsdf_sampling() {
    lit_sphere(false);
}

#[test]
fn rotation_turns_the_map_about_the_vertical() {
    let mut map = studio();
    let d = Vec3::new(0.3, 0.5, -0.8).normalize();
    map.rotation_degrees = 0.0;
    let before = map.radiance(d);
    map.rotation_degrees = 90.0;
    let turned = glam::Quat::from_rotation_y(-90f32.to_radians()) * d;
    assert!((map.radiance(turned) - before).length() < 1e-6 * before.length().max(1.0) + 1e-6);
}
