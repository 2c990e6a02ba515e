//! The `render` command: a scene file and the CLI's flags to images and a
//! JSON summary (main.rs parses the arguments and dispatches here).

use super::{
    AdapterChoice, BvhWidth, GpuContext, Instancing, IntegratorKind, RenderJob, RenderSettings,
};
use crate::denoise::{Atrous, AtrousSettings, DenoiserKind};
use crate::output::Tonemap;
use crate::scene::{self, DEFAULT_SCENE, Scene};
use anyhow::{Context, Result, bail};
use glam::Vec3;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// `caustic render`: one scene to a PNG (and EXR), with a JSON summary on stdout.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// Scene file; the embedded Cornell box when omitted.
    pub scene: Option<PathBuf>,
    /// A folder above the scene's that the files it names may reach (a
    /// CIS 565 scene's `../scenes/...`); they may never leave it [the
    /// scene's own folder].
    #[arg(long)]
    pub assets_root: Option<PathBuf>,
    /// One of the file's cameras (glTF), by index or name [the first]; or a
    /// camera as JSON, `{"position", "look_at", "up", "vfov", ...}` (a
    /// server job's `camera`).
    #[arg(long, value_parser = scene::CameraChoice::parse)]
    pub camera: Option<scene::CameraChoice>,
    /// One of the file's material variants (glTF KHR_materials_variants),
    /// by name [the primitives' default materials]; `--dry-run` lists them.
    #[arg(long)]
    pub variant: Option<String>,
    /// What lights the scene: scene (the file's own light), studio (the
    /// studio environment in place of the file's environment and lights) or
    /// both [default: the file's; for glTF the loader's measured choice,
    /// named in its warning].
    #[arg(long, value_enum)]
    pub lighting: Option<scene::Lighting>,
    /// Samples per pixel [scene file, else 64].
    #[arg(long)]
    pub spp: Option<u32>,
    /// Image width [scene file, else 512].
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height [scene file, else 512].
    #[arg(long)]
    pub height: Option<u32>,
    /// Largest number of scattering events on a path: 0 shows emitters only, 1 is direct lighting [scene file, else 32].
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Seed of the sample streams: the same seed gives the same image.
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// Constant environment radiance "R,G,B", replacing the scene's.
    #[arg(long, value_parser = parse_rgb)]
    pub env_color: Option<Vec3>,
    /// Equirectangular environment map (.hdr or .exr), replacing the scene's environment.
    #[arg(long)]
    pub env_map: Option<PathBuf>,
    /// Multiplier of the environment map.
    #[arg(long, default_value_t = 1.0)]
    pub env_intensity: f32,
    /// Turn of the environment map about +y, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub env_rotation: f32,
    /// megakernel, wavefront, or auto (picked per scene and adapter; see docs/benchmarks.md).
    #[arg(long, value_enum, default_value_t = IntegratorKind::Auto)]
    pub integrator: IntegratorKind,
    /// Meshes placed several times stored once under a two-level BVH: when-worthwhile (saving 4096+ triangles), always, never.
    #[arg(long, value_enum, default_value_t = Instancing::WhenWorthwhile)]
    pub instancing: Instancing,
    /// BVH layout: wide (8-wide compressed) or binary.
    #[arg(long, value_enum, default_value_t = BvhWidth::Wide)]
    pub bvh: BvhWidth,
    /// Scattering events before Russian roulette may end a path; at least max-depth disables it.
    #[arg(long, default_value_t = crate::render::DEFAULT_RR_START)]
    pub rr_start: u32,
    /// Adaptive sampling: tiles of 16x16 pixels stop once their estimated relMSE is at most this (`--spp` stays the upper bound).
    #[arg(long)]
    pub noise_threshold: Option<f32>,
    /// Samples every pixel takes before adaptive sampling may stop its tile.
    #[arg(long, requires = "noise_threshold", default_value_t = super::adaptive::DEFAULT_MIN_SPP)]
    pub min_spp: u32,
    /// What the noise threshold bounds: `tiles` (every tile's estimate) or
    /// `image` (the image's, with the fewest samples).
    #[arg(long, requires = "noise_threshold", default_value = "tiles")]
    pub adaptive_goal: super::adaptive::AdaptiveGoal,
    /// Adaptive sampling's tile side in pixels: 16 or 8 (more samples saved, more lucky tiles stopped early).
    #[arg(long, requires = "noise_threshold", default_value_t = super::adaptive::DEFAULT_TILE)]
    pub adaptive_tile: u32,
    /// Sample BSDFs only: no next-event estimation (a reference for MIS).
    #[arg(long)]
    pub no_nee: bool,
    /// PNG output (sRGB after exposure and tonemapping).
    #[arg(short, long, default_value = "out.png")]
    pub output: PathBuf,
    /// Linear HDR EXR output.
    #[arg(long)]
    pub exr: Option<PathBuf>,
    /// Add the albedo, normal and depth layers to the EXR (albedo.R/G/B, normal.X/Y/Z, depth.Z).
    #[arg(long, requires = "exr")]
    pub aovs: bool,
    /// Exposure in stops applied before tonemapping the PNG.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub exposure: f32,
    /// The view transform of the PNG (docs: README, "View transforms").
    #[arg(long, value_enum, default_value_t = Tonemap::default())]
    pub tonemap: Tonemap,
    /// Denoise the result: none, atrous, oidn or oidn:fast|balanced|high (the
    /// raw image goes beside it as NAME.raw.png / NAME.raw.exr).
    #[arg(long, default_value = "none", value_parser = |s: &str| DenoiserKind::parse(s).map_err(|e| e.to_string()))]
    pub denoise: DenoiserKind,
    /// Stop after this many seconds of rendering and write the image so
    /// far (as the server's `time_limit_s`).
    #[arg(long, value_parser = parse_seconds)]
    pub time_limit: Option<f64>,
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(t) if t > 0.0 && t.is_finite() => Ok(t),
        _ => Err(format!("expected a positive number of seconds, got {s:?}")),
    }
}

