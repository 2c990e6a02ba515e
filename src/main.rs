//! The `caustic` command line.

use anyhow::{Context, Result, bail};
use caustic::metrics::{REL_MSE_EPSILON, rel_mse};
use caustic::output::Image;
use caustic::render::command::{RenderArgs, render};
use caustic::render::{AdapterChoice, GpuContext};
use caustic::scene::DEFAULT_SCENE;
use clap::{Args, Parser, Subcommand};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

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
    /// Check the command (its flags, the files it reads, a render's scene
    /// and settings) and say what it would do, without doing it.
    #[arg(long, global = true)]
    dry_run: bool,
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
    /// Write a scene as Mitsuba 3 renders it exactly (scene.json + PLY meshes),
    /// for scripts/mitsuba-compare.py; refuses what Mitsuba would render differently.
    ExportMitsuba {
        scene: PathBuf,
        #[arg(long, default_value_t = 512)]
        width: u32,
        #[arg(long, default_value_t = 512)]
        height: u32,
        #[arg(long, default_value_t = 8)]
        max_depth: u32,
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Benchmark run time against error for both integrators, with ablations:
    /// writes results.json, summary.md and SVG plots.
    Bench(BenchArgs),
    /// A running server's jobs: list, submit, watch, get, cancel, delete.
    Jobs(caustic::client::command::JobsArgs),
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
    /// Seconds of rendering kept in this worker's film before it reports
    /// unasked (the front end asks sooner while a viewer watches, at
    /// checkpoints and near a job's end): the most a lost worker costs.
    #[arg(long, default_value_t = caustic::cluster::REPORT_SECONDS)]
    report_seconds: f64,
    /// Run this many workers on simulated GPUs instead of one on the
    /// adapter (the fleet simulator: docs/cluster.md); the adapter renders
    /// one sample of each job, replayed as every film's data.
    #[arg(long, requires = "simulate_rate")]
    simulate: Option<usize>,
    /// Pixel-samples per second of each simulated GPU.
    #[arg(long, requires = "simulate")]
    simulate_rate: Option<f64>,
    /// Seconds a unit may go unacknowledged before it is delivered again
    /// (must match the front end's).
    #[arg(long, env = "CAUSTIC_ACK_WAIT_S", default_value_t = caustic::cluster::ClusterConfig::new("").ack_wait.as_secs())]
    ack_wait_s: u64,
    #[command(flatten)]
    nats: NatsAuthArgs,
}

/// How the front end and the workers authenticate to NATS
/// (docs/cluster.md, "Credentials and least privilege").
#[derive(Args)]
struct NatsAuthArgs {
    /// NATS user (with --cluster-password).
    #[arg(long, env = "CAUSTIC_CLUSTER_USER", requires = "cluster_password")]
    cluster_user: Option<String>,
    /// NATS password (prefer the environment variable to the flag).
    #[arg(long, env = "CAUSTIC_CLUSTER_PASSWORD", hide_env_values = true, requires_all = ["cluster_user", "cluster"])]
    cluster_password: Option<String>,
    /// NATS token, instead of a user and password.
    #[arg(
        long,
        env = "CAUSTIC_CLUSTER_TOKEN",
        hide_env_values = true,
        conflicts_with = "cluster_user",
        requires = "cluster"
    )]
    cluster_token: Option<String>,
    /// PEM file of the CA that signed the NATS server's TLS certificate
    /// (TLS follows the URL: `tls://HOST:PORT`).
    #[arg(long, env = "CAUSTIC_CLUSTER_CA", requires = "cluster")]
    cluster_ca: Option<PathBuf>,
    /// Copies JetStream keeps of caustic's streams, buckets and object
    /// stores, for a clustered NATS (1-5; applied where this process creates
    /// them: docs/cluster.md, "Replication").
    #[arg(long, env = "CAUSTIC_CLUSTER_REPLICAS", default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=5), requires = "cluster")]
    cluster_replicas: u8,
}

impl NatsAuthArgs {
    fn apply(self, config: &mut caustic::cluster::ClusterConfig) {
        use caustic::cluster::Credentials;
        config.credentials = match (self.cluster_user, self.cluster_password, self.cluster_token) {
            (Some(user), Some(password), _) => Credentials::UserPassword { user, password },
            (_, _, Some(token)) => Credentials::Token(token),
            _ => Credentials::None,
        };
        config.ca_file = self.cluster_ca;
        config.replicas = usize::from(self.cluster_replicas);
    }
}

