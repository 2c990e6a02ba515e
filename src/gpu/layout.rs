//! The only place that lays scene data out for the shaders. Each struct here
//! has one WGSL twin (named in its doc comment) with the same field order.
//!
//! The world is rebased to the camera in f64 before conversion to f32, so a
//! scene far from the origin keeps full precision near the viewer.

use crate::bvh;
use crate::scene::{
    Bsdf, Camera, Environment, EnvironmentMap, Mesh, Scene, Shape, Texture, TextureRef, Wrap,
};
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
/// `PrimInfo.kind` holds the primitive kind in its low byte and, above it,
/// which per-vertex attributes the primitive stores (one vec4 each, in this
/// order, for each of its three vertices).
pub const PRIM_KIND_MASK: u32 = 0xff;
pub const ATTR_NORMAL: u32 = 1 << 8;
pub const ATTR_UV: u32 = 1 << 9;
pub const ATTR_COLOR: u32 = 1 << 10;
pub const NO_ATTRIBUTES: u32 = u32::MAX;
/// "No texture" in a material's texture slots.
pub const NO_TEXTURE: u32 = u32::MAX;

/// `PrimInfo` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuPrimInfo {
    pub kind: u32,
    pub material: u32,
    /// First vec4 of the primitive's vertex attributes, or NO_ATTRIBUTES.
    pub attributes: u32,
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
    /// Indices into the texture slots: base colour, metallic-roughness,
    /// normal, emission (NO_TEXTURE when absent).
    pub textures: [u32; 4],
}

/// `TextureSlot` in shaders/texture.wgsl: one material slot's texture.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GpuTextureSlot {
    /// First texel (RGBA8 in one u32) of the image in the texel buffer.
    pub offset: u32,
    pub width: u32,
    pub height: u32,
    /// wrap_s | wrap_t << 2 | tex_coord << 4 | srgb << 5.
    pub flags: u32,
    /// Rows of the 2x3 UV transform; `row_u[3]` is the normal map's scale.
    pub row_u: [f32; 4],
    pub row_v: [f32; 4],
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
    pub attributes: Vec<[f32; 4]>,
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
    /// RGBA8 texels of all textures, and the material slots that use them.
    pub texels: Vec<u32>,
    pub texture_slots: Vec<GpuTextureSlot>,
    /// Textures shrunk (by halving) to fit the adapter's binding size.
    pub downscaled_textures: Vec<String>,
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
        textures: [NO_TEXTURE; 4],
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
    /// Per-vertex attribute vec4s of the three vertices (empty: none).
    attributes: Vec<[f32; 4]>,
    bounds: Aabb,
    /// Emitting area times pi times the luminance of the emission (0 = no light).
    power: f64,
}

/// `build` with the texel budget of wgpu's default storage binding (128 MiB).
pub fn build(scene: &Scene) -> Result<SceneLayout> {
    build_with_texel_budget(scene, 128 << 20)
}

