//! The only place that lays scene data out for the shaders. Each struct here
//! has one WGSL twin (named in its doc comment) with the same field order.
//!
//! The world is rebased to the camera in f64 before conversion to f32, so a
//! scene far from the origin keeps full precision near the viewer.

use crate::bvh;
use crate::scene::{Bsdf, Camera, Environment, EnvironmentMap, Scene, Shape};
use anyhow::Result;
use bytemuck::{Pod, Zeroable};
use glam::{DMat4, DVec3, Vec3, Vec3A};
use obvhs::aabb::Aabb;
use std::time::Duration;

/// `BvhNode` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuBvhNode {
    pub min: [f32; 3],
    pub prim_count: u32,
    pub max: [f32; 3],
    pub first: u32,
}

pub const PRIM_TRIANGLE: u32 = 0;
pub const PRIM_SPHERE: u32 = 1;
pub const NO_VERTEX_NORMALS: u32 = u32::MAX;

/// `PrimInfo` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuPrimInfo {
    pub kind: u32,
    pub material: u32,
    pub normals: u32,
    pub light_pmf: f32,
}

pub const MAT_DIFFUSE: u32 = 0;
pub const MAT_MIRROR: u32 = 1;
pub const MAT_MIRROR_SCHLICK: u32 = 2;
pub const MAT_DIELECTRIC: u32 = 3;
pub const MAT_GLTF_PBR: u32 = 4;

/// `Material` in shaders/material.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GpuMaterial {
    pub base: [f32; 3],
    pub kind: u32,
    pub emission: [f32; 3],
    pub ior: f32,
    pub specular_color: [f32; 3],
    pub specular: f32,
    pub metallic: f32,
    pub alpha: f32,
    pub _pad: [f32; 2],
}

/// `LightEntry` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuLight {
    pub cdf: f32,
    pub prim: u32,
}

/// `Camera` in shaders/camera.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, Default)]
pub struct GpuCamera {
    pub origin: [f32; 3],
    pub lens_radius: f32,
    pub right: [f32; 3],
    pub focus_distance: f32,
    pub up: [f32; 3],
    pub _pad0: f32,
    pub forward: [f32; 3],
    pub _pad1: f32,
}

impl GpuCamera {
    /// The camera for an image of the given aspect ratio (width / height), in
    /// the rebased frame where the camera sits at `origin`.
    pub fn new(camera: &Camera, origin: DVec3, aspect: f64) -> Self {
        let f = camera.forward.normalize();
        let right = f.cross(camera.up).normalize();
        let up = right.cross(f);
        let tan_half = (camera.vfov_degrees.to_radians() * 0.5).tan();
        let v = |d: DVec3| d.as_vec3().to_array();
        GpuCamera {
            origin: v(camera.position - origin),
            lens_radius: camera.aperture_radius as f32,
            right: v(right * tan_half * aspect),
            focus_distance: camera.focus_distance as f32,
            up: v(up * tan_half),
            _pad0: 0.0,
            forward: v(f),
            _pad1: 0.0,
        }
    }
}

/// Everything the GPU scene uploads, on the CPU.
pub struct SceneLayout {
    pub nodes: Vec<GpuBvhNode>,
    /// Three vec4 per primitive, in BVH leaf order.
    pub geometry: Vec<[f32; 4]>,
    pub info: Vec<GpuPrimInfo>,
    pub normals: Vec<[f32; 4]>,
    pub materials: Vec<GpuMaterial>,
    pub lights: Vec<GpuLight>,
    /// World-space point that became the origin (the camera position).
    pub origin: DVec3,
    pub triangle_count: usize,
    pub sphere_count: usize,
    pub bvh_build_time: Duration,
    /// Environment map texels (rgb, padded) and sampling CDFs; one zero
    /// element each without a map.
    pub env_texels: Vec<[f32; 4]>,
    pub env_cdf: Vec<f32>,
}

impl SceneLayout {
    pub fn light_count(&self) -> u32 {
        self.lights.len() as u32
    }

    pub fn prim_count(&self) -> usize {
        self.info.len()
    }
}

