//! The `caustic` command line.

use anyhow::{Context, Result, bail};
use caustic::denoise::{Atrous, AtrousSettings, DenoiserKind};
use caustic::gpu::layout::{BvhWidth, Instancing};
use caustic::gpu::{AdapterChoice, GpuContext};
use caustic::integrator::IntegratorKind;
use caustic::metrics::{REL_MSE_EPSILON, rel_mse};
use caustic::output::{Image, Tonemap};
use caustic::render::{RenderJob, RenderSettings};
use caustic::scene::{self, Scene};
use clap::{Args, Parser, Subcommand};
use glam::Vec3;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

use caustic::scene::DEFAULT_SCENE;

#[derive(Parser)]
#[command(
    name = "caustic",
    version,
    about = "A GPU path tracer and render server on wgpu"
)]
struct Cli {
    /// GPU adapter: auto, gpu, gpu:N (the N-th GPU), cpu (lavapipe), gl, or part of an adapter's name.
    #[arg(long, env = "CAUSTIC_ADAPTER", default_value = "auto", global = true)]
    adapter: AdapterChoice,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the REST/WebSocket API and the web viewer (the default command).
    Serve(ServeArgs),
    /// Render a scene (native JSON, CIS 565 JSON, glTF or GLB) to PNG and/or EXR.
    Render(RenderArgs),
    /// Exit 0 when a server answers GET /healthz (the container's HEALTHCHECK).
    Healthcheck {
        #[arg(long, env = "CAUSTIC_ADDR", default_value = "127.0.0.1:8080")]
        addr: std::net::SocketAddr,
    },
    /// Compare an EXR with a reference EXR: relMSE and per-channel mean ratios, as JSON.
    Compare { image: PathBuf, reference: PathBuf },
    /// Benchmark run time against error for both integrators, with ablations:
    /// writes results.json, summary.md and SVG plots.
    Bench(BenchArgs),
    /// Render work units of the cluster's jobs on one GPU (`--adapter gpu:N`
    /// names the N-th of a host's GPUs; run one worker per GPU).
    Worker(WorkerArgs),
}

#[derive(Args)]
struct WorkerArgs {
    /// The NATS server (JetStream enabled) the front end uses.
    #[arg(long, env = "CAUSTIC_CLUSTER")]
    cluster: String,
    /// Names this worker in reports and metrics [default: host name and process id].
    #[arg(long, env = "CAUSTIC_WORKER_NAME")]
    name: Option<String>,
    /// Seconds of work to take at once, at this worker's measured speed.
    #[arg(long, default_value_t = 1.0)]
    unit_seconds: f64,
    /// Seconds a unit may go unacknowledged before it is delivered again
    /// (must match the front end's).
    #[arg(long, env = "CAUSTIC_ACK_WAIT_S", default_value_t = 30)]
    ack_wait_s: u64,
}

#[derive(Args)]
struct BenchArgs {
    /// Output folder (references rendered here are cached in its refs/).
    #[arg(short, long, default_value = "bench-results")]
    out: PathBuf,
    /// The shared test data folder (scenes/, refs/, gltf/, meshes/).
    #[arg(long, default_value = "../shared")]
    assets: PathBuf,
    #[arg(long, value_enum, default_value_t = caustic::bench::Suite::Quick)]
    suite: caustic::bench::Suite,
    /// Image side: 512 (the references' size) or 512 divided by a power of two.
    #[arg(long, default_value_t = 128)]
    size: u32,
    /// Largest spp of the convergence curves (1, 2, 4, ...).
    #[arg(long, default_value_t = 64)]
    max_spp: u32,
    /// Samples of the references the tool renders itself.
    #[arg(long, default_value_t = 1024)]
    reference_spp: u32,
    /// Skip the ablations (Russian roulette, compaction, sorting, BVH).
    #[arg(long)]
    no_ablations: bool,
    /// Only scenes whose names contain one of these.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Also compare raw, a-trous and OIDN images (cornell_gltf, showcase)
    /// and time the denoisers at 512x512 and 1920x1080.
    #[arg(long)]
    denoisers: bool,
    /// Also measure ray throughput by kind (primary, diffuse, occlusion) at
    /// 1920x1080 under each BVH layout.
    #[arg(long)]
    rays: bool,
    /// Also time whole renders of --max-spp with megakernel, wavefront and
    /// auto (two runs each) and report auto against the faster.
    #[arg(long)]
    auto: bool,
}

