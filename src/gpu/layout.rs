//! The only place that lays scene data out for the shaders. Each struct here
//! has one WGSL twin (named in its doc comment) with the same field order.
//!
//! The world is rebased to the camera in f64 before conversion to f32, so a
//! scene far from the origin keeps full precision near the viewer.

use crate::bvh;
use crate::scene::{
    AlphaMode, Bsdf, Camera, Environment, EnvironmentMap, Mesh, PunctualKind, Scene, Shape,
    Texture, TextureRef, Wrap,
};
use anyhow::{Result, bail};
use bytemuck::{Pod, Zeroable};
use glam::{DMat4, DVec3, Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::node::CwBvhNode;
use std::collections::HashMap;
use std::sync::Arc;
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
/// A placement of a shared mesh: its geometry is the world-to-object map,
/// `attributes` the root of the mesh's BVH and `material` the placement's.
pub const PRIM_INSTANCE: u32 = 2;
/// `PrimInfo.kind` holds the primitive kind in its low byte and, above it,
/// which per-vertex attributes the primitive stores (one vec4 each, in this
/// order, for each of its three vertices).
pub const PRIM_KIND_MASK: u32 = 0xff;
pub const ATTR_NORMAL: u32 = 1 << 8;
pub const ATTR_UV: u32 = 1 << 9;
pub const ATTR_COLOR: u32 = 1 << 10;
pub const ATTR_TANGENT: u32 = 1 << 13;
/// Surface flags, also in `PrimInfo.kind`: the traversal evaluates the
/// material's coverage at a hit, or ignores back-face hits.
pub const SURFACE_ALPHA_TESTED: u32 = 1 << 11;
pub const SURFACE_SINGLE_SIDED: u32 = 1 << 12;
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

/// `GpuMaterial::flags`: the vertex colours multiply the emission.
pub const MATERIAL_EMISSION_VERTEX_COLORED: u32 = 1;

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
    /// Coverage factor (glTF base colour alpha).
    pub opacity: f32,
    /// Coverage at or above which the surface is there: alphaCutoff for
    /// MASK, 0 for opaque, negative for BLEND (a random threshold per ray).
    pub alpha_cutoff: f32,
    /// Thin-walled transmission factor (glTF BRDF), and the texture slot
    /// whose R multiplies it.
    pub transmission: f32,
    pub transmission_texture: u32,
    /// MATERIAL_* bits.
    pub flags: u32,
    pub _pad: u32,
    /// Indices into the texture slots: base colour (whose alpha is the
    /// coverage texture's), metallic-roughness, normal, emission
    /// (NO_TEXTURE when absent).
    pub textures: [u32; 4],
    /// Beer-Lambert absorption coefficient per world unit inside the solid.
    pub absorption: [f32; 3],
    /// 1 when the surface bounds a solid of index `ior` (glTF transmission
    /// refracts instead of passing a thin wall).
    pub volume: u32,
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

/// The nodes of the scene's BVH (binding 0), in the layout the kernels are
/// specialised for (shader def WIDE_BVH).
pub enum BvhNodes {
    Binary(Vec<GpuBvhNode>),
    Wide(Vec<CwBvhNode>),
}

impl BvhNodes {
    pub fn bytes(&self) -> &[u8] {
        match self {
            BvhNodes::Binary(nodes) => bytemuck::cast_slice(nodes),
            BvhNodes::Wide(nodes) => bytemuck::cast_slice(nodes),
        }
    }

    pub fn is_wide(&self) -> bool {
        matches!(self, BvhNodes::Wide(_))
    }
}

/// Everything the GPU scene uploads, on the CPU.
pub struct SceneLayout {
    pub nodes: BvhNodes,
    /// Three vec4 per primitive, in BVH leaf order.
    pub geometry: Vec<[f32; 4]>,
    pub info: Vec<GpuPrimInfo>,
    pub attributes: Vec<[f32; 4]>,
    pub materials: Vec<GpuMaterial>,
    /// Area and punctual lights, picked by power.
    pub lights: Vec<GpuLight>,
    pub punctual_lights: Vec<GpuPunctualLight>,
    /// World-space point that became the origin (the camera position).
    pub origin: DVec3,
    /// Triangles stored: an instanced mesh counts once.
    pub triangle_count: usize,
    pub sphere_count: usize,
    /// Placements of shared meshes traced through their own BVH.
    pub instance_count: usize,
    /// Some primitive is alpha-tested.
    pub alpha_tests: bool,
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

    /// Bytes of the arrays (what the GPU upload and the waiting job hold).
    pub fn memory_bytes(&self) -> u64 {
        fn size<T>(v: &[T]) -> u64 {
            std::mem::size_of_val(v) as u64
        }
        self.nodes.bytes().len() as u64
            + size(&self.geometry)
            + size(&self.info)
            + size(&self.attributes)
            + size(&self.materials)
            + size(&self.lights)
            + size(&self.punctual_lights)
            + size(&self.env_texels)
            + size(&self.env_cdf)
            + size(&self.texels)
            + size(&self.texture_slots)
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
        opacity: 1.0,
        alpha_cutoff: 0.0,
        transmission: 0.0,
        transmission_texture: NO_TEXTURE,
        flags: 0,
        _pad: 0,
        textures: [NO_TEXTURE; 4],
        absorption: [0.0; 3],
        volume: 0,
    };
    match *bsdf {
        Bsdf::Diffuse { albedo } => simple(albedo, MAT_DIFFUSE, 1.0),
        Bsdf::Mirror { tint } => simple(tint, MAT_MIRROR, 1.0),
        Bsdf::MirrorSchlick { f0 } => simple(f0, MAT_MIRROR_SCHLICK, 1.0),
        Bsdf::Dielectric {
            ior,
            tint,
            attenuation,
        } => GpuMaterial {
            absorption: attenuation.coefficient().to_array(),
            volume: 1,
            ..simple(tint, MAT_DIELECTRIC, ior)
        },
        Bsdf::GltfPbr(p) => GpuMaterial {
            specular_color: p.specular_color.to_array(),
            specular: p.specular,
            metallic: p.metallic,
            alpha: p.roughness * p.roughness,
            transmission: p.transmission,
            absorption: p.volume.map_or(Vec3::ZERO, |a| a.coefficient()).to_array(),
            volume: p.volume.is_some() as u32,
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

/// How `build_with` lays a scene out.
#[derive(Clone, Copy, Debug)]
pub struct LayoutOptions {
    /// Textures are halved until their texels fit (the adapter's storage
    /// binding size).
    pub max_texel_bytes: u64,
    pub instancing: Instancing,
    pub bvh: BvhWidth,
}

/// The BVH layout, at both levels (src/bvh.rs). The wide tree is the
/// default: it traced every kind of ray faster on lavapipe (1.3-2.5x) and,
/// since its four-children node test, on the H100 (1.2-1.8x on the bunny
/// and MetalRoughSpheres; docs/benchmarks.md, "BVH layouts").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BvhWidth {
    Binary,
    /// The 8-wide compressed BVH.
    #[default]
    Wide,
}

/// Which meshes placed several times are stored once, under a two-level
/// BVH, rather than as a world-space copy per placement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Instancing {
    /// Those whose copies would hold at least `MIN_TRIANGLES_SAVED`
    /// triangles, and only when together they save at least
    /// `MIN_SHARE_SAVED` of the scene's triangles: the second level costs
    /// speed (docs/benchmarks.md: on the H100 the megakernel traced
    /// TransmissionTest 4x slower instanced, which saved 60% of its
    /// triangles, and MetalRoughSpheres 1.3x slower, which saved 99% and
    /// 83x the memory; lavapipe the Cornell box's two 12-triangle blocks
    /// 1.5x slower).
    #[default]
    WhenWorthwhile,
    Always,
    Never,
}

pub const MIN_TRIANGLES_SAVED: usize = 4096;
pub const MIN_SHARE_SAVED: f64 = 0.75;

impl Default for LayoutOptions {
    /// wgpu's default storage binding size (128 MiB), instancing on.
    fn default() -> Self {
        LayoutOptions {
            max_texel_bytes: 128 << 20,
            instancing: Instancing::default(),
            bvh: BvhWidth::default(),
        }
    }
}

pub fn build(scene: &Scene) -> Result<SceneLayout> {
    build_with(scene, &LayoutOptions::default())
}

pub fn build_with(scene: &Scene, options: &LayoutOptions) -> Result<SceneLayout> {
    let origin = scene.camera.position;
    let textures = pack_textures(scene, options.max_texel_bytes);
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
        (g.opacity, g.alpha_cutoff) = match m.coverage.mode {
            AlphaMode::Opaque => (1.0, 0.0),
            AlphaMode::Mask { cutoff } => (m.coverage.factor, cutoff.max(0.0)),
            AlphaMode::Blend => (m.coverage.factor, -1.0),
        };
        if m.coverage.mode != AlphaMode::Opaque {
            g.textures[0] = slot(&m.coverage.texture, true, 1.0);
        }
        if let Bsdf::GltfPbr(p) = &m.bsdf {
            g.textures[0] = slot(&p.base_color_texture, true, 1.0);
            g.textures[1] = slot(&p.metallic_roughness_texture, false, 1.0);
            g.transmission_texture = slot(&p.transmission_texture, false, 1.0);
            g.textures[2] = match &p.normal_texture {
                Some((r, scale)) => slot(&Some(*r), false, *scale),
                None => NO_TEXTURE,
            };
        }
        g.textures[3] = slot(&m.emission_texture, true, 1.0);
        if m.emission_vertex_colored {
            g.flags |= MATERIAL_EMISSION_VERTEX_COLORED;
        }
        let mut e = m.emission;
        if let Some(r) = &m.emission_texture {
            e *= textures.mean_srgb[r.texture];
        }
        emitted.push(luminance(e));
        materials.push(g);
    }
    if texture_slots.is_empty() {
        texture_slots.push(GpuTextureSlot::zeroed());
    }
    let flags: Vec<u32> = scene.materials.iter().map(surface_flags).collect();
    let meshes = instanced_meshes(scene, &emitted, &flags, options.instancing);
    let instanced: HashMap<(*const Mesh, u32), usize> = meshes
        .iter()
        .enumerate()
        .map(|(i, &(m, f))| ((std::ptr::from_ref(m), f), i))
        .collect();
    // Top-level primitives: world-space triangles and spheres, then one
    // primitive per instance of a shared mesh.
    let mut prims: Vec<Prim> = Vec::with_capacity(scene.triangle_count());
    let mut placements: Vec<(usize, DMat4, usize)> = Vec::new();
    let mut sphere_count = 0;
    for shape in &scene.shapes {
        match shape {
            Shape::Mesh {
                mesh,
                object_to_world,
                material,
            } => match instanced.get(&(Arc::as_ptr(mesh), flags[*material])) {
                Some(&geometry) if emitted[*material] == 0.0 => {
                    placements.push((geometry, *object_to_world, *material));
                }
                _ => {
                    let world = mesh.transformed(object_to_world);
                    let power = emitted[*material] * std::f64::consts::PI;
                    let surface = (*material, flags[*material]);
                    triangle_prims(&world, surface, origin, power, &mut prims);
                }
            },
            Shape::Sphere {
                object_to_world,
                material,
            } => {
                let m = DMat4::from_translation(-origin) * *object_to_world;
                let (lo, hi) = crate::scene::sphere_bounds(&m);
                // Round the box outwards so f32 conversion never shrinks it.
                let lo = lo.as_vec3() - lo.abs().as_vec3() * 1e-6;
                let hi = hi.as_vec3() + hi.abs().as_vec3() * 1e-6;
                prims.push(Prim {
                    geometry: affine_rows(&m.inverse()),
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
    let mut triangle_count = prims.len() - sphere_count;

    // Each instanced mesh's primitives in its object space, and their box.
    let mut blases = Vec::with_capacity(meshes.len());
    for &(mesh, surface_flags) in &meshes {
        let mut local = Vec::new();
        triangle_prims(mesh, (0, surface_flags), DVec3::ZERO, 0.0, &mut local);
        triangle_count += local.len();
        let bounds = local.iter().fold(Aabb::empty(), |b, p| b.union(&p.bounds));
        blases.push((local, bounds));
    }
    let mut instance_count = 0;
    for &(geometry, object_to_world, material) in &placements {
        let (local, bounds) = &blases[geometry];
        if local.is_empty() {
            continue;
        }
        let m = DMat4::from_translation(-origin) * object_to_world;
        prims.push(Prim {
            geometry: affine_rows(&m.inverse()),
            info: GpuPrimInfo {
                kind: PRIM_INSTANCE,
                material: material as u32,
                // Patched to the global index of the BLAS root below.
                attributes: geometry as u32,
                light_pmf: 0.0,
            },
            attributes: Vec::new(),
            bounds: transformed_box(&m, bounds.min.into(), bounds.max.into()),
            power: 0.0,
        });
        instance_count += 1;
    }

    let local_prims: Vec<&[Prim]> = blases.iter().map(|(local, _)| local.as_slice()).collect();
    let mut build_time = Duration::ZERO;
    let wide = match options.bvh {
        BvhWidth::Wide => match two_level_wide(&prims, &local_prims, &mut build_time) {
            Ok(wide) => Some(wide),
            // Degenerate geometry can make a tree too deep for the wide
            // traversal's stack; the binary one holds twice as many levels.
            Err(e) => {
                tracing::warn!("{e:#}: falling back to the binary BVH");
                None
            }
        },
        BvhWidth::Binary => None,
    };
    let (nodes, ordered, blas_roots) = match wide {
        Some((nodes, ordered, roots)) => (BvhNodes::Wide(nodes), ordered, roots),
        None => {
            let (nodes, ordered, roots) = two_level_bvh(&prims, &local_prims, &mut build_time)?;
            (BvhNodes::Binary(nodes), ordered, roots)
        }
    };

    let alpha_tests = ordered
        .iter()
        .any(|p| p.info.kind & SURFACE_ALPHA_TESTED != 0);
    let mut geometry = Vec::with_capacity(3 * ordered.len().max(1));
    let mut info = Vec::with_capacity(ordered.len().max(1));
    let mut attributes = Vec::new();
    let mut power = Vec::new();
    for p in ordered {
        geometry.extend_from_slice(&p.geometry);
        let mut pi = p.info;
        if pi.kind == PRIM_INSTANCE {
            pi.attributes = blas_roots[pi.attributes as usize];
        } else if !p.attributes.is_empty() {
            pi.attributes = attributes.len() as u32;
            attributes.extend_from_slice(&p.attributes);
        }
        info.push(pi);
        power.push(p.power);
    }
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
    if punctual.is_empty() {
        punctual.push(GpuPunctualLight::zeroed());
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
        nodes,
        geometry,
        info,
        attributes,
        materials,
        lights,
        punctual_lights: punctual,
        origin,
        triangle_count,
        sphere_count,
        instance_count,
        alpha_tests,
        bvh_build_time: build_time,
    })
}

/// The binary BVH over the world-space primitives and instances, followed
/// by each instanced mesh's tree (node and primitive indices offset to
/// their place in the shared arrays); the primitives in leaf order; and
/// each instanced mesh's root node.
fn two_level_bvh<'a>(
    prims: &'a [Prim],
    blases: &[&'a [Prim]],
    build_time: &mut Duration,
) -> Result<(Vec<GpuBvhNode>, Vec<&'a Prim>, Vec<u32>)> {
    let boxes: Vec<Aabb> = prims.iter().map(|p| p.bounds).collect();
    let top = bvh::build(&boxes)?;
    *build_time += top.build_time;
    let mut nodes = top.nodes.clone();
    let mut ordered: Vec<&Prim> = top.order.iter().map(|&i| &prims[i as usize]).collect();
    let mut blas_roots = Vec::with_capacity(blases.len());
    let mut deepest_blas = 0;
    for local in blases {
        let boxes: Vec<Aabb> = local.iter().map(|p| p.bounds).collect();
        let tree = bvh::build(&boxes)?;
        *build_time += tree.build_time;
        let (node_base, prim_base) = (nodes.len() as u32, ordered.len() as u32);
        blas_roots.push(node_base);
        deepest_blas = deepest_blas.max(bvh::tree_depth(&tree.nodes));
        nodes.extend(tree.nodes.iter().map(|n| GpuBvhNode {
            first: n.first
                + if n.prim_count > 0 {
                    prim_base
                } else {
                    node_base
                },
            ..*n
        }));
        ordered.extend(tree.order.iter().map(|&i| &local[i as usize]));
    }
    // Traversal holds the top-level path, a leaf's instances and one BLAS path.
    let widest_leaf = top.nodes.iter().map(|n| n.prim_count).max().unwrap_or(0) as usize;
    let stack_need = bvh::tree_depth(&top.nodes) + widest_leaf + deepest_blas;
    if !blases.is_empty() && stack_need > bvh::MAX_DEPTH {
        bail!(
            "the two-level BVH needs {stack_need} stack entries, more than the traversal's {}",
            bvh::MAX_DEPTH
        );
    }
    Ok((nodes, ordered, blas_roots))
}

/// The same two levels as wide trees: the top tree, then each instanced
/// mesh's tree with its child and primitive bases offset.
fn two_level_wide<'a>(
    prims: &'a [Prim],
    blases: &[&'a [Prim]],
    build_time: &mut Duration,
) -> Result<(Vec<CwBvhNode>, Vec<&'a Prim>, Vec<u32>)> {
    let boxes: Vec<Aabb> = prims.iter().map(|p| p.bounds).collect();
    let top = bvh::build_wide(&boxes)?;
    *build_time += top.build_time;
    let mut ordered: Vec<&Prim> = top.order.iter().map(|&i| &prims[i as usize]).collect();
    let top_depth = bvh::wide_tree_depth(&top.nodes);
    let mut nodes = top.nodes;
    let mut blas_roots = Vec::with_capacity(blases.len());
    let mut deepest_blas = 0;
    for local in blases {
        let boxes: Vec<Aabb> = local.iter().map(|p| p.bounds).collect();
        let tree = bvh::build_wide(&boxes)?;
        *build_time += tree.build_time;
        let (node_base, prim_base) = (nodes.len() as u32, ordered.len() as u32);
        blas_roots.push(node_base);
        deepest_blas = deepest_blas.max(bvh::wide_tree_depth(&tree.nodes));
        nodes.extend(tree.nodes.iter().map(|n| CwBvhNode {
            child_base_idx: n.child_base_idx + node_base,
            primitive_base_idx: n.primitive_base_idx + prim_base,
            ..*n
        }));
        ordered.extend(tree.order.iter().map(|&i| &local[i as usize]));
    }
    // Entering an instance pushes the rest of its leaf, the rest of the
    // node group and the way back to the top level.
    let stack_need = top_depth + 3 + deepest_blas;
    if !blases.is_empty() && stack_need > bvh::MAX_WIDE_DEPTH {
        bail!(
            "the two-level wide BVH needs {stack_need} stack entries, more than the traversal's {}",
            bvh::MAX_WIDE_DEPTH
        );
    }
    Ok((nodes, ordered, blas_roots))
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
fn punctual_power(light: &crate::scene::PunctualLight, scene_radius: f64) -> f64 {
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
fn luminance(c: Vec3) -> f64 {
    (0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z) as f64
}

/// What the traversal must check at a hit on a material's surfaces.
fn surface_flags(m: &crate::scene::Material) -> u32 {
    let mut flags = 0;
    if m.coverage.mode != AlphaMode::Opaque {
        flags |= SURFACE_ALPHA_TESTED;
    }
    // Refraction and transmission leave through the back faces.
    let transmits = match &m.bsdf {
        Bsdf::Dielectric { .. } => true,
        Bsdf::GltfPbr(p) => p.transmission > 0.0,
        _ => false,
    };
    if !m.double_sided && !transmits {
        flags |= SURFACE_SINGLE_SIDED;
    }
    flags
}

/// Meshes placed more than once without emission (an emitting placement is
/// its own light and stays in world space), with the surface flags of the
/// placements' materials (one bottom-level BVH per pair), in first-use
/// order, as `instancing` chooses them. Everything else is flattened.
fn instanced_meshes<'a>(
    scene: &'a Scene,
    emitted: &[f64],
    flags: &[u32],
    instancing: Instancing,
) -> Vec<(&'a Mesh, u32)> {
    let mut uses: HashMap<(*const Mesh, u32), usize> = HashMap::new();
    let mut order = Vec::new();
    for shape in &scene.shapes {
        if let Shape::Mesh { mesh, material, .. } = shape
            && emitted[*material] == 0.0
        {
            let n = uses
                .entry((Arc::as_ptr(mesh), flags[*material]))
                .or_insert(0);
            if *n == 0 {
                order.push((mesh.as_ref(), flags[*material]));
            }
            *n += 1;
        }
    }
    let saved =
        |&(m, f): &(&Mesh, u32)| (uses[&(std::ptr::from_ref(m), f)] - 1) * m.triangles.len();
    match instancing {
        Instancing::Never => order.clear(),
        Instancing::Always => order.retain(|c| saved(c) > 0),
        Instancing::WhenWorthwhile => {
            order.retain(|c| saved(c) >= MIN_TRIANGLES_SAVED);
            let total: usize = order.iter().map(saved).sum();
            if (total as f64) < MIN_SHARE_SAVED * scene.triangle_count() as f64 {
                order.clear();
            }
        }
    }
    order
}

/// The triangles of `mesh` (positions relative to `origin`) in a material
/// with its surface flags, skipping degenerate ones; `power_per_area` is pi
/// times the emitted luminance.
fn triangle_prims(
    mesh: &Mesh,
    (material, surface_flags): (usize, u32),
    origin: DVec3,
    power_per_area: f64,
    out: &mut Vec<Prim>,
) {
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
        out.push(Prim {
            geometry: [v4(a), v4(b), v4(c)],
            info: GpuPrimInfo {
                kind: PRIM_TRIANGLE | flags | surface_flags,
                material: material as u32,
                attributes: NO_ATTRIBUTES,
                light_pmf: 0.0,
            },
            attributes,
            bounds: Aabb::new(Vec3A::from(a.min(b).min(c)), Vec3A::from(a.max(b).max(c))),
            power: power_per_area * area,
        });
    }
}

/// The three rows (linear part | translation) of an affine map, as
/// `Affine` in shaders/geometry/affine.wgsl stores them.
fn affine_rows(m: &DMat4) -> [[f32; 4]; 3] {
    let row = |i: usize| {
        [
            m.x_axis[i] as f32,
            m.y_axis[i] as f32,
            m.z_axis[i] as f32,
            m.w_axis[i] as f32,
        ]
    };
    [row(0), row(1), row(2)]
}

/// World bounds of an object-space box under `m`: the box of its eight
/// corners, rounded outwards so f32 conversion never shrinks it.
fn transformed_box(m: &DMat4, lo: [f32; 3], hi: [f32; 3]) -> Aabb {
    let mut out_lo = DVec3::INFINITY;
    let mut out_hi = DVec3::NEG_INFINITY;
    for i in 0..8 {
        let pick = |axis: usize| {
            if i & (1 << axis) != 0 {
                hi[axis]
            } else {
                lo[axis]
            }
        };
        let p = m.transform_point3(DVec3::new(pick(0) as f64, pick(1) as f64, pick(2) as f64));
        out_lo = out_lo.min(p);
        out_hi = out_hi.max(p);
    }
    let pad = |v: DVec3| v.abs() * 1e-6 + 1e-30;
    let (a, b) = (out_lo - pad(out_lo), out_hi + pad(out_hi));
    Aabb::new(Vec3A::from(a.as_vec3()), Vec3A::from(b.as_vec3()))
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
    if mesh.tangents.is_some() {
        flags |= ATTR_TANGENT;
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
        if let Some(t) = &mesh.tangents {
            out.push(t[i].to_array());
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
