//! Adapter selection and device creation.
//!
//! Ranking: a real GPU through Vulkan, then a CPU Vulkan (lavapipe), then GL.
//! `--adapter` / `CAUSTIC_ADAPTER` overrides it with `gpu`, `cpu`, `gl` or a
//! substring of the adapter's name.

use crate::gpu::bindings::BindGroupLayouts;
use crate::gpu::shaders::PipelineCache;
use anyhow::{Context, Result, bail};
use std::fmt;
use std::str::FromStr;
use std::sync::{Arc, OnceLock};

/// Storage buffers one kernel binds at most (the megakernel's; the
/// wavefront's extra four it checks itself).
pub const REQUIRED_STORAGE_BUFFERS: u32 = crate::gpu::bindings::SHARED_STORAGE_BUFFERS;
/// Below this a scene of any interest does not fit one binding.
pub const REQUIRED_STORAGE_BINDING_SIZE: u64 = 16 << 20;

#[derive(Clone, Debug, Default, PartialEq)]
pub enum AdapterChoice {
    #[default]
    Auto,
    Gpu,
    Cpu,
    Gl,
    /// The i-th Vulkan GPU (not CPU) in the driver's order: `gpu:0`,
    /// `gpu:1`, ... (one worker per GPU of a host).
    GpuIndex(usize),
    /// Case-insensitive substring of the adapter name.
    Name(String),
}

impl FromStr for AdapterChoice {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "" | "auto" => AdapterChoice::Auto,
            "gpu" => AdapterChoice::Gpu,
            "cpu" => AdapterChoice::Cpu,
            "gl" => AdapterChoice::Gl,
            lower => match lower.strip_prefix("gpu:").map(str::parse) {
                Some(Ok(i)) => AdapterChoice::GpuIndex(i),
                _ => AdapterChoice::Name(s.to_string()),
            },
        })
    }
}

impl fmt::Display for AdapterChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AdapterChoice::Auto => write!(f, "auto"),
            AdapterChoice::Gpu => write!(f, "gpu"),
            AdapterChoice::Cpu => write!(f, "cpu"),
            AdapterChoice::Gl => write!(f, "gl"),
            AdapterChoice::GpuIndex(i) => write!(f, "gpu:{i}"),
            AdapterChoice::Name(n) => write!(f, "{n}"),
        }
    }
}

/// Cheap to clone: wgpu's handles and the cache are shared.
#[derive(Clone)]
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
    pub layouts: BindGroupLayouts,
    /// The integrators' pipelines, shared by the jobs on this device.
    pub pipelines: Arc<PipelineCache>,
}

/// Lower is better.
fn rank(info: &wgpu::AdapterInfo) -> u32 {
    use wgpu::{Backend, DeviceType};
    match (info.backend, info.device_type) {
        (Backend::Vulkan, DeviceType::DiscreteGpu) => 0,
        (Backend::Vulkan, DeviceType::IntegratedGpu | DeviceType::VirtualGpu) => 1,
        (Backend::Vulkan, DeviceType::Cpu) => 2,
        (Backend::Vulkan, DeviceType::Other) => 3,
        (Backend::Gl, DeviceType::Cpu) => 5,
        (Backend::Gl, _) => 4,
        _ => 6,
    }
}

fn matches(choice: &AdapterChoice, info: &wgpu::AdapterInfo) -> bool {
    use wgpu::{Backend, DeviceType};
    match choice {
        AdapterChoice::Auto => true,
        AdapterChoice::Gpu | AdapterChoice::GpuIndex(_) => {
            info.backend == Backend::Vulkan && !matches!(info.device_type, DeviceType::Cpu)
        }
        AdapterChoice::Cpu => {
            info.backend == Backend::Vulkan && info.device_type == DeviceType::Cpu
        }
        AdapterChoice::Gl => info.backend == Backend::Gl,
        AdapterChoice::Name(n) => info.name.to_lowercase().contains(&n.to_lowercase()),
    }
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, driver {} {})",
        info.name, info.backend, info.device_type, info.driver, info.driver_info
    )
}