#[derive(Args)]
struct BenchArgs {
    /// Output folder (references rendered here are cached in its refs/).
    #[arg(short, long, default_value = "bench-results")]
    out: PathBuf,
    /// The test data folder (scenes/, refs/, gltf/; the full suite also
    /// meshes/ of the shared assets).
    #[arg(long, default_value = "tests/data")]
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
    /// Also time adaptive sampling to each scene's relMSE target against
    /// uniform sampling.
    #[arg(long)]
    adaptive: bool,
    /// The adaptive renders' goal: `tiles` or `image` (render --adaptive-goal).
    #[arg(long, requires = "adaptive", default_value = "tiles")]
    adaptive_goal: caustic::render::adaptive::AdaptiveGoal,
    /// The adaptive renders' tile side: 16 or 8 (render --adaptive-tile).
    #[arg(long, requires = "adaptive", default_value_t = caustic::render::adaptive::DEFAULT_TILE)]
    adaptive_tile: u32,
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
        adaptive: args.adaptive,
        adaptive_goal: args.adaptive_goal,
        adaptive_tile: args.adaptive_tile,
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

/// The library's defaults, which the flags' defaults are (one source).
fn serve_defaults() -> caustic::server::ServeConfig {
    caustic::server::ServeConfig::default()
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
    #[arg(long, env = "CAUSTIC_MAX_UPLOAD_MB", default_value_t = serve_defaults().max_upload_bytes >> 20)]
    max_upload_mb: usize,
    /// Require this bearer token on /api/ routes.
    #[arg(long, env = "CAUSTIC_TOKEN")]
    token: Option<String>,
    /// Largest accepted image width and height.
    #[arg(long, env = "CAUSTIC_MAX_RESOLUTION", default_value_t = serve_defaults().limits.max_width)]
    max_resolution: u32,
    /// Largest accepted samples per pixel.
    #[arg(long, env = "CAUSTIC_MAX_SPP", default_value_t = serve_defaults().limits.max_spp)]
    max_spp: u32,
    /// Largest accepted triangle count.
    #[arg(long, env = "CAUSTIC_MAX_TRIANGLES", default_value_t = serve_defaults().limits.max_triangles)]
    max_triangles: usize,
    /// Jobs that render at once, sharing the GPU pass by pass.
    #[arg(long, env = "CAUSTIC_MAX_RUNNING", default_value_t = serve_defaults().max_running)]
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
    /// Render on several adapters of this host, one device each, the jobs'
    /// samples spread over them: `all` (every GPU) or a list such as
    /// `0,2` (GPU indices) or `gpu:0,cpu`; one adapter is `--adapter`'s path.
    #[arg(long, env = "CAUSTIC_ADAPTERS")]
    adapters: Option<String>,
    /// Seconds a cluster unit or report may go unacknowledged before it is
    /// delivered again.
    #[arg(long, env = "CAUSTIC_ACK_WAIT_S", default_value_t = caustic::cluster::ClusterConfig::new("").ack_wait.as_secs())]
    ack_wait_s: u64,
    /// Samples per cluster work unit [default: sized by the job: at most
    /// 4096 units, each at least 64k pixel-samples].
    #[arg(long)]
    unit_spp: Option<u32>,
    /// Decoded texture memory one scene may use (images at 4 bytes a texel,
    /// environment maps at 12); larger scenes are refused with 413.
    #[arg(long, env = "CAUSTIC_MAX_TEXTURE_MB", default_value_t = serve_defaults().limits.max_texture_bytes >> 20)]
    max_texture_mb: u64,
    /// Memory the waiting jobs' prepared scenes may hold, in MiB.
    #[arg(long, env = "CAUSTIC_MAX_QUEUED_MB", default_value_t = serve_defaults().max_queued_bytes >> 20)]
    max_queued_mb: u64,
    /// Uploads parsed at once (their bodies are read first, within
    /// max-parsing uploads' worth of memory).
    #[arg(long, env = "CAUSTIC_MAX_PARSING", default_value_t = serve_defaults().max_parsing)]
    max_parsing: usize,
    /// Memory the scenes being parsed may take together, in MiB (estimated
    /// from their bytes: JSON text costs more than binary buffers); a scene
    /// that alone needs more is refused with 413.
    #[arg(long, env = "CAUSTIC_MAX_PARSE_MB", default_value_t = serve_defaults().max_parse_bytes >> 20)]
    max_parse_mb: u64,
    /// Open HTTP connections (capped below the process's descriptor limit).
    #[arg(long, env = "CAUSTIC_MAX_CONNECTIONS", default_value_t = serve_defaults().max_connections)]
    max_connections: usize,
    /// Open WebSocket viewers.
    #[arg(long, env = "CAUSTIC_MAX_VIEWERS", default_value_t = serve_defaults().max_viewers)]
    max_viewers: usize,
    /// Seconds a client has to send a request's headers (and that an idle
    /// keep-alive connection stays open).
    #[arg(long, env = "CAUSTIC_HEADER_TIMEOUT_S", default_value_t = serve_defaults().header_timeout.as_secs())]
    header_timeout_s: u64,
    /// Seconds a client has to send a request's body.
    #[arg(long, env = "CAUSTIC_BODY_TIMEOUT_S", default_value_t = serve_defaults().body_timeout.as_secs())]
    body_timeout_s: u64,
    /// Finished jobs kept (the oldest beyond are deleted with their files).
    #[arg(long, env = "CAUSTIC_KEEP_JOBS", default_value_t = serve_defaults().retention.max_jobs)]
    keep_jobs: usize,
    /// Disk space finished jobs may take, in GiB.
    #[arg(long, env = "CAUSTIC_KEEP_GB", default_value_t = serve_defaults().retention.max_bytes >> 30)]
    keep_gb: u64,
    /// Days a finished job is kept [forever].
    #[arg(long, env = "CAUSTIC_KEEP_DAYS")]
    keep_days: Option<f64>,
    #[command(flatten)]
    nats: NatsAuthArgs,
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
    let (config, addr) = serve_config(adapter, args)?;
    tracing::info!(data_dir = %config.data_dir.display(), "starting the server");
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(caustic::server::serve(config, addr))
}

fn serve_config(
    adapter: &AdapterChoice,
    args: ServeArgs,
) -> Result<(caustic::server::ServeConfig, std::net::SocketAddr)> {
    let addr = args
        .addr
        .unwrap_or_else(|| "127.0.0.1:8080".parse().expect("valid address"));
    let adapters = match &args.adapters {
        Some(list) => caustic::render::parse_adapter_list(list)?,
        None => Vec::new(),
    };
    if args.cluster.is_some() && adapters.len() > 1 {
        bail!("--adapters renders here, --cluster on the cluster's workers: choose one");
    }
    let adapter = match adapters.as_slice() {
        [one] => one.clone(),
        [] => adapter.clone(),
        _ => {
            if *adapter != AdapterChoice::Auto {
                tracing::warn!(%adapter, "--adapter is unused: --adapters names the devices");
            }
            adapter.clone()
        }
    };
    let config = caustic::server::ServeConfig {
        adapters,
        data_dir: args.data_dir.unwrap_or_else(default_data_dir),
        max_upload_bytes: args.max_upload_mb << 20,
        token: args.token.filter(|t| !t.is_empty()),
        adapter,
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
        max_parse_bytes: args.max_parse_mb.max(1) << 20,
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
            args.nats.apply(&mut c);
            c
        }),
        ..Default::default()
    };
    Ok((config, addr))
}