/// Lays the scene out; textures are halved until their texels fit
/// `max_texel_bytes` (the adapter's storage binding size).
pub fn build_with_texel_budget(scene: &Scene, max_texel_bytes: u64) -> Result<SceneLayout> {
    let origin = scene.camera.position;
    let textures = pack_textures(scene, max_texel_bytes);
    let mut texture_slots: Vec<GpuTextureSlot> = Vec::new();
    let mut slot = |r: &Option<TextureRef>, srgb: bool, scale: f32| -> u32 {
        let Some(r) = r else { return NO_TEXTURE };
        let (offset, width, height) = textures.placement[r.texture];
        let wrap = |w: Wrap| match w {
            Wrap::Repeat => 0,
            Wrap::Clamp => 1,
            Wrap::Mirror => 2,
        };
        let t = r.transform;
        texture_slots.push(GpuTextureSlot {
            offset,
            width,
            height,
            flags: wrap(r.wrap[0])
                | wrap(r.wrap[1]) << 2
                | r.tex_coord.min(1) << 4
                | (srgb as u32) << 5,
            row_u: [t[0], t[1], t[2], scale],
            row_v: [t[3], t[4], t[5], 0.0],
        });
        texture_slots.len() as u32 - 1
    };
    let mut materials = Vec::with_capacity(scene.materials.len());
    // Luminance of each material's emission, textures averaged in, for
    // picking lights by power.
    let mut emitted = Vec::with_capacity(scene.materials.len());
    for m in &scene.materials {
        let mut g = gpu_material(&m.bsdf, m.emission);
        if let Bsdf::GltfPbr(p) = &m.bsdf {
            g.textures[0] = slot(&p.base_color_texture, true, 1.0);
            g.textures[1] = slot(&p.metallic_roughness_texture, false, 1.0);
            g.textures[2] = match &p.normal_texture {
                Some((r, scale)) => slot(&Some(*r), false, *scale),
                None => NO_TEXTURE,
            };
        }
        g.textures[3] = slot(&m.emission_texture, true, 1.0);
        let mut e = m.emission;
        if let Some(r) = &m.emission_texture {
            e *= textures.mean_srgb[r.texture];
        }
        emitted.push((0.2126 * e.x + 0.7152 * e.y + 0.0722 * e.z) as f64);
        materials.push(g);
    }
    if texture_slots.is_empty() {
        texture_slots.push(GpuTextureSlot::zeroed());
    }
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
                    let (flags, attributes) = vertex_attributes(mesh, t);
                    let lo = a.min(b).min(c);
                    let hi = a.max(b).max(c);
                    prims.push(Prim {
                        geometry: [v4(a), v4(b), v4(c)],
                        info: GpuPrimInfo {
                            kind: PRIM_TRIANGLE | flags,
                            material: mesh.material as u32,
                            attributes: NO_ATTRIBUTES,
                            light_pmf: 0.0,
                        },
                        attributes,
                        bounds: Aabb::new(Vec3A::from(lo), Vec3A::from(hi)),
                        power: emitted[mesh.material] * area * std::f64::consts::PI,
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
                        attributes: NO_ATTRIBUTES,
                        light_pmf: 0.0,
                    },
                    attributes: Vec::new(),
                    bounds: Aabb::new(Vec3A::from(lo), Vec3A::from(hi)),
                    power: emitted[*material] * ellipsoid_area(&m) * std::f64::consts::PI,
                });
                sphere_count += 1;
            }
        }
    }

    let boxes: Vec<Aabb> = prims.iter().map(|p| p.bounds).collect();
    let tree = bvh::build(&boxes)?;
    let mut geometry = Vec::with_capacity(3 * prims.len().max(1));
    let mut info = Vec::with_capacity(prims.len().max(1));
    let mut attributes = Vec::new();
    let mut power = Vec::new();
    for &i in &tree.order {
        let p = &prims[i as usize];
        geometry.extend_from_slice(&p.geometry);
        let mut pi = p.info;
        if !p.attributes.is_empty() {
            pi.attributes = attributes.len() as u32;
            attributes.extend_from_slice(&p.attributes);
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
    if attributes.is_empty() {
        attributes.push([0.0; 4]);
    }
    if materials.is_empty() {
        materials.push(GpuMaterial::zeroed());
    }
    let (env_texels, env_cdf) = match &scene.environment {
        Environment::Map(map) => environment_distribution(map),
        _ => (vec![[0.0; 4]], vec![1.0]),
    };
    Ok(SceneLayout {
        texels: textures.texels,
        texture_slots,
        downscaled_textures: textures.downscaled,
        env_texels,
        env_cdf,
        nodes: tree.nodes,
        geometry,
        info,
        attributes,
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

/// The attribute flags and vec4s (three vertices) of triangle `t`.
fn vertex_attributes(mesh: &Mesh, t: &[u32; 3]) -> (u32, Vec<[f32; 4]>) {
    let mut flags = 0;
    if mesh.normals.is_some() {
        flags |= ATTR_NORMAL;
    }
    if mesh.uvs[0].is_some() || mesh.uvs[1].is_some() {
        flags |= ATTR_UV;
    }
    if mesh.colors.is_some() {
        flags |= ATTR_COLOR;
    }
    let mut out = Vec::new();
    if flags == 0 {
        return (0, out);
    }
    for &i in t {
        let i = i as usize;
        if let Some(n) = &mesh.normals {
            let n = n[i].as_vec3();
            out.push([n.x, n.y, n.z, 0.0]);
        }
        if flags & ATTR_UV != 0 {
            let uv = |set: usize| mesh.uvs[set].as_ref().map_or(glam::Vec2::ZERO, |u| u[i]);
            let (a, b) = (uv(0), uv(1));
            out.push([a.x, a.y, b.x, b.y]);
        }
        if let Some(c) = &mesh.colors {
            out.push(c[i].to_array());
        }
    }
    (flags, out)
}

struct PackedTextures {
    texels: Vec<u32>,
    /// (first texel, width, height) of each scene texture.
    placement: Vec<(u32, u32, u32)>,
    /// Mean of each texture as sRGB-decoded RGB (for light power).
    mean_srgb: Vec<Vec3>,
    downscaled: Vec<String>,
}

fn srgb_to_linear(c: u8) -> f32 {
    let x = c as f32 / 255.0;
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

/// All textures in one texel array (RGBA8 packed in u32, row-major), halving
/// the largest until the total fits `max_bytes`.
fn pack_textures(scene: &Scene, max_bytes: u64) -> PackedTextures {
    let mut images: Vec<Texture> = scene.textures.clone();
    let mut downscaled = Vec::new();
    let bytes = |imgs: &[Texture]| {
        imgs.iter()
            .map(|t| t.width as u64 * t.height as u64 * 4)
            .sum::<u64>()
    };
    while bytes(&images) > max_bytes {
        let Some(largest) = images
            .iter_mut()
            .max_by_key(|t| t.width as u64 * t.height as u64)
        else {
            break;
        };
        if largest.width <= 1 && largest.height <= 1 {
            break;
        }
        *largest = halve(largest);
        if !downscaled.contains(&largest.name) {
            downscaled.push(largest.name.clone());
        }
    }
    let mut texels = Vec::with_capacity((bytes(&images) / 4) as usize + 1);
    let mut placement = Vec::new();
    let mut mean_srgb = Vec::new();
    for t in &images {
        placement.push((texels.len() as u32, t.width, t.height));
        let mut sum = Vec3::ZERO;
        for p in t.texels.iter() {
            texels.push(u32::from_le_bytes(*p));
            sum += Vec3::new(
                srgb_to_linear(p[0]),
                srgb_to_linear(p[1]),
                srgb_to_linear(p[2]),
            );
        }
        mean_srgb.push(sum / t.texels.len().max(1) as f32);
    }
    if texels.is_empty() {
        texels.push(0);
    }
    PackedTextures {
        texels,
        placement,
        mean_srgb,
        downscaled,
    }
}

/// A 2x box-filtered copy.
fn halve(t: &Texture) -> Texture {
    let (w, h) = ((t.width / 2).max(1), (t.height / 2).max(1));
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0u32; 4];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let sx = (2 * x + dx).min(t.width - 1);
                let sy = (2 * y + dy).min(t.height - 1);
                let p = t.texels[(sy * t.width + sx) as usize];
                for c in 0..4 {
                    acc[c] += p[c] as u32;
                }
            }
            out.push(acc.map(|a| ((a + 2) / 4) as u8));
        }
    }
    Texture {
        name: t.name.clone(),
        width: w,
        height: h,
        texels: std::sync::Arc::new(out),
    }
}
