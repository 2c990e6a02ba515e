//! WGSL composition with naga_oil: the modules under shaders/ are embedded in
//! the binary, imported by their `#define_import_path`, and each kernel is
//! compiled with the shader defs (`#ifdef`) that specialise it to a scene.

use anyhow::{Result, anyhow};
use naga_oil::compose::{
    ComposableModuleDescriptor, Composer, NagaModuleDescriptor, ShaderDefValue, ShaderLanguage,
    ShaderType,
};
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::Mutex;

macro_rules! shader {
    ($path:literal) => {
        (
            $path,
            include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $path)),
        )
    };
}

/// Importable modules, each after the modules it imports.
const MODULES: &[(&str, &str)] = &[
    shader!("common/math.wgsl"),
    shader!("common/rng.wgsl"),
    shader!("common/sampling.wgsl"),
    shader!("geometry/triangle.wgsl"),
    shader!("geometry/affine.wgsl"),
    shader!("geometry/sphere.wgsl"),
    shader!("geometry/offset.wgsl"),
    shader!("material.wgsl"),
    shader!("scene.wgsl"),
    shader!("camera.wgsl"),
    shader!("environment.wgsl"),
    shader!("texture.wgsl"),
    shader!("geometry/vertex.wgsl"),
    shader!("coverage.wgsl"),
    shader!("bvh.wgsl"),
    shader!("surface.wgsl"),
    shader!("shading.wgsl"),
    shader!("bsdf/sample.wgsl"),
    shader!("bsdf/lambert.wgsl"),
    shader!("bsdf/mirror.wgsl"),
    shader!("bsdf/dielectric.wgsl"),
    shader!("bsdf/ggx.wgsl"),
    shader!("bsdf/gltf_pbr.wgsl"),
    shader!("bsdf/clearcoat.wgsl"),
    shader!("bsdf/bsdf.wgsl"),
    shader!("lights.wgsl"),
    shader!("film/accumulate.wgsl"),
    shader!("integrator/frame.wgsl"),
    shader!("integrator/path.wgsl"),
];

/// A kernel's top-level WGSL file (it has entry points, no import path).
pub struct KernelSource {
    pub path: &'static str,
    pub source: &'static str,
}

pub const MEGAKERNEL: KernelSource = kernel(
    "integrator/megakernel.wgsl",
    include_str!("../../shaders/integrator/megakernel.wgsl"),
);
pub const WAVEFRONT: KernelSource = kernel(
    "integrator/wavefront.wgsl",
    include_str!("../../shaders/integrator/wavefront.wgsl"),
);
pub const ATROUS: KernelSource = kernel(
    "denoise/atrous.wgsl",
    include_str!("../../shaders/denoise/atrous.wgsl"),
);
pub const ADAPTIVE_TILES: KernelSource = kernel(
    "film/adaptive.wgsl",
    include_str!("../../shaders/film/adaptive.wgsl"),
);
pub const RAYS: KernelSource = kernel(
    "bench/rays.wgsl",
    include_str!("../../shaders/bench/rays.wgsl"),
);
pub const SAMPLING_PROBE: KernelSource = kernel(
    "tests/sampling_probe.wgsl",
    include_str!("../../shaders/tests/sampling_probe.wgsl"),
);

const fn kernel(path: &'static str, source: &'static str) -> KernelSource {
    KernelSource { path, source }
}

/// An importable module composed on its own, as a kernel without entry
/// points: its items keep their names, and naga keeps the unused ones
/// (src/gpu/reflect.rs reads them).
pub fn module_as_kernel(path: &str) -> Option<KernelSource> {
    MODULES
        .iter()
        .find(|(p, _)| *p == path)
        .map(|&(path, source)| kernel(path, source))
}