/// How often progress is printed when stderr is not a terminal.
const PROGRESS_LINE_INTERVAL: std::time::Duration = std::time::Duration::from_secs(5);

/// Renders until the target, the time limit or Ctrl-C, reporting progress
/// as a bar on a terminal and as a line every few seconds elsewhere (a
/// log, CI). Returns why it stopped early, if it did.
fn render_until_stopped(
    ctx: &GpuContext,
    job: &mut RenderJob,
    settings: &RenderSettings,
    time_limit: Option<f64>,
) -> Result<Option<&'static str>> {
    let interrupted = interrupt::install();
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(settings.spp as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} spp  {elapsed} (eta {eta})  {msg}",
            )
            .expect("valid template"),
        );
        bar
    });
    let say = |line: String| match &bar {
        Some(bar) => bar.println(line),
        None => eprintln!("{line}"),
    };
    let pixels = settings.width as f64 * settings.height as f64;
    let (mut estimated, mut last_line) = (false, std::time::Instant::now());
    let mut stopped = None;
    while !job.finished() {
        let p = job.step(ctx)?;
        let secs = p.elapsed.as_secs_f64().max(1e-9);
        if !estimated && p.spp_done > 0 {
            estimated = true;
            let total = secs * p.spp_target as f64 / p.spp_done as f64;
            say(format!(
                "{} spp in {secs:.1} s: about {} for {} spp",
                p.spp_done,
                duration_words(total),
                p.spp_target
            ));
        }
        match &bar {
            Some(bar) => {
                bar.set_position(p.spp_done as u64);
                bar.set_message(format!("{:.1} Mrays/s", p.rays as f64 / secs / 1e6));
            }
            None if last_line.elapsed() >= PROGRESS_LINE_INTERVAL => {
                last_line = std::time::Instant::now();
                let rate = pixels * p.spp_done as f64 / secs;
                let left = (p.spp_target - p.spp_done) as f64 * pixels / rate.max(1e-9);
                eprintln!(
                    "{}/{} spp, {:.2} M samples/s, {} left",
                    p.spp_done,
                    p.spp_target,
                    rate / 1e6,
                    duration_words(left)
                );
            }
            None => {}
        }
        let why = if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            Some("interrupted (Ctrl-C again ends at once)")
        } else if time_limit.is_some_and(|t| secs >= t) {
            Some("time limit reached")
        } else {
            None
        };
        if let Some(why) = why
            && stopped.is_none()
        {
            stopped = Some(why);
            job.stop_early();
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(stopped)
}

/// "42 s", "3.5 min", "2.1 h".
fn duration_words(seconds: f64) -> String {
    if seconds < 90.0 {
        format!("{seconds:.0} s")
    } else if seconds < 5400.0 {
        format!("{:.1} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

/// Ctrl-C during a render: the first asks the render to stop and write what
/// it has, the second ends the process as Ctrl-C usually does.
mod interrupt {
    use std::sync::atomic::{AtomicBool, Ordering};

    static ASKED: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_sigint(_: libc::c_int) {
        if ASKED.swap(true, Ordering::SeqCst) {
            // SAFETY: _exit is async-signal-safe.
            unsafe { libc::_exit(130) };
        }
    }

    pub fn install() -> &'static AtomicBool {
        // SAFETY: the handler only touches an atomic and calls _exit, both
        // async-signal-safe.
        unsafe {
            libc::signal(
                libc::SIGINT,
                on_sigint as extern "C" fn(libc::c_int) as libc::sighandler_t,
            );
        }
        &ASKED
    }
}

/// `dir/name.raw.ext` for `dir/name.ext`.
fn raw_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}.raw.{ext}"))
}

