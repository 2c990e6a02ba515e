//! What one job may ask for: its settings checked field by field (a 422
//! naming `settings.FIELD`) and against the server's configurable limits,
//! then applied to the render's settings.

use super::error::ApiError;
use super::jobs::JobSettings;
use crate::render::adaptive::{DEFAULT_MIN_SPP, DEFAULT_TILE};
use crate::render::{AdaptiveSettings, RenderSettings};

/// The longest `time_limit_s` accepted: 30 days.
pub(super) const MAX_TIME_LIMIT_S: f64 = 30.0 * 86_400.0;
/// The most scattering events a job may ask for.
pub(super) const MAX_DEPTH: u32 = 1024;

fn invalid_setting(field: &str, message: String) -> ApiError {
    ApiError::invalid(format!("settings.{field}: {message}"))
        .with_field(format!("settings.{field}"))
}

pub(super) fn apply_settings(settings: &mut RenderSettings, s: &JobSettings) {
    settings.width = s.width.unwrap_or(settings.width);
    settings.height = s.height.unwrap_or(settings.height);
    settings.spp = s.spp.unwrap_or(settings.spp);
    settings.max_depth = s.max_depth.unwrap_or(settings.max_depth);
    settings.seed = s.seed.unwrap_or(settings.seed);
    settings.integrator = s.integrator.unwrap_or(crate::render::IntegratorKind::Auto);
    settings.adaptive = adaptive_settings(s);
}

/// Configurable ceilings on what one job may ask for.
#[derive(Clone, Debug)]
pub struct Limits {
    pub max_width: u32,
    pub max_height: u32,
    pub max_spp: u32,
    pub max_triangles: usize,
    /// Decoded texels (glTF images at 4 bytes, environment maps at 12) one
    /// scene may hold; counted from the images' headers before decoding.
    pub max_texture_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_width: 8192,
            max_height: 8192,
            max_spp: 1 << 20,
            max_triangles: 20_000_000,
            max_texture_bytes: 256 << 20,
        }
    }
}

pub(super) fn check_settings(s: &JobSettings) -> Result<(), ApiError> {
    let bad = |field: &str, message: String| Err(invalid_setting(field, message));
    if let Some(t) = s.time_limit_s
        && !(t > 0.0 && t <= MAX_TIME_LIMIT_S)
    {
        return bad(
            "time_limit_s",
            format!(
                "must be a positive number of seconds up to {MAX_TIME_LIMIT_S} (30 days), got {t}"
            ),
        );
    }
    if let Some(c) = &s.checkpoints
        && (c.first() == Some(&0) || c.windows(2).any(|w| w[0] >= w[1]))
    {
        return bad(
            "checkpoints",
            format!("must be distinct positive sample counts, got {c:?}"),
        );
    }
    if let Some(t) = s.tile_size
        && !(16..=1024).contains(&t)
    {
        return bad("tile_size", format!("must be 16..=1024, got {t}"));
    }
    if let Some(ms) = s.stream_interval_ms
        && !(10..=60_000).contains(&ms)
    {
        return bad(
            "stream_interval_ms",
            format!("must be 10..=60000, got {ms}"),
        );
    }
    if s.noise_threshold.is_none() {
        let adaptive_only = [
            ("adaptive_goal", s.adaptive_goal.is_some()),
            ("adaptive_tile", s.adaptive_tile.is_some()),
        ];
        if let Some((field, _)) = adaptive_only.into_iter().find(|(_, set)| *set) {
            return bad(
                field,
                "applies to adaptive sampling only: set noise_threshold too".into(),
            );
        }
    }
    match (s.noise_threshold, s.min_spp) {
        (None, Some(_)) => {
            return bad(
                "min_spp",
                "applies to adaptive sampling only: set noise_threshold too".into(),
            );
        }
        (Some(_), _) => {
            if let Err(e) = adaptive_settings(s).expect("set").validate() {
                let field = ["min_spp", "adaptive_tile"]
                    .into_iter()
                    .find(|f| e.starts_with(f))
                    .unwrap_or("noise_threshold");
                return bad(field, e);
            }
        }
        (None, None) => {}
    }
    Ok(())
}

/// The job's adaptive sampling, when it asks for it.
fn adaptive_settings(s: &JobSettings) -> Option<AdaptiveSettings> {
    s.noise_threshold.map(|noise_threshold| AdaptiveSettings {
        noise_threshold,
        min_spp: s.min_spp.unwrap_or(DEFAULT_MIN_SPP),
        goal: s.adaptive_goal.unwrap_or_default(),
        tile: s.adaptive_tile.unwrap_or(DEFAULT_TILE),
    })
}

pub(super) fn check_render(limits: &Limits, s: &RenderSettings) -> Result<(), ApiError> {
    let bad = |field: &str, message: String| Err(invalid_setting(field, message));
    if !(1..=limits.max_width).contains(&s.width) {
        return bad(
            "width",
            format!("must be 1..={}, got {}", limits.max_width, s.width),
        );
    }
    if !(1..=limits.max_height).contains(&s.height) {
        return bad(
            "height",
            format!("must be 1..={}, got {}", limits.max_height, s.height),
        );
    }
    if !(1..=limits.max_spp).contains(&s.spp) {
        return bad(
            "spp",
            format!("must be 1..={}, got {}", limits.max_spp, s.spp),
        );
    }
    if s.max_depth > MAX_DEPTH {
        return bad(
            "max_depth",
            format!("must be at most {MAX_DEPTH}, got {}", s.max_depth),
        );
    }
    Ok(())
}