pub fn gpu_material(bsdf: &Bsdf, emission: Vec3) -> GpuMaterial {
    let simple = |base: Vec3, kind: u32, ior: f32| GpuMaterial {
        base: base.to_array(),
        kind,
        emission: emission.to_array(),
        ior,
        specular_color: [1.0; 3],
        specular: 1.0,
        metallic: 0.0,
        alpha: 1.0,
        _pad: [0.0; 2],
    };
    match *bsdf {
        Bsdf::Diffuse { albedo } => simple(albedo, MAT_DIFFUSE, 1.0),
        Bsdf::Mirror { tint } => simple(tint, MAT_MIRROR, 1.0),
        Bsdf::MirrorSchlick { f0 } => simple(f0, MAT_MIRROR_SCHLICK, 1.0),
        Bsdf::Dielectric { ior, tint } => simple(tint, MAT_DIELECTRIC, ior),
        Bsdf::GltfPbr(p) => GpuMaterial {
            specular_color: p.specular_color.to_array(),
            specular: p.specular,
            metallic: p.metallic,
            alpha: p.roughness * p.roughness,
            ..simple(p.base_color, MAT_GLTF_PBR, p.ior)
        },
    }
}

/// One primitive before BVH ordering.
struct Prim {
    geometry: [[f32; 4]; 3],
    info: GpuPrimInfo,
    normals: Option<[[f32; 4]; 3]>,
    bounds: Aabb,
    /// Emitting area times pi times the luminance of the emission (0 = no light).
    power: f64,
}

pub fn build(scene: &Scene) -> Result<SceneLayout> {
    let origin = scene.camera.position;
    let materials: Vec<GpuMaterial> = scene
        .materials
        .iter()
        .map(|m| gpu_material(&m.bsdf, m.emission))
        .collect();
    let emitted = |material: usize| -> f64 {
        let e = scene.materials[material].emission;
        (0.2126 * e.x + 0.7152 * e.y + 0.0722 * e.z) as f64
    };
    let mut prims: Vec<Prim> = Vec::with_capacity(scene.triangle_count());
    let (mut triangle_count, mut sphere_count) = (0, 0);
    for shape in &scene.shapes {
        match shape {
            Shape::Mesh(mesh) => {
                let rebased: Vec<Vec3> = mesh
                    .positions
                    .iter()
                    .map(|p| (*p - origin).as_vec3())
                    .collect();
                for t in &mesh.triangles {
                    let [a, b, c] = t.map(|i| rebased[i as usize]);
                    // Area from the f64 positions: the f32 ones may have collapsed.
                    let [pa, pb, pc] = t.map(|i| mesh.positions[i as usize]);
                    let area = 0.5 * (pb - pa).cross(pc - pa).length();
                    if !(area > 0.0) || (b - a).cross(c - a) == Vec3::ZERO {
                        continue;
                    }
                    let v4 = |v: Vec3| [v.x, v.y, v.z, 0.0];
                    let normals = mesh
                        .normals
                        .as_ref()
                        .map(|n| t.map(|i| v4(n[i as usize].as_vec3())));
                    let lo = a.min(b).min(c);
                    let hi = a.max(b).max(c);
                    prims.push(Prim {
                        geometry: [v4(a), v4(b), v4(c)],
                        info: GpuPrimInfo {
                            kind: PRIM_TRIANGLE,
                            material: mesh.material as u32,
                            normals: NO_VERTEX_NORMALS,
                            light_pmf: 0.0,
                        },
                        normals,
                        bounds: Aabb::new(Vec3A::from(lo), Vec3A::from(hi)),
                        power: emitted(mesh.material) * area * std::f64::consts::PI,
                    });
                    triangle_count += 1;
                }
            }
            Shape::Sphere {
                object_to_world,
                material,
            } => {
                let m = DMat4::from_translation(-origin) * *object_to_world;
                let inv = m.inverse();
                let row = |i: usize| {
                    [
                        inv.x_axis[i] as f32,
                        inv.y_axis[i] as f32,
                        inv.z_axis[i] as f32,
                        inv.w_axis[i] as f32,
                    ]
                };
                let (lo, hi) = crate::scene::sphere_bounds(&m);
                // Round the box outwards so f32 conversion never shrinks it.
                let lo = lo.as_vec3() - lo.abs().as_vec3() * 1e-6;
                let hi = hi.as_vec3() + hi.abs().as_vec3() * 1e-6;
                prims.push(Prim {
                    geometry: [row(0), row(1), row(2)],
                    info: GpuPrimInfo {
                        kind: PRIM_SPHERE,
                        material: *material as u32,
                        normals: NO_VERTEX_NORMALS,
                        light_pmf: 0.0,
                    },
                    normals: None,
                    bounds: Aabb::new(Vec3A::from(lo), Vec3A::from(hi)),
                    power: emitted(*material) * ellipsoid_area(&m) * std::f64::consts::PI,
                });
                sphere_count += 1;
            }
        }
    }

    let boxes: Vec<Aabb> = prims.iter().map(|p| p.bounds).collect();
    let tree = bvh::build(&boxes)?;
    let mut geometry = Vec::with_capacity(3 * prims.len().max(1));
    let mut info = Vec::with_capacity(prims.len().max(1));
    let mut normals = Vec::new();
    let mut power = Vec::new();
    for &i in &tree.order {
        let p = &prims[i as usize];
        geometry.extend_from_slice(&p.geometry);
        let mut pi = p.info;
        if let Some(n) = &p.normals {
            pi.normals = normals.len() as u32;
            normals.extend_from_slice(n);
        }
        info.push(pi);
        power.push(p.power);
    }
    let total: f64 = power.iter().sum();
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
        // The last entry must catch every u in [0, 1) despite rounding.
        if let Some(last) = lights.last_mut() {
            last.cdf = 1.0;
        }
    }
    // wgpu rejects empty buffers: pad with one unused element.
    if geometry.is_empty() {
        geometry.resize(3, [0.0; 4]);
        info.push(GpuPrimInfo::zeroed());
    }
    if normals.is_empty() {
        normals.push([0.0; 4]);
    }
    let mut materials = materials;
    if materials.is_empty() {
        materials.push(GpuMaterial::zeroed());
    }
    let (env_texels, env_cdf) = match &scene.environment {
        Environment::Map(map) => environment_distribution(map),
        _ => (vec![[0.0; 4]], vec![1.0]),
    };
    Ok(SceneLayout {
        env_texels,
        env_cdf,
        nodes: tree.nodes,
        geometry,
        info,
        normals,
        materials,
        lights,
        origin,
        triangle_count,
        sphere_count,
        bvh_build_time: tree.build_time,
    })
}