/// Why this adapter cannot run caustic, if it cannot.
fn unusable(adapter: &wgpu::Adapter) -> Option<String> {
    let limits = adapter.limits();
    let downlevel = adapter.get_downlevel_capabilities();
    if !downlevel
        .flags
        .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
    {
        return Some("it has no compute shaders".into());
    }
    if limits.max_storage_buffers_per_shader_stage < REQUIRED_STORAGE_BUFFERS {
        return Some(format!(
            "it offers {} storage buffers per shader stage, caustic needs {REQUIRED_STORAGE_BUFFERS}",
            limits.max_storage_buffers_per_shader_stage
        ));
    }
    if limits.max_storage_buffer_binding_size < REQUIRED_STORAGE_BINDING_SIZE {
        return Some(format!(
            "its storage bindings hold {} bytes, caustic needs {REQUIRED_STORAGE_BINDING_SIZE}",
            limits.max_storage_buffer_binding_size
        ));
    }
    None
}

/// `--adapters`: `all` (every usable GPU), or a comma-separated list of
/// adapter choices where a bare number N means `gpu:N`. The same adapter
/// may be named twice (two devices on one adapter).
pub fn parse_adapter_list(list: &str) -> Result<Vec<AdapterChoice>> {
    if list.trim().eq_ignore_ascii_case("all") {
        let gpus = pollster::block_on(usable_gpus());
        if gpus == 0 {
            bail!("--adapters all: no usable GPU (Vulkan, not a CPU adapter) is present");
        }
        return Ok((0..gpus).map(AdapterChoice::GpuIndex).collect());
    }
    list.split(',')
        .map(|item| {
            let item = item.trim();
            if item.is_empty() {
                bail!("--adapters `{list}` has an empty entry");
            }
            Ok(match item.parse::<usize>() {
                Ok(i) => AdapterChoice::GpuIndex(i),
                Err(_) => item.parse().expect("infallible"),
            })
        })
        .collect()
}

/// The process's one instance of `backends` (Vulkan or GL), never
/// destroyed. Destroying an instance can unload the driver, and Mesa's
/// lavapipe (22.3.6) leaves an exit handler behind that then points into
/// unmapped memory: a process that had made and dropped GPU contexts (a
/// server that was restarted in-process, the test binaries) crashed with
/// SIGSEGV as it exited. Kept alive, the driver stays loaded to the end.
fn instance(backends: wgpu::Backends) -> &'static wgpu::Instance {
    static INSTANCES: [OnceLock<wgpu::Instance>; 2] = [OnceLock::new(), OnceLock::new()];
    debug_assert!(backends == wgpu::Backends::VULKAN || backends == wgpu::Backends::GL);
    let slot = usize::from(backends == wgpu::Backends::GL);
    INSTANCES[slot].get_or_init(|| {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        wgpu::Instance::new(desc)
    })
}

/// Vulkan GPUs (not CPU adapters) that can run caustic: `gpu:0` .. `gpu:N-1`.
async fn usable_gpus() -> usize {
    instance(wgpu::Backends::VULKAN)
        .enumerate_adapters(wgpu::Backends::VULKAN)
        .await
        .iter()
        .filter(|a| matches(&AdapterChoice::Gpu, &a.get_info()) && unusable(a).is_none())
        .count()
}

impl GpuContext {
    pub fn new(choice: &AdapterChoice) -> Result<Self> {
        pollster::block_on(Self::new_async(choice))
    }

