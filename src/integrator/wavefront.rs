//! The wavefront integrator (shaders/integrator/wavefront.wgsl): path state in
//! a pool of structure-of-arrays buffers, one kernel per stage of a bounce,
//! queues between them consumed through indirect dispatches. A pass is cut
//! into waves that fit the pool; every bounce of every wave is recorded into
//! the pass's one command buffer, so the CPU never waits inside a pass.

use super::{Integrator, IntegratorSetup, Pass, PassResources};
use crate::gpu::GpuContext;
use crate::gpu::bindings::{SHARED_STORAGE_BUFFERS, bind_buffers, storage_entry, uniform_entry};
use crate::gpu::readback::read_buffers;
use crate::gpu::shaders::{PipelineKey, ShaderDef, WAVEFRONT, pipeline_from_module, shader_module};
use crate::layout::{MAT_DIFFUSE, MAT_GLTF_PBR, SceneLayout};
use anyhow::{Result, anyhow, ensure};
use bytemuck::{Pod, Zeroable};
use std::sync::OnceLock;

/// Scheduling choices, on by default; off only to measure what they buy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WavefrontOptions {
    /// Extend only live paths (else every path of the wave, dead ones idle).
    pub compaction: bool,
    /// One queue and one specialised shade kernel per material class.
    pub material_sorting: bool,
    /// Paths alive after this many bounces are finished by one dispatch
    /// that traces each to the end (megakernel-style); None: every bounce is
    /// a wavefront bounce, however few paths it has.
    pub tail_bounce: Option<u32>,
    /// Caps the path pool (else sized to the film and the adapter): for
    /// memory-constrained devices, and for tests of passes split into waves.
    pub max_pool_paths: Option<u32>,
}

impl Default for WavefrontOptions {
    fn default() -> Self {
        WavefrontOptions {
            compaction: true,
            material_sorting: true,
            tail_bounce: Some(DEFAULT_TAIL_BOUNCE),
            max_pool_paths: None,
        }
    }
}

/// A few bounces after Russian roulette starts (DEFAULT_RR_START) few paths
/// are alive, and a wave of them no longer fills the device
/// (docs/benchmarks.md, live paths per bounce).
pub const DEFAULT_TAIL_BOUNCE: u32 = 8;

/// vec4 fields of path state (F_* in the shader).
const STATE_FIELDS: u64 = 13;
/// Queues of `pool` entries: two of rays, three of material classes, shadows.
const QUEUES: u64 = 6;
/// Largest pool: enough paths to fill an H100 at 1080p (docs/benchmarks.md).
const MAX_POOL: u64 = 1 << 21;

// Indirect dispatch arguments (ARGS_* in the shader), in words.
const ARGS_GENERATE: u64 = 0;
const ARGS_EXTEND: u64 = 3;
const ARGS_SHADE: u64 = 6;
const ARGS_CONNECT: u64 = 15;
const ARGS_ACCUMULATE: u64 = 18;
const ARGS_WORDS: u64 = 21;
// Control words (CTRL_* in the shader): those reset at the start of every
// pass (the wave counter is among them), then the live-path statistics.
const PASS_WORDS: u64 = 16;
const LIVE_PER_BOUNCE: u64 = 16;
const LIVE_BOUNCES: usize = 64;
const CONTROL_WORDS: u64 = LIVE_PER_BOUNCE + LIVE_BOUNCES as u64;

/// Storage buffers a wavefront kernel binds at most: those every kernel
/// binds and its own four.
pub const STORAGE_BUFFERS: u32 = SHARED_STORAGE_BUFFERS + 4;

/// `WaveParams` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
struct GpuWaveParams {
    pool: u32,
    pixels_per_wave: u32,
    samples_per_wave: u32,
    chunks_per_round: u32,
}

/// How a pass of `band_pixels` pixels x `samples` samples is cut into waves
/// of at most `pool` paths: whole sample rounds of the band when it fits,
/// else chunks of pixels one sample at a time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct WavePlan {
    pixels_per_wave: u32,
    samples_per_wave: u32,
    chunks_per_round: u32,
    waves: u32,
}