/// One shader def: a flag that switches an `#ifdef` on, or a value that
/// also replaces `#{NAME}` in the source.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShaderDef {
    Flag(&'static str),
    UInt(&'static str, u32),
}

/// Composes `kernel` with the given defs into a validated naga module.
pub fn compose(kernel: &KernelSource, defs: &[ShaderDef]) -> Result<wgpu::naga::Module> {
    let mut composer = COMPOSERS.take()?;
    let module = compose_with(&mut composer, kernel, defs)?;
    // A composer whose composition failed is dropped, not trusted again.
    COMPOSERS.put_back(composer);
    Ok(module)
}

fn compose_with(
    composer: &mut Composer,
    kernel: &KernelSource,
    defs: &[ShaderDef],
) -> Result<wgpu::naga::Module> {
    let shader_defs: HashMap<String, ShaderDefValue> = defs
        .iter()
        .map(|d| match *d {
            ShaderDef::Flag(name) => (name.to_string(), ShaderDefValue::Bool(true)),
            ShaderDef::UInt(name, value) => (name.to_string(), ShaderDefValue::UInt(value)),
        })
        .collect();
    let made = composer.make_naga_module(NagaModuleDescriptor {
        source: kernel.source,
        file_path: kernel.path,
        shader_type: ShaderType::Wgsl,
        shader_defs,
        additional_imports: &[],
    });
    made.map_err(|e| anyhow!("shader {}: {}", kernel.path, e.emit_to_string(composer)))
}

/// Drops the idle composers, so the next composition starts from the
/// unspecialised modules as a fresh process does (the bench's timings).
pub fn forget_composers() {
    COMPOSERS.forget();
}

/// Composers holding every module of `MODULES`, kept between compositions:
/// adding the modules is about a quarter of a first composition, and a
/// composer keeps each module it has specialised to a set of defs, so a
/// later kernel importing it with the same defs composes in a tenth of the
/// time. A composer serves one composition at a time; parallel compositions
/// each take one (a new one when none is idle).
struct ComposerPool {
    idle: Mutex<Vec<Composer>>,
}

static COMPOSERS: ComposerPool = ComposerPool {
    idle: Mutex::new(Vec::new()),
};

impl ComposerPool {
    fn take(&self) -> Result<Composer> {
        match self.lock().pop() {
            Some(composer) => Ok(composer),
            None => new_composer(),
        }
    }

    fn forget(&self) {
        self.lock().clear();
    }

    fn put_back(&self, composer: Composer) {
        self.lock().push(composer);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Composer>> {
        self.idle
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// A composer holding every module of `MODULES` (unspecialised).
fn new_composer() -> Result<Composer> {
    let mut composer = Composer::default();
    for (path, source) in MODULES {
        let added = composer.add_composable_module(ComposableModuleDescriptor {
            source,
            file_path: path,
            language: ShaderLanguage::Wgsl,
            as_name: None,
            additional_imports: &[],
            shader_defs: HashMap::new(),
        });
        if let Err(e) = added {
            return Err(anyhow!(
                "shader module {path}: {}",
                e.emit_to_string(&composer)
            ));
        }
    }
    Ok(composer)
}

/// Compiles `kernel` to a compute pipeline, turning wgpu validation errors
/// into a Result instead of a panic.
pub fn compute_pipeline(
    device: &wgpu::Device,
    kernel: &KernelSource,
    defs: &[ShaderDef],
    entry_point: &str,
    layout: &wgpu::PipelineLayout,
) -> Result<wgpu::ComputePipeline> {
    let module = shader_module(device, kernel, defs)?;
    pipeline_from_module(device, &module, entry_point, layout)
}

/// What wgpu adds to every shader: bounds checks where the driver does not
/// make out-of-range accesses safe itself, but no loop bounding (a counter
/// in every loop, so that the driver's compiler may never assume a loop
/// ends), which slowed the BVH walks (docs/benchmarks.md,
/// "Loop bounding").
const RUNTIME_CHECKS: wgpu::ShaderRuntimeChecks = wgpu::ShaderRuntimeChecks {
    force_loop_bounding: false,
    ..wgpu::ShaderRuntimeChecks::checked()
};

/// `kernel` composed with `defs` and validated, for several entry points.
pub fn shader_module(
    device: &wgpu::Device,
    kernel: &KernelSource,
    defs: &[ShaderDef],
) -> Result<wgpu::ShaderModule> {
    let module = compose(kernel, defs)?;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    // SAFETY: create_shader_module_trusted asks that no shader loop runs
    // forever when loop bounding is off. Every loop in shaders/ ends by
    // construction: the BVH walks pop a finite stack or clear a finite set
    // of bits per iteration, the binary searches shrink their range, a path
    // ends at max_depth, and the counted loops step by at least one (the
    // megakernel's lanes: `lanes_for`). Bounds checks stay on.
    let shader = unsafe {
        device.create_shader_module_trusted(
            wgpu::ShaderModuleDescriptor {
                label: Some(kernel.path),
                source: wgpu::ShaderSource::Naga(Cow::Owned(module)),
            },
            RUNTIME_CHECKS,
        )
    };
    if let Some(err) = pollster::block_on(scope.pop()) {
        return Err(anyhow!("compiling {} (defs {defs:?}): {err}", kernel.path));
    }
    Ok(shader)
}

/// The compute pipeline of one entry point of a validated module.
pub fn pipeline_from_module(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    entry_point: &str,
    layout: &wgpu::PipelineLayout,
) -> Result<wgpu::ComputePipeline> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry_point),
        layout: Some(layout),
        module,
        entry_point: Some(entry_point),
        compilation_options: Default::default(),
        cache: None,
    });
    if let Some(err) = pollster::block_on(scope.pop()) {
        return Err(anyhow!("creating the {entry_point} pipeline: {err}"));
    }
    Ok(pipeline)
}