/// `--dry-run`: what the command would do, from its checked arguments,
/// files and (for a render) its loaded scene; nothing is rendered, served
/// or written.
fn dry_run(adapter: &AdapterChoice, command: Command) -> Result<()> {
    let readable = |path: &Path| {
        std::fs::metadata(path)
            .map(|_| ())
            .with_context(|| format!("cannot read {}", path.display()))
    };
    match command {
        Command::Serve(args) => {
            let (config, addr) = serve_config(adapter, args)?;
            println!(
                "would serve on http://{addr} on the {adapter} adapter, keeping jobs in {}{}",
                config.data_dir.display(),
                match (&config.initial_scene, &config.cluster) {
                    (_, Some(c)) => format!(", rendering on the cluster at {}", c.url),
                    (Some(_), None) => ", with the default scene's job if that is empty".into(),
                    (None, None) => String::new(),
                }
            );
        }
        Command::Render(args) => {
            let plan = caustic::render::command::plan(&args)?;
            for w in &plan.warnings {
                eprintln!("warning: {}", w.message);
            }
            let s = &plan.settings;
            println!(
                "would render {} ({} triangles) at {}x{}, {} spp, max depth {}, to {}",
                args.scene
                    .as_deref()
                    .map_or("the embedded default scene".into(), |p| p
                        .display()
                        .to_string()),
                plan.scene.triangle_count(),
                s.width,
                s.height,
                s.spp,
                s.max_depth,
                args.output.display()
            );
            if !plan.scene.variants.is_empty() {
                println!(
                    "material variants (--variant): {}",
                    plan.scene.variant_names().join(", ")
                );
            }
        }
        Command::Jobs(_) => bail!("`jobs` asks a running server: it has no dry run"),
        Command::Compare { image, reference } => {
            readable(&image)?;
            readable(&reference)?;
            println!(
                "would compare {} with {}",
                image.display(),
                reference.display()
            );
        }
        Command::ExportMitsuba { scene, output, .. } => {
            caustic::scene::load_scene(&scene)?;
            println!("would export {} to {}", scene.display(), output.display());
        }
        Command::Bench(args) => {
            if !args.assets.is_dir() {
                bail!("--assets {}: no such folder", args.assets.display());
            }
            println!(
                "would benchmark the {:?} suite from {} into {}",
                args.suite,
                args.assets.display(),
                args.out.display()
            );
        }
        Command::Healthcheck { addr } => println!("would ask http://{addr}/healthz"),
        Command::Worker(args) => println!("would render units from {}", args.cluster),
    }
    Ok(())
}