impl WavePlan {
    fn new(band_pixels: u32, samples: u32, pool: u32) -> Self {
        let (pixels_per_wave, samples_per_wave) = if band_pixels >= pool {
            (pool, 1)
        } else {
            (band_pixels, (pool / band_pixels).min(samples))
        };
        let chunks_per_round = band_pixels.div_ceil(pixels_per_wave);
        WavePlan {
            pixels_per_wave,
            samples_per_wave,
            chunks_per_round,
            waves: chunks_per_round * samples.div_ceil(samples_per_wave),
        }
    }

    /// Wave `w`'s (first pixel, pixels, first sample, samples), as `begin_wave` computes it.
    #[cfg(test)]
    fn wave(&self, w: u32, band_pixels: u32, samples: u32) -> (u32, u32, u32, u32) {
        let round = w / self.chunks_per_round;
        let first = (w % self.chunks_per_round) * self.pixels_per_wave;
        let first_sample = round * self.samples_per_wave;
        (
            first,
            self.pixels_per_wave.min(band_pixels - first),
            first_sample,
            self.samples_per_wave.min(samples - first_sample),
        )
    }
}

pub struct Wavefront {
    pool: u32,
    /// Bounces recorded per wave: the frame's max_depth (FrameParams).
    max_depth: u32,
    tail_bounce: Option<u32>,
    sorted: bool,
    begin_wave: wgpu::ComputePipeline,
    generate: wgpu::ComputePipeline,
    extend: wgpu::ComputePipeline,
    prepare_shade: wgpu::ComputePipeline,
    /// With sorting, (class, kernel) for each material class the scene
    /// has; else one kernel for all on queue 0.
    shade: Vec<(usize, wgpu::ComputePipeline)>,
    prepare_next: wgpu::ComputePipeline,
    connect: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    accumulate: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    control: wgpu::Buffer,
    dispatch_args: wgpu::Buffer,
    /// Group 3 of the per-path kernels.
    paths_group: wgpu::BindGroup,
    /// Group 3 of the one-thread kernels: also the dispatch arguments.
    prepare_group: wgpu::BindGroup,
}

/// Paths the pool holds for a `width` x `height` film: eight samples of every
/// pixel (fewer waves, so fewer dispatches per sample), within the adapter's
/// binding size and what one dispatch can cover.
fn pool_size(limits: &wgpu::Limits, width: u32, height: u32, group: u32) -> u32 {
    let group = group as u64;
    let bytes_per_path = STATE_FIELDS * 16;
    let binding = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    let dispatch = limits.max_compute_workgroups_per_dimension as u64 * group;
    let cap = (binding / bytes_per_path).min(dispatch).min(MAX_POOL);
    (width as u64 * height as u64 * 8).clamp(group.min(cap), cap) as u32
}

/// Paths in the pool of a wavefront integrator built for `setup`: a pass
/// of at least this many paths runs in full waves only.
pub fn pool_paths(limits: &wgpu::Limits, setup: &IntegratorSetup) -> u32 {
    let cap = setup.wavefront.max_pool_paths.unwrap_or(u32::MAX).max(1);
    pool_size(
        limits,
        setup.width,
        setup.height,
        setup.tuning.wavefront_group,
    )
    .min(cap)
}

