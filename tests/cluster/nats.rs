//! nats-server for a test (JetStream on, a temporary store, a free loopback
//! port), `caustic worker` processes, and a JetStream client to look at or
//! tamper with what the cluster holds.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

pub struct Nats {
    child: Option<Child>,
    pub port: u16,
    store: tempfile::TempDir,
    /// A configuration file (users and permissions), when there is one.
    config: Option<PathBuf>,
}

/// The users of `Nats::start_with_users`: (user, password).
pub const FRONT_END_USER: (&str, &str) = ("front-end", "front-end-secret");
pub const WORKER_USER: (&str, &str) = ("worker", "worker-secret");

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The nats-server binary: CAUSTIC_NATS_SERVER, else `nats-server` on the
/// PATH. The cluster tests fail without it; scripts/test.sh sets it to
/// nats-server 2.10 (scripts/nats-server.sh).
fn binary() -> PathBuf {
    if let Some(path) = std::env::var_os("CAUSTIC_NATS_SERVER") {
        return PathBuf::from(path);
    }
    // Debian's package puts it in /usr/sbin, off a user's PATH.
    let debian = Path::new("/usr/sbin/nats-server");
    if debian.exists() {
        return debian.to_path_buf();
    }
    PathBuf::from("nats-server")
}

impl Nats {
    pub fn start() -> Nats {
        let mut nats = Nats {
            child: None,
            port: free_port(),
            store: tempfile::tempdir().unwrap(),
            config: None,
        };
        nats.launch();
        nats
    }

    /// A server that admits only the two users above, each with its role's
    /// permissions from deploy/nats/caustic-permissions.conf.
    pub fn start_with_users() -> Nats {
        let store = tempfile::tempdir().unwrap();
        let port = free_port();
        let permissions =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/nats/caustic-permissions.conf");
        // nats-server resolves includes beside the including file.
        std::fs::copy(&permissions, store.path().join("caustic-permissions.conf")).unwrap();
        let config = store.path().join("nats.conf");
        let text = format!(
            "listen: 127.0.0.1:{port}\njetstream {{ store_dir: \"{}\" }}\ninclude ./caustic-permissions.conf\nauthorization {{ users: [\n  {{ user: \"{}\", password: \"{}\", permissions: $CAUSTIC_FRONT_END_PERMISSIONS }}\n  {{ user: \"{}\", password: \"{}\", permissions: $CAUSTIC_WORKER_PERMISSIONS }}\n] }}\n",
            store.path().join("js").display(),
            FRONT_END_USER.0,
            FRONT_END_USER.1,
            WORKER_USER.0,
            WORKER_USER.1,
        );
        std::fs::write(&config, text).unwrap();
        let mut nats = Nats {
            child: None,
            port,
            store,
            config: Some(config),
        };
        nats.launch();
        nats
    }

    /// `count` servers of one JetStream cluster on loopback, each routed to
    /// the others (deploy/nats/cluster.conf's shape); their logs in their
    /// stores (`log`).
    pub fn start_cluster(count: usize) -> Vec<Nats> {
        let ports: Vec<(u16, u16)> = (0..count).map(|_| (free_port(), free_port())).collect();
        let routes: Vec<String> = ports
            .iter()
            .map(|(_, route)| format!("nats-route://127.0.0.1:{route}"))
            .collect();
        let mut servers: Vec<Nats> = ports
            .iter()
            .enumerate()
            .map(|(i, &(port, route))| {
                let store = tempfile::tempdir().unwrap();
                let config = store.path().join("nats.conf");
                let text = format!(
                    "server_name: n{i}\nlisten: 127.0.0.1:{port}\njetstream {{ store_dir: \"{}\" }}\ncluster {{\n  name: caustic\n  listen: 127.0.0.1:{route}\n  routes: [{}]\n}}\n",
                    store.path().join("js").display(),
                    routes.join(", "),
                );
                std::fs::write(&config, text).unwrap();
                Nats {
                    child: None,
                    port,
                    store,
                    config: Some(config),
                }
            })
            .collect();
        servers.iter_mut().for_each(Nats::launch);
        servers
    }

