//! The scene compiler: turns a `Scene` into the arrays the GPU reads, on
//! the CPU (no wgpu here). Each `Gpu*` struct has one WGSL twin (named in
//! its doc comment) with the same field layout, and each constant its WGSL
//! namesake; `tests` reflects the composed shaders to prove it.
//!
//! The world is rebased to the camera in f64 before conversion to f32, so a
//! scene far from the origin keeps full precision near the viewer.

mod camera;
mod environment;
mod frame;
mod geometry;
mod instances;
mod lights;
mod materials;
#[cfg(test)]
mod tests;
mod textures;
mod tree;

pub use camera::GpuCamera;
pub use environment::{ENV_CONSTANT, ENV_MAP, GpuEnvironment, environment_distribution};
pub use frame::GpuFrameParams;
pub use geometry::{
    ATTR_COLOR, ATTR_NORMAL, ATTR_TANGENT, ATTR_UV, GpuPrimInfo, NO_ATTRIBUTES, PRIM_INSTANCE,
    PRIM_KIND_MASK, PRIM_SPHERE, PRIM_TRIANGLE, SURFACE_ALPHA_TESTED, SURFACE_SINGLE_SIDED,
};
pub use instances::{Instancing, MIN_SHARE_SAVED, MIN_TRIANGLES_SAVED};
pub use lights::{
    GpuLight, GpuPunctualLight, PUNCTUAL_DIRECTIONAL, PUNCTUAL_LIGHT, PUNCTUAL_POINT, PUNCTUAL_SPOT,
};
pub use materials::{
    GpuMaterial, GpuMaterialLayers, GpuShadedMaterial, MAT_DIELECTRIC, MAT_DIFFUSE, MAT_GLTF_PBR,
    MAT_MIRROR, MAT_MIRROR_SCHLICK, MATERIAL_EMISSION_VERTEX_COLORED, gpu_material,
    material_layers, shaded_material,
};
pub use textures::{GpuTextureSlot, NO_TEXTURE};
pub use tree::BvhNodes;

use crate::scene::Scene;
use anyhow::Result;
use glam::DVec3;
use std::time::Duration;

/// Everything the GPU scene uploads, on the CPU.
pub struct SceneLayout {
    pub nodes: BvhNodes,
    /// Three vec4 per primitive, in BVH leaf order.
    pub geometry: Vec<[f32; 4]>,
    pub info: Vec<GpuPrimInfo>,
    pub attributes: Vec<[f32; 4]>,
    pub materials: Vec<GpuMaterial>,
    /// The glTF BRDF's rarer layers, one per material.
    pub material_layers: Vec<GpuMaterialLayers>,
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
    /// The texel budget the layout was made for (`LayoutOptions`).
    pub max_texel_bytes: u64,
}

impl SceneLayout {
    /// The storage buffers of shaders/scene.wgsl, by name, as they are
    /// uploaded (gpu::scene).
    pub fn storage_buffers(&self) -> [(&'static str, &[u8]); 12] {
        // The light table is padded to one entry when the scene has no
        // lights (wgpu rejects empty bindings; `light_count` stays 0).
        const NO_LIGHTS: [GpuLight; 1] = [GpuLight { cdf: 1.0, prim: 0 }];
        let lights: &[u8] = if self.lights.is_empty() {
            bytemuck::cast_slice(&NO_LIGHTS)
        } else {
            bytemuck::cast_slice(&self.lights)
        };
        [
            ("BVH nodes", self.nodes.bytes()),
            ("primitive geometry", bytemuck::cast_slice(&self.geometry)),
            ("primitive info", bytemuck::cast_slice(&self.info)),
            ("vertex attributes", bytemuck::cast_slice(&self.attributes)),
            ("materials", bytemuck::cast_slice(&self.materials)),
            ("lights", lights),
            ("environment texels", bytemuck::cast_slice(&self.env_texels)),
            ("environment CDFs", bytemuck::cast_slice(&self.env_cdf)),
            ("texture texels", bytemuck::cast_slice(&self.texels)),
            ("texture slots", bytemuck::cast_slice(&self.texture_slots)),
            (
                "punctual lights",
                bytemuck::cast_slice(&self.punctual_lights),
            ),
            (
                "material layers",
                bytemuck::cast_slice(&self.material_layers),
            ),
        ]
    }

    /// An error naming the first storage buffer larger than one binding of
    /// `max_binding` bytes (the device's limit, on `adapter`).
    pub fn check_binding(&self, max_binding: u64, adapter: &str) -> anyhow::Result<()> {
        for (name, bytes) in self.storage_buffers() {
            if bytes.len() as u64 > max_binding {
                anyhow::bail!(
                    "the scene's {name} take {} MiB, more than the {} MiB one storage binding of {adapter} holds",
                    bytes.len() >> 20,
                    max_binding >> 20
                );
            }
        }
        Ok(())
    }

    pub fn light_count(&self) -> u32 {
        self.lights.len() as u32
    }

    /// Bytes of the texel array (one storage binding).
    pub fn texel_bytes(&self) -> u64 {
        std::mem::size_of_val(self.texels.as_slice()) as u64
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
            + size(&self.material_layers)
            + size(&self.lights)
            + size(&self.punctual_lights)
            + size(&self.env_texels)
            + size(&self.env_cdf)
            + size(&self.texels)
            + size(&self.texture_slots)
    }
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
/// default: it traced every kind of ray faster on lavapipe and on the H100
/// (docs/benchmarks.md, "BVH layouts").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BvhWidth {
    Binary,
    /// The 8-wide compressed BVH.
    #[default]
    Wide,
}

/// wgpu's default storage binding size, which every adapter offers.
pub const DEFAULT_BINDING_BYTES: u64 = 128 << 20;

impl Default for LayoutOptions {
    /// wgpu's default storage binding size, instancing when worthwhile,
    /// the wide BVH.
    fn default() -> Self {
        LayoutOptions {
            max_texel_bytes: DEFAULT_BINDING_BYTES,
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
    let textures = textures::pack(scene, options.max_texel_bytes);
    let materials = materials::lay_out(scene, &textures);
    let shared = instances::SharedMeshes::choose(scene, &materials, options.instancing);
    let world = geometry::world_primitives(scene, &materials, &shared, origin);
    let bottom = instances::bottom_levels(&shared);
    let placed = instances::placement_prims(&world.placements, &bottom, origin);
    let instance_count = placed.len();
    let triangle_count = world.prims.len() - world.sphere_count
        + bottom.iter().map(|b| b.prims.len()).sum::<usize>();
    let mut top = world.prims;
    top.extend(placed);
    let trees = tree::build(&top, &bottom, options.bvh)?;
    let mut leaves = geometry::in_leaf_order(&trees.ordered, &trees.blas_roots);
    let (lights, punctual_lights) = lights::lay_out(scene, origin, &leaves.power, &mut leaves.info);
    let (env_texels, env_cdf) = environment::lay_out(&scene.environment);
    Ok(SceneLayout {
        nodes: trees.nodes,
        geometry: leaves.geometry,
        info: leaves.info,
        attributes: leaves.attributes,
        materials: materials.materials,
        material_layers: materials.layers,
        lights,
        punctual_lights,
        origin,
        triangle_count,
        sphere_count: world.sphere_count,
        instance_count,
        alpha_tests: leaves.alpha_tests,
        bvh_build_time: trees.build_time,
        env_texels,
        env_cdf,
        texels: textures.texels,
        texture_slots: materials.texture_slots,
        downscaled_textures: textures.downscaled,
        max_texel_bytes: options.max_texel_bytes,
    })
}