impl Wavefront {
    pub fn new(ctx: &GpuContext, setup: &IntegratorSetup) -> Result<Self> {
        let options = setup.wavefront;
        let offered = ctx.limits.max_storage_buffers_per_shader_stage;
        ensure!(
            offered >= STORAGE_BUFFERS,
            "the wavefront integrator binds {STORAGE_BUFFERS} storage buffers per shader stage and \
             this adapter offers {offered}: use --integrator megakernel"
        );
        let device = &ctx.device;
        let group = setup.tuning.wavefront_group;
        ensure!(
            group.is_power_of_two()
                && (32..=ctx.limits.max_compute_invocations_per_workgroup).contains(&group),
            "the wavefront workgroup size must be a power of two from 32 to the adapter's {}, got {group}",
            ctx.limits.max_compute_invocations_per_workgroup
        );
        // The path state's status word keeps the depth in 16 bits.
        ensure!(
            setup.max_depth < 1 << 16,
            "the wavefront integrator tracks depths below 65536, got a max depth of {}",
            setup.max_depth
        );
        let pool = pool_paths(&ctx.limits, setup);
        let mut entries = vec![
            uniform_entry(0),
            storage_entry(1, false),
            storage_entry(2, false),
            storage_entry(3, false),
        ];
        let paths_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("wavefront paths"),
            entries: &entries,
        });
        entries.push(storage_entry(4, false));
        let prepare_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("wavefront prepare"),
            entries: &entries,
        });
        let paths_pipeline_layout =
            ctx.layouts
                .pipeline_layout(device, "wavefront paths", &[&paths_layout]);
        let prepare_pipeline_layout =
            ctx.layouts
                .pipeline_layout(device, "wavefront prepare", &[&prepare_layout]);
        let mut defs = setup.variant.shader_defs();
        defs.push(ShaderDef::UInt("WAVEFRONT_GROUP", group));
        if options.material_sorting {
            defs.push(ShaderDef::Flag("SORT_MATERIALS"));
        }
        if !options.compaction {
            defs.push(ShaderDef::Flag("NO_COMPACTION"));
        }
        // One composed module for every entry point but the class-specialised
        // shade kernels (composing is most of the set-up time), composed only
        // if one of them is not in the device's cache. Every kernel compiles
        // on its own thread (wgpu's error scopes are per thread): the shade
        // modules compose beside the shared one, and its entry points compile
        // side by side once it is there.
        let paths = ("wavefront paths", &paths_pipeline_layout);
        let prepare = ("wavefront prepare", &prepare_pipeline_layout);
        let kernels = [
            ("begin_wave", prepare),
            ("generate", paths),
            ("extend", paths),
            ("prepare_shade", prepare),
            ("prepare_next", prepare),
            ("connect", paths),
            ("finish", paths),
            ("accumulate", paths),
        ];
        // Classes no primitive uses get no kernel and no dispatches.
        let shade_classes: Vec<(usize, Option<ShaderDef>)> = if options.material_sorting {
            ["SHADE_DIFFUSE", "SHADE_SPECULAR", "SHADE_PBR"]
                .into_iter()
                .enumerate()
                .filter(|(class, _)| setup.material_classes[*class])
                .map(|(class, def)| (class, Some(ShaderDef::Flag(def))))
                .collect()
        } else {
            vec![(0, None)]
        };
        let module: OnceLock<std::result::Result<wgpu::ShaderModule, String>> = OnceLock::new();
        let kernel = |entry: &'static str, (layout_name, layout): (_, &wgpu::PipelineLayout)| {
            let key = PipelineKey::new(&WAVEFRONT, &defs, entry, layout_name);
            ctx.pipelines.get_or_create(key, || {
                let composed = module
                    .get_or_init(|| {
                        shader_module(device, &WAVEFRONT, &defs).map_err(|e| format!("{e:#}"))
                    })
                    .as_ref()
                    .map_err(|e| anyhow!("{e}"))?;
                pipeline_from_module(device, composed, entry, layout)
            })
        };
        let shade_kernel = |class_def: Option<ShaderDef>| {
            let mut all = defs.clone();
            all.extend(class_def);
            let key = PipelineKey::new(&WAVEFRONT, &all, "shade", paths.0);
            ctx.pipelines.get_or_create(key, || {
                let module = shader_module(device, &WAVEFRONT, &all)?;
                pipeline_from_module(device, &module, "shade", &paths_pipeline_layout)
            })
        };
        let (shade, built) = std::thread::scope(|scope| {
            let shade: Vec<_> = shade_classes
                .iter()
                .map(|&(class, def)| (class, scope.spawn(move || shade_kernel(def))))
                .collect();
            let built: Vec<_> = kernels
                .map(|(entry, layout)| scope.spawn(move || kernel(entry, layout)))
                .into_iter()
                .collect();
            let join = |h: std::thread::ScopedJoinHandle<'_, Result<wgpu::ComputePipeline>>| {
                h.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            };
            let shade = shade
                .into_iter()
                .map(|(class, h)| Ok((class, join(h)?)))
                .collect::<Result<Vec<_>>>();
            let built = built.into_iter().map(join).collect::<Result<Vec<_>>>();
            (shade, built)
        });
        let (shade, built) = (shade?, built?);
        let [
            begin_wave,
            generate,
            extend,
            prepare_shade,
            prepare_next,
            connect,
            finish,
            accumulate,
        ]: [wgpu::ComputePipeline; 8] = built.try_into().expect("one pipeline per kernel");
        let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let storage = wgpu::BufferUsages::STORAGE;
        let params = buffer(
            "wave params",
            std::mem::size_of::<GpuWaveParams>() as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let state = buffer("path state", pool as u64 * STATE_FIELDS * 16, storage);
        let queues = buffer("path queues", pool as u64 * QUEUES * 4, storage);
        let control = buffer(
            "wavefront control",
            CONTROL_WORDS * 4,
            storage | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        );
        let dispatch_args = buffer(
            "wavefront dispatch arguments",
            ARGS_WORDS * 4,
            storage | wgpu::BufferUsages::INDIRECT,
        );
        let mut buffers = vec![&params, &state, &queues, &control];
        let paths_group = bind_buffers(device, "wavefront paths", &paths_layout, &buffers);
        buffers.push(&dispatch_args);
        let prepare_group = bind_buffers(device, "wavefront prepare", &prepare_layout, &buffers);
        Ok(Wavefront {
            pool,
            max_depth: setup.max_depth,
            tail_bounce: options.tail_bounce,
            sorted: options.material_sorting,
            begin_wave,
            generate,
            extend,
            prepare_shade,
            shade,
            prepare_next,
            connect,
            finish,
            accumulate,
            params,
            control,
            dispatch_args,
            paths_group,
            prepare_group,
        })
    }
}