    /// Waits until JetStream answers for the account (a cluster has
    /// elected its meta leader): a missing stream is an answer.
    pub async fn wait_for_jetstream(&self) {
        use async_nats::jetstream::context::GetStreamErrorKind;
        let js = self.jetstream().await;
        for _ in 0..400 {
            match js.get_stream("CAUSTIC_UNITS").await {
                Ok(_) => return,
                Err(e) if matches!(e.kind(), GetStreamErrorKind::JetStream(j) if j.error_code() == async_nats::jetstream::ErrorCode::STREAM_NOT_FOUND) =>
                {
                    return;
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
            }
        }
        panic!("JetStream never answered on {}", self.url());
    }

    /// The server's log (servers started by `start_cluster`).
    pub fn log(&self) -> PathBuf {
        self.store.path().join("log")
    }

    /// kill -9, not started again.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().unwrap();
            c.wait().unwrap();
        }
    }

    fn launch(&mut self) {
        let mut command = Command::new(binary());
        match &self.config {
            Some(config) => command.arg("-c").arg(config),
            None => command
                .args([
                    "-js",
                    "-a",
                    "127.0.0.1",
                    "-p",
                    &self.port.to_string(),
                    "-sd",
                ])
                .arg(self.store.path()),
        };
        let log = std::fs::File::create(self.log()).unwrap();
        let child = command
            .stdout(Stdio::null())
            .stderr(Stdio::from(log))
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot start nats-server ({e}): set CAUSTIC_NATS_SERVER to one (scripts/nats-server.sh fetches 2.10) or put it on the PATH"
                )
            });
        self.child = Some(child);
        for _ in 0..200 {
            if std::net::TcpStream::connect(("127.0.0.1", self.port)).is_ok() {
                return;
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        panic!("nats-server did not listen on port {}", self.port);
    }

    /// Stops the server (SIGSTOP) without closing a connection: to its
    /// peers and clients it is a server cut off by the network, answering
    /// nothing, until `thaw`.
    pub fn freeze(&self) {
        self.signal("STOP");
    }

    pub fn thaw(&self) {
        self.signal("CONT");
    }

    fn signal(&self, name: &str) {
        let pid = self.child.as_ref().expect("a running server").id();
        let status = Command::new("kill")
            .args([format!("-{name}"), pid.to_string()])
            .status()
            .unwrap();
        assert!(status.success(), "kill -{name} {pid}");
    }

    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    /// kill -9, then the same server again on the same store and port.
    pub fn restart(&mut self) {
        self.kill();
        self.launch();
    }

    pub async fn jetstream(&self) -> async_nats::jetstream::Context {
        let client = async_nats::connect(self.url()).await.unwrap();
        async_nats::jetstream::new(client)
    }

    /// A JetStream client of `user` (user, password).
    pub async fn jetstream_as(&self, user: (&str, &str)) -> async_nats::jetstream::Context {
        let client =
            async_nats::ConnectOptions::with_user_and_password(user.0.into(), user.1.into())
                .connect(self.url())
                .await
                .unwrap();
        async_nats::jetstream::new(client)
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `caustic worker` on lavapipe, its log in `log`.
pub struct Worker {
    child: Child,
    pub log: PathBuf,
}

impl Worker {
    pub fn start(nats: &Nats, name: &str, logs: &Path) -> Worker {
        Self::start_with(nats, name, logs, 3)
    }

    /// `start` with the consumers' ack wait in seconds.
    pub fn start_with(nats: &Nats, name: &str, logs: &Path, ack_wait_s: u32) -> Worker {
        Self::launch(&nats.url(), name, logs, ack_wait_s, None, &[])
    }

    /// `start` with more arguments of `caustic worker`.
    pub fn start_with_args(nats: &Nats, name: &str, logs: &Path, args: &[&str]) -> Worker {
        Self::launch(&nats.url(), name, logs, 3, None, args)
    }

    /// `start` as `user` (user, password): the password from the environment.
    pub fn start_as(nats: &Nats, name: &str, logs: &Path, user: (&str, &str)) -> Worker {
        Self::launch(&nats.url(), name, logs, 3, Some(user), &[])
    }

    /// `start` on the servers `urls` (comma-separated) with `args`.
    pub fn start_on(urls: &str, name: &str, logs: &Path, args: &[&str]) -> Worker {
        Self::launch(urls, name, logs, 3, None, args)
    }

    fn launch(
        urls: &str,
        name: &str,
        logs: &Path,
        ack_wait_s: u32,
        user: Option<(&str, &str)>,
        args: &[&str],
    ) -> Worker {
        let log = logs.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).unwrap();
        let mut command = Command::new(env!("CARGO_BIN_EXE_caustic"));
        if let Some((user, password)) = user {
            command
                .env("CAUSTIC_CLUSTER_USER", user)
                .env("CAUSTIC_CLUSTER_PASSWORD", password);
        }
        let child = command
            .args(["--adapter", "cpu", "worker", "--cluster", urls])
            .args(["--name", name, "--ack-wait-s", &ack_wait_s.to_string()])
            .args(args)
            // CAUSTIC_TEST_WORKER_LOG: the workers' RUST_LOG, to see more
            // when a test fails (e.g. `caustic=debug,async_nats=debug`).
            .env(
                "RUST_LOG",
                std::env::var("CAUSTIC_TEST_WORKER_LOG").unwrap_or("caustic=info".into()),
            )
            .stdout(Stdio::null())
            .stderr(Stdio::from(file))
            .spawn()
            .expect("starting caustic worker");
        Worker { child, log }
    }

    /// SIGSTOP while it renders: the worker holds its units and answers
    /// nothing. (A worker stopped between runs is let go and stopped again.)
    pub fn stall_mid_run(&self) {
        let signal = |s| {
            // SAFETY: sends a signal to our own child.
            unsafe { libc::kill(self.child.id() as i32, s) };
        };
        for _ in 0..2000 {
            if self.rendering() {
                signal(libc::SIGSTOP);
                std::thread::sleep(Duration::from_millis(50));
                if self.rendering() {
                    return;
                }
                signal(libc::SIGCONT);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        panic!("the worker never rendered");
    }

    /// Whether its log's latest run has started and not ended.
    fn rendering(&self) -> bool {
        let text = std::fs::read_to_string(&self.log).unwrap();
        let last = text
            .lines()
            .rfind(|l| l.contains("rendering units") || l.contains("units rendered"));
        last.is_some_and(|l| l.contains("rendering units"))
    }

    /// kill -9.
    pub fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// The sample ranges this worker reported rendered, from its log.
    pub fn rendered(&self) -> Vec<(u32, u32)> {
        let text = std::fs::read_to_string(&self.log).unwrap();
        text.lines()
            .filter(|l| l.contains("units rendered"))
            .map(|l| {
                let field = |name: &str| -> u32 {
                    let at = l.find(&format!(" {name}=")).unwrap() + name.len() + 2;
                    l[at..].split(' ').next().unwrap().parse().unwrap()
                };
                (field("s0"), field("s1"))
            })
            .collect()
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