/// Surface area of the unit sphere under `m`, by Knud Thomsen's formula on the
/// semi-axes (exact for spheres, within 1.1% for ellipsoids). Only used to pick
/// lights by power, where an approximation costs variance, not bias.
fn ellipsoid_area(m: &DMat4) -> f64 {
    let a = m.x_axis.truncate().length();
    let b = m.y_axis.truncate().length();
    let c = m.z_axis.truncate().length();
    let p = 1.6075;
    let mean = ((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0;
    4.0 * std::f64::consts::PI * mean.powf(1.0 / p)
}

/// The map's texels and the piecewise-constant distribution that samples
/// them in proportion to max(rgb) * sin(theta) (the solid angle of a texel
/// row), as shaders/environment.wgsl reads it: the marginal CDF over rows,
/// then every row's conditional CDF, all inclusive and ending at exactly 1.
pub fn environment_distribution(map: &EnvironmentMap) -> (Vec<[f32; 4]>, Vec<f32>) {
    let (w, h) = (map.width as usize, map.height as usize);
    let texels: Vec<[f32; 4]> = map.texels.iter().map(|t| [t[0], t[1], t[2], 0.0]).collect();
    let mut cdf = vec![0.0f32; h + w * h];
    let mut row_weights = vec![0.0f64; h];
    for y in 0..h {
        let sin_theta = (std::f64::consts::PI * (y as f64 + 0.5) / h as f64).sin();
        let row = &map.texels[y * w..(y + 1) * w];
        let weights: Vec<f64> = row
            .iter()
            .map(|t| t.iter().copied().fold(0.0f32, f32::max) as f64 * sin_theta)
            .collect();
        let total: f64 = weights.iter().sum();
        row_weights[y] = total;
        let conditional = &mut cdf[h + y * w..h + (y + 1) * w];
        let mut running = 0.0;
        for (x, wgt) in weights.iter().enumerate() {
            // A black row is sampled uniformly; it is never picked anyway.
            running += if total > 0.0 {
                wgt / total
            } else {
                1.0 / w as f64
            };
            conditional[x] = running as f32;
        }
        conditional[w - 1] = 1.0;
    }
    let total: f64 = row_weights.iter().sum();
    let mut running = 0.0;
    for y in 0..h {
        running += if total > 0.0 {
            row_weights[y] / total
        } else {
            1.0 / h as f64
        };
        cdf[y] = running as f32;
    }
    cdf[h - 1] = 1.0;
    (texels, cdf)
}