fn bench(adapter: &AdapterChoice, args: BenchArgs) -> Result<()> {
    let options = caustic::bench::BenchOptions {
        out: args.out,
        assets: args.assets,
        suite: args.suite,
        size: args.size,
        max_spp: args.max_spp,
        reference_spp: args.reference_spp,
        ablations: !args.no_ablations,
        denoisers: args.denoisers,
        rays: args.rays,
        auto: args.auto,
        only: args.only,
    };
    caustic::bench::validate_assets(&options)?;
    let ctx = GpuContext::new(adapter)?;
    let report = caustic::bench::run(&ctx, &options)?;
    println!("{}", serde_json::to_string(&report)?);
    eprintln!(
        "wrote {}/results.json, summary.md and plots",
        options.out.display()
    );
    Ok(())
}

#[derive(Args)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "CAUSTIC_ADDR", default_value = "127.0.0.1:8080")]
    addr: Option<std::net::SocketAddr>,
    /// Where finished jobs are kept [default: the user's data dir, else ./caustic-data].
    #[arg(long, env = "CAUSTIC_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Largest accepted upload.
    #[arg(long, env = "CAUSTIC_MAX_UPLOAD_MB", default_value_t = 512)]
    max_upload_mb: usize,
    /// Require this bearer token on /api/ routes.
    #[arg(long, env = "CAUSTIC_TOKEN")]
    token: Option<String>,
    /// Largest accepted image width and height.
    #[arg(long, env = "CAUSTIC_MAX_RESOLUTION", default_value_t = 8192)]
    max_resolution: u32,
    /// Largest accepted samples per pixel.
    #[arg(long, env = "CAUSTIC_MAX_SPP", default_value_t = 1 << 20)]
    max_spp: u32,
    /// Largest accepted triangle count.
    #[arg(long, env = "CAUSTIC_MAX_TRIANGLES", default_value_t = 20_000_000)]
    max_triangles: usize,
    /// Jobs that render at once, sharing the GPU pass by pass.
    #[arg(long, env = "CAUSTIC_MAX_RUNNING", default_value_t = 4)]
    max_running: usize,
    /// Do not start rendering the embedded default scene.
    #[arg(long)]
    no_default_scene: bool,
    /// Denoise checkpoints with the built-in a-trous filter even where Intel OIDN loads.
    #[arg(long, env = "CAUSTIC_NO_OIDN")]
    no_oidn: bool,
    /// Render every job on the workers of this NATS server (JetStream
    /// enabled): `nats://HOST:PORT`. Without it jobs render here.
    #[arg(long, env = "CAUSTIC_CLUSTER")]
    cluster: Option<String>,
    /// Seconds a cluster unit or report may go unacknowledged before it is
    /// delivered again.
    #[arg(long, env = "CAUSTIC_ACK_WAIT_S", default_value_t = 30)]
    ack_wait_s: u64,
    /// Samples per cluster work unit [default: sized by the job: at most
    /// 4096 units, each at least 64k pixel-samples].
    #[arg(long)]
    unit_spp: Option<u32>,
    /// Decoded texture memory one scene may use (images at 4 bytes a texel,
    /// environment maps at 12); larger scenes are refused with 413.
    #[arg(long, env = "CAUSTIC_MAX_TEXTURE_MB", default_value_t = 256)]
    max_texture_mb: u64,
    /// Memory the waiting jobs' prepared scenes may hold, in MiB.
    #[arg(long, env = "CAUSTIC_MAX_QUEUED_MB", default_value_t = 4096)]
    max_queued_mb: u64,
    /// Uploads read and parsed at once.
    #[arg(long, env = "CAUSTIC_MAX_PARSING", default_value_t = 2)]
    max_parsing: usize,
    /// Open HTTP connections (capped below the process's descriptor limit).
    #[arg(long, env = "CAUSTIC_MAX_CONNECTIONS", default_value_t = 1024)]
    max_connections: usize,
    /// Open WebSocket viewers.
    #[arg(long, env = "CAUSTIC_MAX_VIEWERS", default_value_t = 256)]
    max_viewers: usize,
    /// Seconds a client has to send a request's headers (and that an idle
    /// keep-alive connection stays open).
    #[arg(long, env = "CAUSTIC_HEADER_TIMEOUT_S", default_value_t = 15)]
    header_timeout_s: u64,
    /// Seconds a client has to send a request's body.
    #[arg(long, env = "CAUSTIC_BODY_TIMEOUT_S", default_value_t = 120)]
    body_timeout_s: u64,
    /// Finished jobs kept (the oldest beyond are deleted with their files).
    #[arg(long, env = "CAUSTIC_KEEP_JOBS", default_value_t = 1000)]
    keep_jobs: usize,
    /// Disk space finished jobs may take, in GiB.
    #[arg(long, env = "CAUSTIC_KEEP_GB", default_value_t = 20)]
    keep_gb: u64,
    /// Days a finished job is kept [forever].
    #[arg(long, env = "CAUSTIC_KEEP_DAYS")]
    keep_days: Option<f64>,
}