fn worker(adapter: &AdapterChoice, args: WorkerArgs) -> Result<()> {
    if !(args.unit_seconds > 0.0 && args.unit_seconds <= 600.0) {
        bail!("--unit-seconds must be in (0, 600]");
    }
    if !(args.report_seconds > 0.0 && args.report_seconds <= 3600.0) {
        bail!("--report-seconds must be in (0, 3600]");
    }
    let simulate = match (args.simulate, args.simulate_rate) {
        (Some(workers), Some(rate)) => {
            if !(1..=4096).contains(&workers) {
                bail!("--simulate must be 1 to 4096 workers");
            }
            if !(rate.is_finite() && rate >= 1.0) {
                bail!("--simulate-rate must be at least 1 pixel-sample per second");
            }
            Some(caustic::cluster::worker::Simulation { workers, rate })
        }
        _ => None,
    };
    let name = match args.name {
        Some(n) => n,
        None => {
            let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
            format!("{}-{}", host.trim(), std::process::id())
        }
    };
    let mut cluster = caustic::cluster::ClusterConfig::new(&args.cluster);
    cluster.ack_wait = Duration::from_secs(args.ack_wait_s.max(1));
    args.nats.apply(&mut cluster);
    let options = caustic::cluster::worker::WorkerOptions {
        cluster,
        adapter: adapter.clone(),
        name,
        unit_seconds: args.unit_seconds,
        report_seconds: args.report_seconds,
        simulate,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(caustic::cluster::worker::run(options))
}

/// Mesa's Vulkan drivers probe Wayland, whose client library prints "error:
/// XDG_RUNTIME_DIR is invalid or not set in the environment" where no login
/// session set it (containers, ssh, CI): a line that reads as caustic's
/// error and is not one. A private folder of our own gives it what it checks.
fn give_wayland_a_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| Path::new(&d).is_absolute()) {
        return;
    }
    // SAFETY: getuid cannot fail.
    let uid = unsafe { libc::getuid() };
    let dir = std::env::temp_dir().join(format!("caustic-runtime-{uid}"));
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let made = std::fs::DirBuilder::new()
        .mode(0o700)
        .recursive(true)
        .create(&dir);
    let private = std::fs::metadata(&dir)
        .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0);
    if made.is_ok() && private {
        // SAFETY: called first in main, before any other thread exists.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    }
}

fn main() {
    give_wayland_a_runtime_dir();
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
    if cli.dry_run {
        let command = cli.command.unwrap_or_else(|| {
            let with_serve = std::env::args().chain(["serve".to_string()]);
            Cli::parse_from(with_serve)
                .command
                .expect("`serve` was appended")
        });
        if let Err(e) = dry_run(&cli.adapter, command) {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
        return;
    }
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
        Some(Command::Jobs(args)) => caustic::client::command::run(args),
        Some(Command::Compare { image, reference }) => compare(&image, &reference),
        Some(Command::ExportMitsuba {
            scene,
            width,
            height,
            max_depth,
            output,
        }) => caustic::mitsuba::export_file(
            &scene,
            &caustic::mitsuba::ExportSettings {
                width,
                height,
                max_depth,
            },
            &output,
        ),
        Some(Command::Bench(args)) => bench(&cli.adapter, args),
        Some(Command::Healthcheck { addr }) => healthcheck(addr),
        Some(Command::Worker(args)) => worker(&cli.adapter, args),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