/// One dispatch of a pass.
struct Step<'a> {
    kernel: &'static str,
    pipeline: &'a wgpu::ComputePipeline,
    /// A one-thread kernel (binds the dispatch arguments), else indirect
    /// from this word of them.
    indirect: Option<u64>,
}

/// Shade kernels by material class (CLASS_* in the shader).
const SHADE_KERNELS: [&str; 3] = ["shade_diffuse", "shade_specular", "shade_pbr"];

/// Which material classes (diffuse, specular, glTF PBR; CLASS_* in the
/// shader) the scene's primitives use.
pub fn material_classes(layout: &SceneLayout) -> [bool; 3] {
    let mut used = [false; 3];
    for prim in &layout.info {
        let class = match layout.materials[prim.material as usize].kind {
            MAT_DIFFUSE => 0,
            MAT_GLTF_PBR => 2,
            _ => 1,
        };
        used[class] = true;
    }
    used
}

impl Wavefront {
    /// Every dispatch of a pass of `waves` waves, in order.
    fn steps(&self, waves: u32) -> Vec<Step<'_>> {
        let single = |kernel, pipeline| Step {
            kernel,
            pipeline,
            indirect: None,
        };
        let indirect = |kernel, pipeline, word| Step {
            kernel,
            pipeline,
            indirect: Some(word),
        };
        let mut steps = Vec::new();
        for _ in 0..waves {
            steps.push(single("begin_wave", &self.begin_wave));
            steps.push(indirect("generate", &self.generate, ARGS_GENERATE));
            // Bounce b extends the rays of paths with b scattering events;
            // path_hit (shaders/integrator/path.wgsl) ends every path at max_depth.
            for bounce in 0..=self.max_depth {
                if Some(bounce) == self.tail_bounce {
                    // Its rays are those prepare_next sized ARGS_EXTEND for.
                    steps.push(indirect("finish", &self.finish, ARGS_EXTEND));
                    break;
                }
                steps.push(indirect("extend", &self.extend, ARGS_EXTEND));
                steps.push(single("prepare_shade", &self.prepare_shade));
                for (class, shade) in &self.shade {
                    let kernel = if self.sorted {
                        SHADE_KERNELS[*class]
                    } else {
                        "shade"
                    };
                    steps.push(indirect(kernel, shade, ARGS_SHADE + 3 * *class as u64));
                }
                steps.push(single("prepare_next", &self.prepare_next));
                steps.push(indirect("connect", &self.connect, ARGS_CONNECT));
            }
            steps.push(indirect("accumulate", &self.accumulate, ARGS_ACCUMULATE));
        }
        steps
    }

    fn run(&self, cpass: &mut wgpu::ComputePass, step: &Step) {
        cpass.set_pipeline(step.pipeline);
        match step.indirect {
            Some(word) => {
                cpass.set_bind_group(3, &self.paths_group, &[]);
                cpass.dispatch_workgroups_indirect(&self.dispatch_args, word * 4);
            }
            None => {
                cpass.set_bind_group(3, &self.prepare_group, &[]);
                cpass.dispatch_workgroups(1, 1, 1);
            }
        }
    }
}