/// What a cached pipeline was built from. `layout` names the pipeline
/// layout's shape: the bind group layouts a kernel binds are created with
/// the same entries every time, and WebGPU treats bind group layouts with
/// equal entries as interchangeable.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct PipelineKey {
    pub kernel: &'static str,
    pub defs: Vec<ShaderDef>,
    pub entry_point: &'static str,
    pub layout: &'static str,
}

impl PipelineKey {
    pub fn new(
        kernel: &KernelSource,
        defs: &[ShaderDef],
        entry_point: &'static str,
        layout: &'static str,
    ) -> Self {
        PipelineKey {
            kernel: kernel.path,
            defs: defs.to_vec(),
            entry_point,
            layout,
        }
    }
}

/// The integrators' compiled pipelines on one device. Composing and
/// compiling a kernel costs tens to hundreds of milliseconds (more than a
/// short render on a fast GPU); jobs whose scenes specialise the kernels
/// the same way (the server's usual case: one scene rendered again, or
/// scenes of the same kind) reuse them.
#[derive(Default)]
pub struct PipelineCache {
    pipelines: Mutex<HashMap<PipelineKey, wgpu::ComputePipeline>>,
}

impl PipelineCache {
    /// The pipeline of `key`, created by `create` on a miss. The lock is
    /// not held while creating: two jobs missing the same key at once each
    /// build it, and one is kept.
    pub fn get_or_create(
        &self,
        key: PipelineKey,
        create: impl FnOnce() -> Result<wgpu::ComputePipeline>,
    ) -> Result<wgpu::ComputePipeline> {
        if let Some(pipeline) = self.lock().get(&key) {
            return Ok(pipeline.clone());
        }
        let pipeline = create()?;
        Ok(self.lock().entry(key).or_insert(pipeline).clone())
    }

    /// Forgets every pipeline, so that the next jobs create theirs as a
    /// fresh process would (the bench's timings of pipeline creation).
    pub fn clear(&self) {
        self.lock().clear();
    }

    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<PipelineKey, wgpu::ComputePipeline>> {
        // A panic while holding the lock leaves the map whole.
        self.pipelines
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A composer that has specialised the modules to other defs composes
    /// exactly the module a fresh one does: its cache of specialised modules
    /// must key on every def a module reads.
    #[test]
    fn a_reused_composer_composes_what_a_fresh_one_does() {
        use ShaderDef::{Flag, UInt};
        let base = [
            UInt("TILE_WIDTH", 8),
            UInt("TILE_HEIGHT", 8),
            UInt("WAVEFRONT_GROUP", 64),
        ];
        let scenes: [&[ShaderDef]; 4] = [
            &[],
            &[
                Flag("WIDE_BVH"),
                Flag("NEXT_EVENT_ESTIMATION"),
                Flag("TRIANGLES_ONLY"),
            ],
            &[
                Flag("INSTANCES"),
                Flag("ALPHA_TESTS"),
                Flag("TRANSMISSION"),
                Flag("ABSORBING_MEDIA"),
            ],
            &[Flag("WIDE_BVH"), Flag("PUNCTUAL_LIGHTS"), Flag("SHADE_PBR")],
        ];
        let mut reused = new_composer().unwrap();
        for kernel in [&MEGAKERNEL, &WAVEFRONT] {
            let mut distinct = std::collections::HashSet::new();
            for scene in scenes {
                let defs: Vec<ShaderDef> = base.iter().chain(scene).copied().collect();
                let fresh = compose_with(&mut new_composer().unwrap(), kernel, &defs).unwrap();
                let again = compose_with(&mut reused, kernel, &defs).unwrap();
                let fresh = format!("{fresh:?}");
                assert_eq!(fresh, format!("{again:?}"), "{} with {defs:?}", kernel.path);
                distinct.insert(fresh);
            }
            // The comparison sees the defs at all: each scene's module differs.
            assert_eq!(distinct.len(), scenes.len(), "{}", kernel.path);
        }
    }
}