fn parse_rgb(s: &str) -> Result<Vec3, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected R,G,B (three numbers), got {s:?}"));
    }
    let mut v = [0.0f32; 3];
    for (dst, p) in v.iter_mut().zip(&parts) {
        *dst = p
            .trim()
            .parse()
            .map_err(|_| format!("{p:?} is not a number"))?;
        if !dst.is_finite() || *dst < 0.0 {
            return Err(format!("{p:?} must be finite and non-negative"));
        }
    }
    Ok(Vec3::from_array(v))
}

fn load(path: Option<&Path>, assets_root: Option<&Path>) -> Result<Scene> {
    let scene = match (path, assets_root) {
        (Some(p), Some(root)) => scene::load_scene_rooted(p, root)?.0,
        (Some(p), None) => scene::load_scene(p)?.0,
        (None, Some(_)) => bail!("--assets-root applies to a scene file"),
        (None, None) => {
            scene::load_scene_from_str(DEFAULT_SCENE, Path::new("."))
                .context("the embedded default scene")?
                .0
        }
    };
    Ok(scene)
}

/// The scene and settings a `render` command asks for, checked: what a
/// dry run reports and a render renders.
pub struct Plan {
    pub scene: Scene,
    pub settings: RenderSettings,
    pub warnings: Vec<scene::Warning>,
    pub load_ms: f64,
}

/// Loads the scene and applies the command's flags to it, checking both
/// as a render would, without a GPU.
pub fn plan(args: &RenderArgs) -> Result<Plan> {
    let load_started = std::time::Instant::now();
    let mut scene = load(args.scene.as_deref(), args.assets_root.as_deref())?;
    let load_ms = load_started.elapsed().as_secs_f64() * 1e3;
    if let Some(camera) = &args.camera {
        scene.select_camera(camera).context("--camera")?;
    }
    if let Some(variant) = &args.variant {
        scene.select_variant(variant).context("--variant")?;
    }
    if let Some(lighting) = args.lighting {
        scene.set_lighting(lighting);
    }
    if let Some(path) = &args.env_map {
        let bytes =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut map = scene::EnvironmentMap::decode(&bytes, &path.display().to_string())?;
        if !(args.env_intensity >= 0.0 && args.env_intensity.is_finite()) {
            bail!("--env-intensity must be finite and non-negative");
        }
        map.intensity = args.env_intensity;
        map.rotation_degrees = args.env_rotation;
        scene.environment = scene::Environment::Map(map);
    }
    let mut settings = RenderSettings::for_scene(&scene);
    settings.width = args.width.unwrap_or(settings.width);
    settings.height = args.height.unwrap_or(settings.height);
    settings.spp = args.spp.unwrap_or(settings.spp);
    settings.max_depth = args.max_depth.unwrap_or(settings.max_depth);
    settings.seed = args.seed;
    settings.integrator = args.integrator;
    settings.instancing = args.instancing;
    settings.bvh = args.bvh;
    settings.next_event_estimation = !args.no_nee;
    settings.rr_start = args.rr_start;
    settings.environment = args.env_color;
    settings.adaptive = match args.noise_threshold {
        Some(noise_threshold) => {
            let adaptive = super::AdaptiveSettings {
                noise_threshold,
                min_spp: args.min_spp,
                goal: args.adaptive_goal,
                tile: args.adaptive_tile,
            };
            adaptive.validate().map_err(|e| {
                anyhow::anyhow!("--noise-threshold / --min-spp / --adaptive-tile: {e}")
            })?;
            Some(adaptive)
        }
        None => None,
    };
    for (name, v) in [
        ("--width", settings.width),
        ("--height", settings.height),
        ("--spp", settings.spp),
    ] {
        if v == 0 {
            bail!("{name} must be at least 1");
        }
    }
    if let Some(c) = settings.environment {
        scene.environment = scene::Environment::Constant(c);
    }
    if args.env_map.is_some() || args.env_color.is_some() {
        // The file's missing light is no longer what lights it.
        scene.forget_warnings(scene::WarningKind::DefaultLighting);
    }
    let aspect = settings.width as f64 / settings.height as f64;
    scene.frame_for_aspect(aspect);
    // The flags changed the scene (camera, environment): its ranges again.
    scene::validate::check(&scene).context("the scene with the command's options")?;
    let mut warnings = scene.warnings.clone();
    warnings.extend(scene::validate::emptiness_warnings(
        &scene,
        (settings.width, settings.height),
        settings.environment,
    ));
    Ok(Plan {
        scene,
        settings,
        warnings,
        load_ms,
    })
}