impl Integrator for Wavefront {
    fn encode_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        resources: &PassResources,
        pass: &Pass,
    ) {
        let band_pixels = pass.pixels;
        let plan = WavePlan::new(band_pixels, pass.samples, self.pool);
        let params = GpuWaveParams {
            pool: self.pool,
            pixels_per_wave: plan.pixels_per_wave,
            samples_per_wave: plan.samples_per_wave,
            chunks_per_round: plan.chunks_per_round,
        };
        resources
            .queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        encoder.clear_buffer(&self.control, 0, Some(PASS_WORDS * 4));
        let steps = self.steps(plan.waves);
        if resources.profiler.is_some() {
            for step in &steps {
                let mut cpass = resources.begin(encoder, step.kernel);
                self.run(&mut cpass, step);
            }
        } else {
            let mut cpass = resources.begin(encoder, "wavefront");
            for step in &steps {
                self.run(&mut cpass, step);
            }
        }
    }

    fn live_paths_per_bounce(&self, ctx: &GpuContext) -> Result<Option<Vec<u64>>> {
        let words = read_buffers(ctx, &[(&self.control, CONTROL_WORDS * 4)])?;
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&words[0]);
        Ok(Some(
            words[LIVE_PER_BOUNCE as usize..]
                .iter()
                .map(|&w| w as u64)
                .collect(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The buffer sizes and offsets here against the shader's F_*, Q_*,
    /// ARGS_* and CTRL_* constants, and `GpuWaveParams` against `WaveParams`.
    #[test]
    fn layouts_match_the_shader() {
        use crate::gpu::reflect::Reflected;
        use crate::{rust_constants, rust_layout};
        let wgsl = Reflected::compose(&WAVEFRONT, &[ShaderDef::UInt("WAVEFRONT_GROUP", 64)]);
        assert_eq!(
            wgsl.struct_layout(None, "WaveParams"),
            rust_layout!(GpuWaveParams {
                pool,
                pixels_per_wave,
                samples_per_wave,
                chunks_per_round,
            })
        );
        wgsl.assert_constants(
            None,
            &rust_constants![
                ARGS_GENERATE,
                ARGS_EXTEND,
                ARGS_SHADE,
                ARGS_CONNECT,
                ARGS_ACCUMULATE
            ],
        );
        // Each dispatch is three words; the shade dispatches one per class.
        assert_eq!(ARGS_WORDS, ARGS_ACCUMULATE + 3);
        assert_eq!(ARGS_CONNECT, ARGS_SHADE + 3 * 3);
        assert_eq!(STATE_FIELDS, wgsl.constant(None, "F_MEDIUM") + 1);
        assert_eq!(QUEUES, wgsl.constant(None, "Q_SHADOW") + 1);
        wgsl.assert_constants(
            None,
            &[
                ("CTRL_LIVE_PER_BOUNCE", LIVE_PER_BOUNCE),
                ("LIVE_BOUNCES", LIVE_BOUNCES as u64),
            ],
        );
        // The words reset per pass hold every per-pass control word.
        assert!(wgsl.constant(None, "CTRL_BOUNCE") < PASS_WORDS);
        const { assert!(PASS_WORDS <= LIVE_PER_BOUNCE) };
    }

    #[test]
    fn waves_cover_every_pixel_sample_once() {
        for (band_pixels, samples, pool) in [(37, 9, 64), (37, 9, 16), (64, 3, 64), (5, 1, 1024)] {
            let plan = WavePlan::new(band_pixels, samples, pool);
            let mut seen = vec![0u32; (band_pixels * samples) as usize];
            for w in 0..plan.waves {
                let (first, pixels, first_sample, wave_samples) =
                    plan.wave(w, band_pixels, samples);
                assert!(pixels * wave_samples <= pool, "wave {w} fits the pool");
                for s in first_sample..first_sample + wave_samples {
                    for p in first..first + pixels {
                        seen[(s * band_pixels + p) as usize] += 1;
                    }
                }
            }
            assert!(
                seen.iter().all(|&n| n == 1),
                "{band_pixels} px x {samples} spp, pool {pool}"
            );
        }
    }
}
