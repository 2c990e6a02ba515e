//! The `docker` and `docker-compose` command lines these tests drive: each
//! container, volume and compose project is named for this test process and
//! removed when its handle drops, so a failed test leaves nothing running.

use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The image under test: `caustic`, as scripts/docker/build.sh tags it.
pub fn image() -> String {
    std::env::var("CAUSTIC_TEST_IMAGE").unwrap_or_else(|_| "caustic".into())
}

/// A name no other test or earlier run uses.
pub fn unique(what: &str) -> String {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::SeqCst);
    format!("caustic-test-{what}-{}-{n}", std::process::id())
}

fn output(program: &str, args: &[&str]) -> Output {
    Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{program} could not be started ({e}): the container tests need a Docker engine with Compose (scripts/test.sh)"))
}

/// Runs `docker args`, fails the test if it fails; its standard output.
pub fn docker(args: &[&str]) -> String {
    let out = output("docker", args);
    assert!(
        out.status.success(),
        "docker {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_owned()
}

/// Fails the test, naming the missing piece, unless the engine answers and
/// the image exists.
pub fn require_image() {
    let image = image();
    let out = output(
        "docker",
        &["image", "inspect", "--format", "{{.Id}}", &image],
    );
    assert!(
        out.status.success(),
        "no image {image}: build it with scripts/docker/build.sh ({})",
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

pub struct Volume(pub String);

impl Volume {
    pub fn new() -> Volume {
        let name = unique("data");
        docker(&["volume", "create", &name]);
        Volume(name)
    }

    /// The `-v` argument that mounts it as the image's data directory.
    pub fn as_data(&self) -> String {
        format!("{}:/var/lib/caustic/data", self.0)
    }
}

impl Drop for Volume {
    fn drop(&mut self) {
        let _ = output("docker", &["volume", "rm", "-f", &self.0]);
    }
}

pub struct Container {
    pub name: String,
    /// Removed on drop (`run`'s containers; compose owns its own).
    owned: bool,
}

impl Container {
    /// `docker run -d` of the image with `options` before it and `command`
    /// after it (the image's CMD when empty).
    pub fn run(options: &[&str], command: &[&str]) -> Container {
        let name = unique("run");
        let image = image();
        let mut args = vec!["run", "-d", "--name", &name];
        args.extend_from_slice(options);
        args.push(&image);
        args.extend_from_slice(command);
        docker(&args);
        Container { name, owned: true }
    }

    /// A compose service's container, found by its name (compose removes it).
    pub fn named(name: &str) -> Container {
        Container {
            name: name.into(),
            owned: false,
        }
    }

    /// The host address its port 8080 is published on, once docker has one.
    pub fn addr(&self) -> Option<String> {
        let out = output("docker", &["port", &self.name, "8080/tcp"]);
        let mapped = String::from_utf8_lossy(&out.stdout);
        let first = mapped.lines().next()?;
        out.status
            .success()
            .then(|| first.replace("0.0.0.0", "127.0.0.1"))
    }

    pub fn inspect(&self, format: &str) -> String {
        docker(&["inspect", "--format", format, &self.name])
    }

    pub fn logs(&self) -> String {
        let out = output("docker", &["logs", &self.name]);
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    }

    pub fn exec(&self, command: &[&str]) -> String {
        let mut args = vec!["exec", &self.name];
        args.extend_from_slice(command);
        docker(&args)
    }

    /// Waits until the image's HEALTHCHECK reports healthy.
    pub fn wait_healthy(&self, within: Duration) {
        let start = Instant::now();
        loop {
            let health = self.inspect("{{.State.Health.Status}}");
            if health == "healthy" {
                return;
            }
            assert!(
                start.elapsed() < within && self.inspect("{{.State.Running}}") == "true",
                "{} is {health} after {:?}: {}",
                self.name,
                start.elapsed(),
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    /// Waits until the server answers /healthz on its published port.
    pub async fn wait_listening(&self) -> String {
        let start = Instant::now();
        loop {
            if let Some(addr) = self.addr()
                && reqwest::get(format!("http://{addr}/healthz"))
                    .await
                    .is_ok_and(|r| r.status().is_success())
            {
                return addr;
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "{} never answered: {}",
                self.name,
                self.logs()
            );
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
    }

    /// `docker stop` (SIGTERM, SIGKILL after `grace`); the exit code.
    pub fn stop(&self, grace: Duration) -> i64 {
        docker(&["stop", "-t", &grace.as_secs().to_string(), &self.name]);
        self.inspect("{{.State.ExitCode}}").parse().unwrap()
    }

    pub fn kill(&self) {
        docker(&["kill", &self.name]);
    }

    pub fn start(&self) {
        docker(&["start", &self.name]);
    }
}

impl Drop for Container {
    fn drop(&mut self) {
        if self.owned {
            if std::thread::panicking() {
                eprintln!("--- {} ---\n{}", self.name, self.logs());
            }
            let _ = output("docker", &["rm", "-f", "-v", &self.name]);
        }
    }
}

/// deploy/compose.yaml (with `overlays`, files of deploy/ merged over it)
/// brought up as a project of its own.
pub struct Compose {
    pub project: String,
    files: Vec<String>,
    env: Vec<(String, String)>,
}

impl Compose {
    pub fn up(overlays: &[&str], workers: usize) -> Compose {
        let port = free_port();
        let compose = Compose {
            project: unique("compose").replace('-', ""),
            files: std::iter::once("compose.yaml")
                .chain(overlays.iter().copied())
                .map(|f| format!("{}/deploy/{f}", env!("CARGO_MANIFEST_DIR")))
                .collect(),
            env: vec![
                (
                    "CAUSTIC_NATS_FRONT_END_PASSWORD".into(),
                    unique("front-end"),
                ),
                ("CAUSTIC_NATS_WORKER_PASSWORD".into(), unique("worker")),
                ("CAUSTIC_PORT".into(), port.to_string()),
                ("CAUSTIC_IMAGE".into(), image()),
            ],
        };
        compose.run(&[
            "up",
            "-d",
            "--no-build",
            "--scale",
            &format!("worker={workers}"),
        ]);
        compose
    }

    pub fn run(&self, args: &[&str]) -> String {
        let mut command = Command::new("docker-compose");
        command.args(["-p", &self.project]);
        for file in &self.files {
            command.args(["-f", file]);
        }
        command.args(args);
        for (k, v) in &self.env {
            command.env(k, v);
        }
        let out = command
            .output()
            .expect("docker-compose could not be started (scripts/test.sh installs it)");
        assert!(
            out.status.success(),
            "docker-compose {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// The container of `service`'s `index`-th replica (from 1).
    pub fn container(&self, service: &str, index: usize) -> Container {
        Container::named(&format!("{}_{service}_{index}", self.project))
    }

    pub fn network(&self) -> String {
        format!("{}_default", self.project)
    }
}

impl Drop for Compose {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("{}", self.run(&["logs", "--no-color", "--tail", "200"]));
        }
        self.run(&["down", "-v", "-t", "5"]);
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