#[derive(Args)]
struct RenderArgs {
    /// Scene file; the embedded Cornell box when omitted.
    scene: Option<PathBuf>,
    /// One of the file's cameras (glTF), by index or name [the first].
    #[arg(long)]
    camera: Option<String>,
    /// Samples per pixel [scene file, else 64].
    #[arg(long)]
    spp: Option<u32>,
    /// Image width [scene file, else 512].
    #[arg(long)]
    width: Option<u32>,
    /// Image height [scene file, else 512].
    #[arg(long)]
    height: Option<u32>,
    /// Largest number of scattering events on a path: 0 shows emitters only, 1 is direct lighting [scene file, else 32].
    #[arg(long)]
    max_depth: Option<u32>,
    /// Seed of the sample streams: the same seed gives the same image.
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// Constant environment radiance "R,G,B", replacing the scene's.
    #[arg(long, value_parser = parse_rgb)]
    env_color: Option<Vec3>,
    /// Equirectangular environment map (.hdr or .exr), replacing the scene's environment.
    #[arg(long)]
    env_map: Option<PathBuf>,
    /// Multiplier of the environment map.
    #[arg(long, default_value_t = 1.0)]
    env_intensity: f32,
    /// Turn of the environment map about +y, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    env_rotation: f32,
    /// megakernel, wavefront, or auto (picked per scene and adapter; see docs/benchmarks.md).
    #[arg(long, value_enum, default_value_t = IntegratorKind::Auto)]
    integrator: IntegratorKind,
    /// Meshes placed several times stored once under a two-level BVH: when-worthwhile (saving 4096+ triangles), always, never.
    #[arg(long, value_enum, default_value_t = Instancing::WhenWorthwhile)]
    instancing: Instancing,
    /// BVH layout: wide (8-wide compressed) or binary.
    #[arg(long, value_enum, default_value_t = BvhWidth::Wide)]
    bvh: BvhWidth,
    /// Scattering events before Russian roulette may end a path; at least max-depth disables it.
    #[arg(long, default_value_t = caustic::render::DEFAULT_RR_START)]
    rr_start: u32,
    /// Sample BSDFs only: no next-event estimation (a reference for MIS).
    #[arg(long)]
    no_nee: bool,
    /// PNG output (sRGB after exposure and tonemapping).
    #[arg(short, long, default_value = "out.png")]
    output: PathBuf,
    /// Linear HDR EXR output.
    #[arg(long)]
    exr: Option<PathBuf>,
    /// Add the albedo, normal and depth layers to the EXR (albedo.R/G/B, normal.X/Y/Z, depth.Z).
    #[arg(long, requires = "exr")]
    aovs: bool,
    /// Exposure in stops applied before tonemapping the PNG.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    exposure: f32,
    #[arg(long, value_enum, default_value_t = Tonemap::Aces)]
    tonemap: Tonemap,
    /// Denoise the result: none, atrous, oidn or oidn:fast|balanced|high (the
    /// raw image goes beside it as NAME.raw.png / NAME.raw.exr).
    #[arg(long, default_value = "none", value_parser = |s: &str| DenoiserKind::parse(s).map_err(|e| e.to_string()))]
    denoise: DenoiserKind,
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

fn load(path: Option<&Path>) -> Result<Scene> {
    let scene = match path {
        Some(p) => scene::load_scene(p)?.0,
        None => {
            scene::load_scene_from_str(DEFAULT_SCENE, Path::new("."))
                .context("the embedded default scene")?
                .0
        }
    };
    for w in &scene.warnings {
        tracing::warn!("{w}");
    }
    Ok(scene)
}

fn render(adapter: &AdapterChoice, args: RenderArgs) -> Result<()> {
    let load_started = std::time::Instant::now();
    let mut scene = load(args.scene.as_deref())?;
    let load_ms = load_started.elapsed().as_secs_f64() * 1e3;
    if let Some(camera) = &args.camera {
        scene.select_camera(camera).context("--camera")?;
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
    // The flags changed the scene (camera, environment): its ranges again.
    scene::validate::check(&scene).context("the scene with the command's options")?;
    let aspect = settings.width as f64 / settings.height as f64;
    for w in scene::validate::emptiness_warnings(&scene, aspect, settings.environment) {
        eprintln!("warning: {w}");
    }

    let ctx = GpuContext::new(adapter)?;
    let mut job = RenderJob::new(&ctx, &scene, settings.clone())?;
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
    let stats = job.run(&ctx, |p| {
        if let Some(bar) = &bar {
            bar.set_position(p.spp_done as u64);
            let secs = p.elapsed.as_secs_f64().max(1e-9);
            bar.set_message(format!("{:.1} Mrays/s", p.rays as f64 / secs / 1e6));
        }
    })?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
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
        |f: &mut dyn FnMut() -> Result<caustic::output::Image>| -> Result<caustic::output::Image> {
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
            let mut oidn = caustic::denoise::oidn::Oidn::load()?;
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
    });
    println!("{summary}");
    Ok(())
}

fn compare(image: &Path, reference: &Path) -> Result<()> {
    let a = Image::read_exr(image)?;
    let r = Image::read_exr(reference)?;
    if (a.width, a.height) != (r.width, r.height) {
        bail!(
            "{} is {}x{} but {} is {}x{}",
            image.display(),
            a.width,
            a.height,
            reference.display(),
            r.width,
            r.height
        );
    }
    let (ma, mr) = (a.mean_rgb(), r.mean_rgb());
    let summary = serde_json::json!({
        "rel_mse": rel_mse(&a, &r, REL_MSE_EPSILON),
        "mean_rgb": ma,
        "reference_mean_rgb": mr,
        "mean_ratio": [ma[0] / mr[0], ma[1] / mr[1], ma[2] / mr[2]],
    });
    println!("{summary}");
    Ok(())
}

fn healthcheck(addr: std::net::SocketAddr) -> Result<()> {
    use std::io::{Read, Write};
    // A wildcard listen address is reached through loopback.
    let target = match addr.ip().is_unspecified() {
        true => std::net::SocketAddr::new(std::net::Ipv4Addr::LOCALHOST.into(), addr.port()),
        false => addr,
    };
    let timeout = std::time::Duration::from_secs(3);
    let mut stream = std::net::TcpStream::connect_timeout(&target, timeout)
        .with_context(|| format!("connecting to {target}"))?;
    stream.set_read_timeout(Some(timeout))?;
    write!(stream, "GET /healthz HTTP/1.0\r\nHost: {target}\r\n\r\n")?;
    let mut reply = String::new();
    stream.read_to_string(&mut reply)?;
    if !reply.starts_with("HTTP/1.0 200") && !reply.starts_with("HTTP/1.1 200") {
        bail!(
            "{target}/healthz answered: {}",
            reply.lines().next().unwrap_or("")
        );
    }
    Ok(())
}

/// `$XDG_DATA_HOME/caustic` or `~/.local/share/caustic`, else `./caustic-data`.
fn default_data_dir() -> PathBuf {
    let base = std::env::var_os("XDG_DATA_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/share")));
    match base {
        Some(b) => b.join("caustic"),
        None => PathBuf::from("caustic-data"),
    }
}