/// Renders `args.scene` on `adapter`, writes the images and prints the
/// summary (what the CLI's tests and scripts read).
pub fn render(adapter: &AdapterChoice, args: RenderArgs) -> Result<()> {
    let Plan {
        scene,
        settings,
        warnings,
        load_ms,
    } = plan(&args)?;
    for w in &warnings {
        eprintln!("warning: {}", w.message);
    }

    let ctx = GpuContext::new(adapter)?;
    let mut job = RenderJob::new(&ctx, &scene, settings.clone())?;
    eprintln!(
        "rendering {}x{} at {} spp (max depth {}) on {}{}",
        settings.width,
        settings.height,
        settings.spp,
        settings.max_depth,
        ctx.adapter_name(),
        args.time_limit
            .map(|t| format!(", for at most {t} s"))
            .unwrap_or_default()
    );
    let stopped = render_until_stopped(&ctx, &mut job, &settings, args.time_limit)?;
    let stats = job.stats();
    if let Some(why) = stopped {
        eprintln!(
            "{why}: writing the image at {} of {} spp",
            stats.spp, settings.spp
        );
    }
    if stats.non_finite > 0 {
        tracing::error!(
            count = stats.non_finite,
            "non-finite samples were dropped: this is a bug"
        );
    }
    let snapshot = job.snapshot(&ctx)?;
    let raw = snapshot.mean();
    if args.denoise != DenoiserKind::None {
        raw.write_png(&raw_path(&args.output), args.exposure, args.tonemap)?;
        if let Some(exr) = &args.exr {
            raw.write_exr(&raw_path(exr))?;
        }
    }
    // The filter's own time, without loading the library or compiling the kernel.
    let mut denoise_ms = None;
    let mut timed =
        |f: &mut dyn FnMut() -> Result<crate::output::Image>| -> Result<crate::output::Image> {
            let t = std::time::Instant::now();
            let out = f()?;
            denoise_ms = Some(t.elapsed().as_secs_f64() * 1e3);
            Ok(out)
        };
    let image = match args.denoise {
        DenoiserKind::None => raw,
        DenoiserKind::Atrous => {
            let atrous = Atrous::new(&ctx)?;
            timed(&mut || atrous.run(&ctx, &snapshot, &AtrousSettings::default()))?
        }
        DenoiserKind::Oidn(quality) => {
            let mut oidn = crate::denoise::oidn::Oidn::load()?;
            tracing::info!(library = %oidn.path().display(), device = oidn.device_kind(), "OIDN loaded");
            timed(&mut || oidn.denoise(&snapshot, quality))?
        }
    };
    image.write_png(&args.output, args.exposure, args.tonemap)?;
    match (&args.exr, args.aovs) {
        (Some(exr), true) => image.write_exr_with_aovs(
            exr,
            &snapshot.albedo(),
            &snapshot.normal(),
            &snapshot.depth(),
        )?,
        (Some(exr), false) => image.write_exr(exr)?,
        (None, _) => {}
    }
    let seconds = stats.elapsed.as_secs_f64();
    let pixels = settings.width as f64 * settings.height as f64;
    let summary = serde_json::json!({
        "spp": stats.spp,
        "width": settings.width,
        "height": settings.height,
        "seconds": seconds,
        "samples_per_second": pixels * stats.spp as f64 / seconds,
        "integrator": stats.integrator,
        "auto_trial_seconds_per_row_sample": stats.trial,
        "rays": stats.rays,
        "shadow_rays": stats.shadow_rays,
        "mrays_per_second": stats.rays as f64 / seconds / 1e6,
        "adapter": ctx.adapter_name(),
        "non_finite": stats.non_finite,
        "passes": stats.passes,
        "load_ms": load_ms,
        "triangles": scene.triangle_count(),
        "stored_triangles": scene.stored_triangle_count(),
        "scene_mib": stats.scene_bytes as f64 / (1 << 20) as f64,
        "bvh_build_ms": stats.bvh_build_time.as_secs_f64() * 1e3,
        "pipeline_ms": stats.pipeline_time.as_secs_f64() * 1e3,
        "denoise_ms": denoise_ms,
        "stopped": stopped,
        "adaptive": stats.adaptive,
        "warnings": warnings,
    });
    println!("{summary}");
    Ok(())
}
