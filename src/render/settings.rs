//! What a render is asked for: the settings of a job (image, samples,
//! integrator, switches for the bench's ablations) and the layout options
//! they imply.

use super::adaptive::AdaptiveSettings;
use crate::integrator::{IntegratorKind, KernelTuning, WavefrontOptions};
use crate::layout::{self, BvhWidth, Instancing, LayoutOptions, SceneLayout};
use crate::scene::Scene;
use anyhow::Result;
use glam::Vec3;
use std::time::Duration;

pub const DEFAULT_WIDTH: u32 = 512;
pub const DEFAULT_HEIGHT: u32 = 512;
pub const DEFAULT_SPP: u32 = 64;
pub const DEFAULT_MAX_DEPTH: u32 = 32;
/// Russian roulette starts after this many scattering events.
pub const DEFAULT_RR_START: u32 = 5;

#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub seed: u32,
    pub integrator: IntegratorKind,
    /// The wavefront integrator's scheduling switches (ablations).
    pub wavefront: WavefrontOptions,
    /// Workgroup sizes of both integrators.
    pub tuning: KernelTuning,
    /// Next-event estimation with MIS (used only where the scene has lights).
    pub next_event_estimation: bool,
    pub rr_start: u32,
    /// Test every primitive per ray instead of the BVH (benchmark ablation).
    pub brute_force_traversal: bool,
    /// Which meshes placed several times are stored once, under a
    /// two-level BVH (the others are copied per placement).
    pub instancing: Instancing,
    pub bvh: BvhWidth,
    /// Time every kernel with timestamp queries (one compute pass per
    /// dispatch, so slower; where the adapter has them).
    pub profile_kernels: bool,
    /// Overrides the scene's environment with a constant colour.
    pub environment: Option<Vec3>,
    /// Wall time one pass aims for.
    pub pass_target: Duration,
    /// Stop sampling tiles that reach a noise threshold (src/render/adaptive.rs).
    pub adaptive: Option<AdaptiveSettings>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
            spp: DEFAULT_SPP,
            max_depth: DEFAULT_MAX_DEPTH,
            seed: 0,
            // The CLI and the server default to `auto`; embedders and tests
            // get the megakernel without the trial's second compile.
            integrator: IntegratorKind::Megakernel,
            wavefront: WavefrontOptions::default(),
            tuning: KernelTuning::default(),
            next_event_estimation: true,
            rr_start: DEFAULT_RR_START,
            brute_force_traversal: false,
            instancing: Instancing::default(),
            bvh: BvhWidth::default(),
            profile_kernels: false,
            environment: None,
            pass_target: Duration::from_millis(40),
            adaptive: None,
        }
    }
}

impl RenderSettings {
    /// Defaults, then the scene file's settings.
    pub fn for_scene(scene: &Scene) -> Self {
        let d = RenderSettings::default();
        let s = &scene.settings;
        RenderSettings {
            width: s.width.unwrap_or(d.width),
            height: s.height.unwrap_or(d.height),
            spp: s.spp.unwrap_or(d.spp),
            max_depth: s.max_depth.unwrap_or(d.max_depth),
            ..d
        }
    }
}

/// The scene's GPU layout (src/layout/).
pub fn lay_out(scene: &Scene, options: &LayoutOptions) -> Result<SceneLayout> {
    layout::build_with(scene, options)
}

impl LayoutOptions {
    /// How a render with `settings` lays its scene out for a device whose
    /// storage bindings hold `max_binding_bytes`: the one source of layout
    /// options for the CLI, the server and the bench.
    pub fn for_settings(settings: &RenderSettings, max_binding_bytes: u64) -> Self {
        LayoutOptions {
            max_texel_bytes: max_binding_bytes,
            // Brute force tests every primitive in world space: no instances.
            instancing: if settings.brute_force_traversal {
                Instancing::Never
            } else {
                settings.instancing
            },
            bvh: settings.bvh,
        }
    }
}
