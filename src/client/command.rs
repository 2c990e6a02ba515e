//! `caustic jobs`: list, submit, watch, get, cancel and delete the jobs of a
//! running server from the command line.

use super::{Client, Submission, gltf_files};
use crate::server::{JobInfo, JobSettings, JobState};
use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct JobsArgs {
    /// The server's URL.
    #[arg(long, env = "CAUSTIC_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// The server's bearer token (its --token).
    #[arg(long, env = "CAUSTIC_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    #[command(subcommand)]
    pub action: Action,
}

#[derive(clap::Subcommand)]
pub enum Action {
    /// The jobs, oldest first: id, state, samples, size, format.
    List {
        /// As the API's JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Uploads a scene (.json, .gltf with the files it names, .glb, .obj,
    /// .ply) and prints the new job's id.
    Submit {
        scene: PathBuf,
        /// The job's settings as JSON (`{"spp": 64}`); the flags below override its keys.
        #[arg(long)]
        settings: Option<String>,
        #[arg(long)]
        spp: Option<u32>,
        #[arg(long)]
        width: Option<u32>,
        #[arg(long)]
        height: Option<u32>,
        /// More files to upload with the scene, named by their path relative to its folder.
        #[arg(long = "file")]
        files: Vec<PathBuf>,
        /// Then watch it until it ends (as `watch`).
        #[arg(long)]
        watch: bool,
        /// With --watch: write the finished image here (.png or .exr).
        #[arg(short, long, requires = "watch")]
        output: Option<PathBuf>,
    },
    /// Prints progress until the job ends; exits non-zero unless it is done.
    Watch {
        id: String,
        /// Write the finished image here (.png or .exr).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Prints the job as JSON; with -o, writes its image so far.
    Get {
        id: String,
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// The newest denoised checkpoint instead of the raw image.
        #[arg(long, requires = "output")]
        denoised: bool,
    },
    /// Cancels a queued or running job (it stays listed with its image so far).
    Cancel { id: String },
    /// Removes a job and its files (cancelling it first if it runs).
    Delete { id: String },
}

pub fn run(args: JobsArgs) -> Result<()> {
    let client = Client::new(&args.server, args.token)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(act(&client, args.action))
}

async fn act(client: &Client, action: Action) -> Result<()> {
    match action {
        Action::List { json } => {
            let jobs = client.list().await?;
            if json {
                println!("{}", serde_json::to_string_pretty(&jobs)?);
            } else {
                print_table(&jobs);
            }
        }
        Action::Submit {
            scene,
            settings,
            spp,
            width,
            height,
            files,
            watch,
            output,
        } => {
            let mut settings: JobSettings = match settings {
                Some(text) => serde_json::from_str(&text).context("--settings")?,
                None => JobSettings::default(),
            };
            settings.spp = spp.or(settings.spp);
            settings.width = width.or(settings.width);
            settings.height = height.or(settings.height);
            let mut all_files = files;
            if scene
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("gltf"))
            {
                for f in gltf_files(&scene)? {
                    if !all_files.contains(&f) {
                        all_files.push(f);
                    }
                }
            }
            let job = client
                .submit(&Submission {
                    scene,
                    settings,
                    files: all_files,
                })
                .await?;
            for w in &job.warnings {
                eprintln!("warning: {}", w.message);
            }
            println!("{}", job.id);
            if watch {
                watch_job(client, &job.id, output).await?;
            }
        }
        Action::Watch { id, output } => watch_job(client, &id, output).await?,
        Action::Get {
            id,
            output,
            denoised,
        } => {
            let job = client.get(&id).await?;
            println!("{}", serde_json::to_string_pretty(&job)?);
            if let Some(path) = output {
                download(client, &id, &path, denoised).await?;
            }
        }
        Action::Cancel { id } => {
            let job = client.cancel(&id).await?;
            println!("{} {}", job.id, job.state.as_str());
        }
        Action::Delete { id } => {
            client.delete(&id).await?;
            println!("{id} deleted");
        }
    }
    Ok(())
}

fn print_table(jobs: &[JobInfo]) {
    println!(
        "{:<28} {:<10} {:>15} {:>11} format",
        "id", "state", "spp", "size"
    );
    for j in jobs {
        println!(
            "{:<28} {:<10} {:>15} {:>11} {}",
            j.id,
            j.state.as_str(),
            format!("{}/{}", j.spp_done, j.spp_target),
            format!("{}x{}", j.width, j.height),
            j.scene_format
        );
    }
}

/// How often `watch` asks for the job.
const WATCH_INTERVAL: Duration = Duration::from_secs(1);

async fn watch_job(client: &Client, id: &str, output: Option<PathBuf>) -> Result<()> {
    let mut last = None;
    let job = loop {
        let job = client.get(id).await?;
        let line = format!(
            "{} {}: {}/{} spp, {:.2} M samples/s, {:.1} s",
            job.id,
            job.state.as_str(),
            job.spp_done,
            job.spp_target,
            job.samples_per_second / 1e6,
            job.elapsed_ms as f64 / 1e3
        );
        if last.as_ref() != Some(&line) {
            eprintln!("{line}");
            last = Some(line);
        }
        if job.state.is_terminal() {
            break job;
        }
        tokio::time::sleep(WATCH_INTERVAL).await;
    };
    match job.state {
        JobState::Done => {
            if let Some(path) = output {
                download(client, id, &path, false).await?;
            }
            Ok(())
        }
        JobState::Failed => bail!(
            "job {id} failed: {}",
            job.error.as_deref().unwrap_or("no reason given")
        ),
        other => bail!("job {id} ended {}", other.as_str()),
    }
}

async fn download(client: &Client, id: &str, path: &std::path::Path, denoised: bool) -> Result<()> {
    let file = match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("exr") => "image.exr",
        Some(e) if e.eq_ignore_ascii_case("png") => "image.png",
        _ => bail!("{}: the image is written as .png or .exr", path.display()),
    };
    let bytes = client.image(id, file, denoised).await?;
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