fn serve(adapter: &AdapterChoice, args: ServeArgs) -> Result<()> {
    let addr = args
        .addr
        .unwrap_or_else(|| "127.0.0.1:8080".parse().expect("valid address"));
    let config = caustic::server::ServeConfig {
        data_dir: args.data_dir.unwrap_or_else(default_data_dir),
        max_upload_bytes: args.max_upload_mb << 20,
        token: args.token.filter(|t| !t.is_empty()),
        adapter: adapter.clone(),
        limits: caustic::server::Limits {
            max_width: args.max_resolution,
            max_height: args.max_resolution,
            max_spp: args.max_spp,
            max_triangles: args.max_triangles,
            max_texture_bytes: args.max_texture_mb << 20,
        },
        max_running: args.max_running.max(1),
        initial_scene: (!args.no_default_scene).then(|| DEFAULT_SCENE.to_string()),
        oidn: !args.no_oidn,
        max_parsing: args.max_parsing.max(1),
        max_queued_bytes: args.max_queued_mb << 20,
        max_connections: caustic::server::connection_limit(args.max_connections),
        max_viewers: args.max_viewers,
        header_timeout: Duration::from_secs(args.header_timeout_s.max(1)),
        body_timeout: Duration::from_secs(args.body_timeout_s.max(1)),
        retention: caustic::server::Retention {
            max_jobs: args.keep_jobs,
            max_bytes: args.keep_gb << 30,
            max_age: match args.keep_days {
                Some(d) if !(d > 0.0 && d < 1e6) => bail!("--keep-days must be in (0, 1e6)"),
                Some(d) => Some(Duration::from_secs_f64(d * 86_400.0)),
                None => None,
            },
            ..Default::default()
        },
        cluster: args.cluster.map(|url| {
            let mut c = caustic::cluster::ClusterConfig::new(&url);
            c.ack_wait = Duration::from_secs(args.ack_wait_s.max(1));
            c.unit_spp = args.unit_spp.filter(|&n| n > 0);
            c
        }),
        ..Default::default()
    };
    tracing::info!(data_dir = %config.data_dir.display(), "starting the server");
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(caustic::server::serve(config, addr))
}

