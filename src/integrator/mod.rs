//! Integrators: GPU programs that add a pass of path samples to the film.
//! They share every BSDF, light, camera and sampler routine under shaders/ and
//! differ only in how the work is scheduled: the megakernel traces whole
//! paths per thread, the wavefront integrator one bounce stage per kernel.

pub mod megakernel;
pub mod wavefront;

use crate::film::Film;
use crate::gpu::GpuContext;
use crate::gpu::profiler::KernelProfiler;
use crate::gpu::scene::GpuScene;
use crate::gpu::shaders::ShaderDef;
use crate::layout::{MAT_GLTF_PBR, MATERIAL_EMISSION_VERTEX_COLORED, NO_TEXTURE, SceneLayout};
use anyhow::Result;

pub use megakernel::Megakernel;
pub use wavefront::{Wavefront, WavefrontOptions};

#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum IntegratorKind {
    Megakernel,
    Wavefront,
    /// Measured per job: after two warm-up passes one pool-sized pass of
    /// each, and the faster renders the rest (src/render/auto.rs).
    #[default]
    Auto,
}

/// What a kernel is specialised for (its shader defs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct KernelVariant {
    /// Next-event estimation with MIS; only worth compiling when the scene has
    /// area lights.
    pub next_event_estimation: bool,
    /// Test every primitive instead of walking the BVH (benchmark ablation).
    pub brute_force_traversal: bool,
    /// The scene has instances of shared meshes (a two-level BVH).
    pub instances: bool,
    /// Some surfaces are alpha-tested: hits evaluate their coverage.
    pub alpha_tests: bool,
    /// Every primitive is a triangle (no spheres, instances or alpha
    /// tests): only camera rays read a primitive's flags in the walk.
    pub triangles_only: bool,
    /// The scene has punctual lights (next-event estimation picks them).
    pub punctual_lights: bool,
    /// Some solid absorbs: paths carry the medium they travel through.
    pub absorbing_media: bool,
    /// The scene's BVH is the 8-wide compressed one (src/bvh.rs).
    pub wide_bvh: bool,
    /// Some glTF BRDF surface transmits (KHR_materials_transmission).
    pub transmission: bool,
    /// Some glTF BRDF surface has a clear coat (KHR_materials_clearcoat).
    pub clearcoat: bool,
    /// Some glTF BRDF surface has KHR_materials_specular textures.
    pub specular_textures: bool,
    /// Some glTF BRDF surface has a base colour or metallic-roughness
    /// texture.
    pub base_textures: bool,
    /// Some glTF BRDF surface has a normal map.
    pub normal_maps: bool,
    /// Some surface's emission varies over it (a texture, vertex colours).
    pub varying_emission: bool,
    /// Passes render the active-pixel list of adaptive sampling.
    pub adaptive: bool,
}

/// Workgroup sizes (the benchmark's tuning sweeps them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct KernelTuning {
    /// Pixels per megakernel workgroup (width, height).
    pub megakernel_tile: [u32; 2],
    /// Paths per workgroup of the wavefront's per-path kernels.
    pub wavefront_group: u32,
}

impl Default for KernelTuning {
    fn default() -> Self {
        KernelTuning {
            megakernel_tile: [8, 8],
            wavefront_group: 64,
        }
    }
}

impl KernelVariant {
    /// What the scene's layout asks of every kernel that traces or shades
    /// it (the rest off: the render's settings and lights decide those).
    pub fn of_layout(layout: &SceneLayout) -> Self {
        KernelVariant {
            next_event_estimation: false,
            brute_force_traversal: false,
            instances: layout.instance_count > 0,
            alpha_tests: layout.alpha_tests,
            triangles_only: layout.sphere_count == 0
                && layout.instance_count == 0
                && !layout.alpha_tests,
            punctual_lights: false,
            absorbing_media: layout.materials.iter().any(|m| m.absorption != [0.0; 3]),
            wide_bvh: layout.nodes.is_wide(),
            transmission: layout
                .materials
                .iter()
                .any(|m| m.kind == MAT_GLTF_PBR && m.transmission > 0.0),
            clearcoat: layout.material_layers.iter().any(|l| l.clearcoat > 0.0),
            specular_textures: layout.material_layers.iter().any(|l| {
                l.specular_texture != NO_TEXTURE || l.specular_color_texture != NO_TEXTURE
            }),
            base_textures: layout.materials.iter().any(|m| {
                m.kind == MAT_GLTF_PBR
                    && (m.textures[0] != NO_TEXTURE || m.textures[1] != NO_TEXTURE)
            }),
            normal_maps: layout
                .materials
                .iter()
                .any(|m| m.kind == MAT_GLTF_PBR && m.textures[2] != NO_TEXTURE),
            varying_emission: layout.materials.iter().any(|m| {
                m.textures[3] != NO_TEXTURE || m.flags & MATERIAL_EMISSION_VERTEX_COLORED != 0
            }),
            adaptive: false,
        }
    }

