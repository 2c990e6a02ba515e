//! Lights: the table next-event estimation picks lights from by emitted
//! power (area lights, i.e. emitting primitives, and punctual lights), as
//! a CDF, with each light's probability stored beside it.

use super::geometry::GpuPrimInfo;
use crate::scene::{PunctualKind, PunctualLight, Scene};
use bytemuck::{Pod, Zeroable};
use glam::{DVec3, Vec3};

/// `LightEntry` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuLight {
    pub cdf: f32,
    pub prim: u32,
}

/// `GpuLight::prim` with this bit names a punctual light, not a primitive.
pub const PUNCTUAL_LIGHT: u32 = 1 << 31;
pub const PUNCTUAL_POINT: u32 = 0;
pub const PUNCTUAL_SPOT: u32 = 1;
pub const PUNCTUAL_DIRECTIONAL: u32 = 2;

/// `PunctualLight` in shaders/lights.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuPunctualLight {
    pub position: [f32; 3],
    pub kind: u32,
    /// Unit direction the light shines along.
    pub direction: [f32; 3],
    /// 0: no range window.
    pub range: f32,
    pub intensity: [f32; 3],
    /// Probability of picking this light (set with the light CDF).
    pub pmf: f32,
    /// Spot falloff: saturate(cos * scale + offset)^2, as the extension's
    /// reference implementation computes it.
    pub cone_scale: f32,
    pub cone_offset: f32,
    pub _pad: [f32; 2],
}

/// The light table over the primitives' powers (`power`, in leaf order,
/// setting their `light_pmf` in `info`) and the scene's punctual lights;
/// the punctual array padded to one element when empty.
pub(super) fn lay_out(
    scene: &Scene,
    origin: DVec3,
    power: &[f64],
    info: &mut [GpuPrimInfo],
) -> (Vec<GpuLight>, Vec<GpuPunctualLight>) {
    let mut punctual = punctual_lights(scene, origin);
    // A directional light's power: its irradiance over the disc the
    // scene's bounding sphere casts (the bounds walk every vertex: only
    // when there is such a light).
    let directional = scene
        .lights
        .iter()
        .any(|l| l.kind == PunctualKind::Directional);
    let scene_radius = if directional {
        scene
            .bounds()
            .map_or(1.0, |(lo, hi)| 0.5 * (hi - lo).length().max(1e-6))
    } else {
        1.0
    };
    let punctual_power: Vec<f64> = scene
        .lights
        .iter()
        .map(|l| punctual_power(l, scene_radius))
        .collect();
    let total: f64 = power.iter().chain(&punctual_power).sum();
    let mut lights = Vec::new();
    if total > 0.0 {
        let mut running = 0.0;
        for (slot, &p) in power.iter().enumerate() {
            if p > 0.0 {
                running += p;
                info[slot].light_pmf = (p / total) as f32;
                lights.push(GpuLight {
                    cdf: (running / total) as f32,
                    prim: slot as u32,
                });
            }
        }
        for (i, &p) in punctual_power.iter().enumerate() {
            if p > 0.0 {
                running += p;
                punctual[i].pmf = (p / total) as f32;
                lights.push(GpuLight {
                    cdf: (running / total) as f32,
                    prim: PUNCTUAL_LIGHT | i as u32,
                });
            }
        }
        // The last entry must catch every u in [0, 1) despite rounding.
        if let Some(last) = lights.last_mut() {
            last.cdf = 1.0;
        }
    }
    if punctual.is_empty() {
        punctual.push(GpuPunctualLight::zeroed());
    }
    (lights, punctual)
}

/// The scene's punctual lights in the rebased frame (pmf set later).
fn punctual_lights(scene: &Scene, origin: DVec3) -> Vec<GpuPunctualLight> {
    scene
        .lights
        .iter()
        .map(|l| {
            let (kind, cone_scale, cone_offset) = match l.kind {
                PunctualKind::Point => (PUNCTUAL_POINT, 0.0, 1.0),
                PunctualKind::Directional => (PUNCTUAL_DIRECTIONAL, 0.0, 1.0),
                PunctualKind::Spot {
                    inner_cone,
                    outer_cone,
                } => {
                    let scale = 1.0 / (inner_cone.cos() - outer_cone.cos()).max(1e-3);
                    (PUNCTUAL_SPOT, scale, -outer_cone.cos() * scale)
                }
            };
            GpuPunctualLight {
                position: (l.position - origin).as_vec3().to_array(),
                kind,
                direction: l.direction.as_vec3().to_array(),
                range: l.range.unwrap_or(0.0) as f32,
                intensity: l.intensity.to_array(),
                pmf: 0.0,
                cone_scale: cone_scale as f32,
                cone_offset: cone_offset as f32,
                _pad: [0.0; 2],
            }
        })
        .collect()
}

/// Emitted power (luminance) for picking lights: a point light's 4 pi I, a
/// spot's I times its cone's solid angle (to the middle of the falloff), a
/// directional light's irradiance over the disc of a sphere of
/// `scene_radius`.
fn punctual_power(light: &PunctualLight, scene_radius: f64) -> f64 {
    use std::f64::consts::PI;
    luminance(light.intensity)
        * match light.kind {
            PunctualKind::Point => 4.0 * PI,
            PunctualKind::Spot {
                inner_cone,
                outer_cone,
            } => 2.0 * PI * (1.0 - 0.5 * (inner_cone.cos() + outer_cone.cos())),
            PunctualKind::Directional => PI * scene_radius * scene_radius,
        }
}

/// Rec. 709 luminance, the weight lights are picked by.
pub(super) fn luminance(c: Vec3) -> f64 {
    (0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z) as f64
}