    pub async fn new_async(choice: &AdapterChoice) -> Result<Self> {
        // GL is only probed when no Vulkan adapter will do (or when asked for):
        // initialising EGL on a headless machine logs spurious driver errors.
        let mut rejected = Vec::new();
        let mut chosen = None;
        for backends in [wgpu::Backends::VULKAN, wgpu::Backends::GL] {
            if *choice == AdapterChoice::Gl && backends != wgpu::Backends::GL {
                continue;
            }
            let mut candidates: Vec<(u32, wgpu::Adapter)> = Vec::new();
            for adapter in instance(backends).enumerate_adapters(backends).await {
                let info = adapter.get_info();
                if !matches(choice, &info) {
                    continue;
                }
                match unusable(&adapter) {
                    Some(why) => rejected.push(format!("{}: {why}", describe(&info))),
                    None => candidates.push((rank(&info), adapter)),
                }
            }
            candidates.sort_by_key(|(r, _)| *r);
            let pick = match choice {
                // The stable sort keeps the driver's order among equal ranks.
                AdapterChoice::GpuIndex(i) => candidates.into_iter().nth(*i),
                _ => candidates.into_iter().next(),
            };
            if let Some((_, adapter)) = pick {
                chosen = Some(adapter);
                break;
            }
        }
        let Some(adapter) = chosen else {
            let mut msg = format!(
                "no usable adapter matches --adapter {choice}; install a GPU driver or Mesa's \
                 lavapipe (Debian: apt-get install mesa-vulkan-drivers)"
            );
            for r in &rejected {
                msg.push_str(&format!("\n  rejected {r}"));
            }
            bail!(msg);
        };
        let info = adapter.get_info();
        let offered = adapter.limits();
        let limits = wgpu::Limits {
            max_storage_buffers_per_shader_stage: offered.max_storage_buffers_per_shader_stage,
            max_storage_buffer_binding_size: offered.max_storage_buffer_binding_size,
            max_buffer_size: offered.max_buffer_size,
            max_compute_workgroups_per_dimension: offered.max_compute_workgroups_per_dimension,
            ..wgpu::Limits::downlevel_defaults()
        };
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("caustic"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .with_context(|| format!("creating a device on {}", describe(&info)))?;
        tracing::info!(
            adapter = %describe(&info),
            storage_binding_mib = limits.max_storage_buffer_binding_size >> 20,
            max_buffer_mib = limits.max_buffer_size >> 20,
            storage_buffers = limits.max_storage_buffers_per_shader_stage,
            timestamps = features.contains(wgpu::Features::TIMESTAMP_QUERY),
            "GPU ready"
        );
        let layouts = BindGroupLayouts::new(&device);
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            features,
            layouts,
            pipelines: Arc::default(),
        })
    }

    /// Empties the pipeline cache and the idle shader composers, so the
    /// next job composes and compiles its kernels as a fresh process does
    /// (the bench's timings of pipeline creation).
    pub fn forget_compiled_shaders(&self) {
        self.pipelines.clear();
        super::shaders::forget_composers();
    }

    /// "name (backend)" for logs and result files.
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// Blocks until the GPU has finished all submitted work.
    pub fn wait_idle(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .context("waiting for the GPU")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adapter_lists_name_indices_kinds_and_repeats() {
        let list = parse_adapter_list("0, 2,gpu:1,cpu,cpu").unwrap();
        assert_eq!(
            list,
            vec![
                AdapterChoice::GpuIndex(0),
                AdapterChoice::GpuIndex(2),
                AdapterChoice::GpuIndex(1),
                AdapterChoice::Cpu,
                AdapterChoice::Cpu
            ]
        );
        let e = parse_adapter_list("0,,1").unwrap_err().to_string();
        assert!(e.contains("empty entry"), "{e}");
    }

    #[test]
    fn adapters_are_named_by_kind_index_or_name() {
        let parse = |s: &str| s.parse::<AdapterChoice>().unwrap();
        assert_eq!(parse("gpu:1"), AdapterChoice::GpuIndex(1));
        assert_eq!(parse("GPU:0"), AdapterChoice::GpuIndex(0));
        assert_eq!(parse("gpu"), AdapterChoice::Gpu);
        assert_eq!(parse("gpu:x"), AdapterChoice::Name("gpu:x".into()));
        assert_eq!(parse("H100"), AdapterChoice::Name("H100".into()));
        assert_eq!(AdapterChoice::GpuIndex(3).to_string(), "gpu:3");
    }
}