    pub fn shader_defs(&self) -> Vec<ShaderDef> {
        let flags = [
            (self.next_event_estimation, "NEXT_EVENT_ESTIMATION"),
            (self.brute_force_traversal, "BRUTE_FORCE_TRAVERSAL"),
            (self.instances, "INSTANCES"),
            (self.alpha_tests, "ALPHA_TESTS"),
            (self.triangles_only, "TRIANGLES_ONLY"),
            (self.punctual_lights, "PUNCTUAL_LIGHTS"),
            (self.absorbing_media, "ABSORBING_MEDIA"),
            (self.wide_bvh, "WIDE_BVH"),
            (self.transmission, "TRANSMISSION"),
            (self.clearcoat, "CLEARCOAT"),
            (self.specular_textures, "SPECULAR_TEXTURES"),
            (self.base_textures, "BASE_TEXTURES"),
            (self.normal_maps, "NORMAL_MAPS"),
            (self.varying_emission, "VARYING_EMISSION"),
            (self.adaptive, "ADAPTIVE"),
        ];
        flags
            .into_iter()
            .filter(|(on, _)| *on)
            .map(|(_, name)| ShaderDef::Flag(name))
            .collect()
    }
}

/// One pass: rows `[band_start, band_start + band_rows)`, samples
/// `[sample_offset, sample_offset + samples)` of each of their pixels. Under
/// adaptive sampling the rows are rows of the active-pixel list (`width`
/// entries each), and `pixels` says how many of the band's slots hold one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pass {
    pub band_start: u32,
    pub band_rows: u32,
    /// Pixels the band covers: width x band_rows but at the list's end.
    pub pixels: u32,
    pub sample_offset: u32,
    pub samples: u32,
}

/// What a pass binds and where it reports.
pub struct PassResources<'a> {
    /// For small per-pass parameters of the integrator's own.
    pub queue: &'a wgpu::Queue,
    pub scene: &'a GpuScene,
    pub film: &'a Film,
    /// Holds the pass's `GpuFrameParams`, already written.
    pub frame: &'a wgpu::BindGroup,
    /// Times each kernel (one compute pass per dispatch) when present.
    pub profiler: Option<&'a KernelProfiler>,
}

impl PassResources<'_> {
    /// A compute pass with groups 0-2 bound, timestamped for `kernel` when profiling.
    pub fn begin<'e>(
        &self,
        encoder: &'e mut wgpu::CommandEncoder,
        kernel: &'static str,
    ) -> wgpu::ComputePass<'e> {
        let mut cpass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(kernel),
            timestamp_writes: self.profiler.and_then(|p| p.pass_writes(kernel)),
        });
        cpass.set_bind_group(0, &self.scene.bind_group, &[]);
        cpass.set_bind_group(1, &self.film.bind_group, &[]);
        cpass.set_bind_group(2, self.frame, &[]);
        cpass
    }
}

pub trait Integrator {
    /// Records one pass into `encoder`.
    fn encode_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        resources: &PassResources,
        pass: &Pass,
    );

    /// Invocations that share each pixel's samples in `pass` (the frame's
    /// `sample_lanes`); one unless the integrator spreads them.
    fn sample_lanes(&self, _pass: &Pass) -> u32 {
        1
    }

    /// Paths extended at each bounce so far, where the integrator counts them.
    fn live_paths_per_bounce(&self, _ctx: &GpuContext) -> Result<Option<Vec<u64>>> {
        Ok(None)
    }
}

/// What an integrator is built for.
#[derive(Clone, Copy, Debug)]
pub struct IntegratorSetup {
    pub kind: IntegratorKind,
    pub variant: KernelVariant,
    pub wavefront: WavefrontOptions,
    /// Film size (the wavefront sizes its path pool by it).
    pub width: u32,
    pub height: u32,
    pub max_depth: u32,
    /// Material classes the scene uses (`wavefront::material_classes`).
    pub material_classes: [bool; 3],
    pub tuning: KernelTuning,
}

/// Builds the integrator `setup.kind` names; `Auto` is resolved by the render job.
pub fn create(ctx: &GpuContext, setup: &IntegratorSetup) -> Result<Box<dyn Integrator + Send>> {
    match setup.kind {
        IntegratorKind::Megakernel => Ok(Box::new(Megakernel::new(ctx, setup)?)),
        IntegratorKind::Wavefront => Ok(Box::new(Wavefront::new(ctx, setup)?)),
        IntegratorKind::Auto => anyhow::bail!("the auto integrator is resolved before creation"),
    }
}