fn worker(adapter: &AdapterChoice, args: WorkerArgs) -> Result<()> {
    if !(args.unit_seconds > 0.0 && args.unit_seconds <= 600.0) {
        bail!("--unit-seconds must be in (0, 600]");
    }
    let name = match args.name {
        Some(n) => n,
        None => {
            let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
            format!("{}-{}", host.trim(), std::process::id())
        }
    };
    let mut cluster = caustic::cluster::ClusterConfig::new(&args.cluster);
    cluster.ack_wait = Duration::from_secs(args.ack_wait_s.max(1));
    let options = caustic::cluster::worker::WorkerOptions {
        cluster,
        adapter: adapter.clone(),
        name,
        unit_seconds: args.unit_seconds,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(caustic::cluster::worker::run(options))
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "caustic=info,wgpu=error,naga=warn".into()),
        )
        .with_writer(std::io::stderr)
        // Colour codes only for a terminal, not in log files and collectors.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        None => {
            // No subcommand means `serve` with its defaults (and any global flags).
            let with_serve = std::env::args().chain(["serve".to_string()]);
            match Cli::parse_from(with_serve).command {
                Some(Command::Serve(args)) => serve(&cli.adapter, args),
                _ => unreachable!("`serve` was appended"),
            }
        }
        Some(Command::Serve(args)) => serve(&cli.adapter, args),
        Some(Command::Render(args)) => render(&cli.adapter, args),
        Some(Command::Compare { image, reference }) => compare(&image, &reference),
        Some(Command::Bench(args)) => bench(&cli.adapter, args),
        Some(Command::Healthcheck { addr }) => healthcheck(addr),
        Some(Command::Worker(args)) => worker(&cli.adapter, args),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
