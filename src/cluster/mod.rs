//! caustic on NATS JetStream: many GPUs and hosts render one job together.
//! The front end (`caustic serve --cluster`) stores each submission in an
//! object store by digest (bundle.rs), the job's record in a key-value
//! bucket and its work units (unit.rs) in a work-queue stream; workers
//! (`caustic worker`, worker.rs) pull units, render their sample ranges and
//! put the accumulations (accumulation.rs) in the object store, reporting
//! each on a second work-queue stream that the front end merges from
//! (server/remote/). docs/cluster.md has the protocol and its faults.

pub mod accumulation;
pub mod bundle;
pub mod merge;
pub mod unit;
pub mod worker;

use anyhow::{Context, Result};
use async_nats::jetstream::{self, consumer, kv, object_store, stream};
use std::time::{Duration, Instant};
use tokio::io::AsyncReadExt;
use unit::{JobRecord, Report, Unit};

const UNITS_STREAM: &str = "CAUSTIC_UNITS";
/// How often a client pings its NATS server (async-nats's default is 60 s).
const PING_INTERVAL: Duration = Duration::from_secs(5);
const REPORTS_STREAM: &str = "CAUSTIC_REPORTS";
const JOBS_BUCKET: &str = "caustic_jobs";
/// Scene bundles and the front end's checkpoints.
const OBJECTS_BUCKET: &str = "caustic_objects";
/// Workers' accumulations: the only objects a worker may write
/// (deploy/nats/caustic-permissions.conf).
const ACCUMULATIONS_BUCKET: &str = "caustic_accumulations";
/// Core NATS subjects (no stream): workers' claims and the front end's
/// requests to report (`caustic.flush.<job>`).
const CLAIMS_SUBJECT: &str = "caustic.claims";
const FLUSH_SUBJECT: &str = "caustic.flush";
/// How often a worker says what it claims, and how long a claim stands
/// without being said again.
pub const CLAIM_INTERVAL: Duration = Duration::from_secs(1);
pub const CLAIM_LIFETIME: Duration = Duration::from_secs(4);
/// Seconds of rendering a worker holds in its film at most before it
/// reports unasked: the most a worker's death costs (docs/cluster.md).
pub const REPORT_SECONDS: f64 = 10.0;
const WORKERS_CONSUMER: &str = "workers";
const FRONT_END_CONSUMER: &str = "front_end";

/// How a process joins the cluster.
#[derive(Clone, Debug)]
pub struct ClusterConfig {
    /// nats://HOST:PORT, or several of one NATS cluster separated by commas
    pub url: String,
    /// How long a pulled message may go unacknowledged before JetStream
    /// delivers it again (workers extend it while they render).
    pub ack_wait: Duration,
    /// Deliveries of a unit before it is given up (its job fails).
    pub max_deliver: i64,
    /// Samples per unit; None sizes units by the job (at most 4096 units,
    /// each at least 64k pixel-samples).
    pub unit_spp: Option<u32>,
    /// How this process proves who it is to NATS.
    pub credentials: Credentials,
    /// A PEM file of the CA that signed the server's TLS certificate (TLS
    /// itself follows the URL: `tls://`).
    pub ca_file: Option<std::path::PathBuf>,
    /// Copies JetStream keeps of each stream, bucket and object store that
    /// this process creates (a NATS cluster of at least as many servers).
    pub replicas: usize,
}

/// NATS authentication (the server's `authorization` block).
#[derive(Clone, Default)]
pub enum Credentials {
    #[default]
    None,
    UserPassword {
        user: String,
        password: String,
    },
    Token(String),
}

impl std::fmt::Debug for Credentials {
    // Secrets stay out of logs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Credentials::None => write!(f, "none"),
            Credentials::UserPassword { user, .. } => write!(f, "user {user}"),
            Credentials::Token(_) => write!(f, "token"),
        }
    }
}

impl ClusterConfig {
    pub fn new(url: &str) -> Self {
        ClusterConfig {
            url: url.to_owned(),
            ack_wait: Duration::from_secs(30),
            max_deliver: 10,
            unit_spp: None,
            credentials: Credentials::None,
            ca_file: None,
            replicas: 1,
        }
    }

    fn connect_options(&self) -> async_nats::ConnectOptions {
        let options = match &self.credentials {
            Credentials::None => async_nats::ConnectOptions::new(),
            Credentials::UserPassword { user, password } => {
                async_nats::ConnectOptions::with_user_and_password(user.clone(), password.clone())
            }
            Credentials::Token(token) => async_nats::ConnectOptions::with_token(token.clone()),
        };
        let options = match &self.ca_file {
            Some(ca) => options.add_root_certificates(ca.clone()),
            None => options,
        };
        // A server cut off the network sends nothing, not even a reset: the
        // client learns it is gone from unanswered pings (two), and moves to
        // another server of the cluster.
        options
            .connection_timeout(Duration::from_secs(5))
            .ping_interval(PING_INTERVAL)
    }
}

/// A connection with the streams, buckets and consumers the roles share,
/// created where missing (with file storage, so a restart of nats-server
/// loses nothing).
#[derive(Clone)]
pub struct Cluster {
    pub client: async_nats::Client,
    js: jetstream::Context,
    jobs: kv::Store,
    objects: object_store::ObjectStore,
    accumulations: object_store::ObjectStore,
    units: stream::Stream,
    reports: stream::Stream,
    pub config: ClusterConfig,
}

/// Job ids and worker names become subject tokens and object names.
pub fn valid_token(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

impl Cluster {
    pub async fn connect(config: ClusterConfig) -> Result<Cluster> {
        // A comma-separated list names several servers of one NATS cluster
        // (the client learns the others from any one of them too).
        let servers: Vec<&str> = config.url.split(',').map(str::trim).collect();
        let client = config
            .connect_options()
            .connect(servers)
            .await
            .with_context(|| format!("connecting to NATS at {}", config.url))?;
        tracing::info!(url = %config.url, credentials = ?config.credentials, "connected to NATS");
        let js = jetstream::new(client.clone());
        // A NATS cluster that is still forming (servers started together,
        // as compose starts them) refuses streams of several replicas until
        // enough servers have joined: that is waited out, not a failure.
        let started = Instant::now();
        loop {
            match Self::open(&client, &js, &config).await {
                Ok(opened) => return Ok(opened),
                Err(e) if forming(&e) && started.elapsed() < CLUSTER_FORMING_PATIENCE => {
                    tracing::warn!("JetStream is not ready for caustic's streams: {e:#}; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Creates or opens caustic's streams, bucket and object stores.
    async fn open(
        client: &async_nats::Client,
        js: &jetstream::Context,
        config: &ClusterConfig,
    ) -> Result<Cluster> {
        let replicas = config.replicas;
        let work_queue = |name: &str, subjects: &str| stream::Config {
            name: name.to_owned(),
            subjects: vec![subjects.to_owned()],
            retention: stream::RetentionPolicy::WorkQueue,
            storage: stream::StorageType::File,
            duplicate_window: Duration::from_secs(120),
            num_replicas: replicas,
            ..Default::default()
        };
        let mut units = js
            .get_or_create_stream(work_queue(UNITS_STREAM, "caustic.units.*"))
            .await
            .context("creating the work-unit stream (is JetStream enabled on the server?)")?;
        let mut reports = js
            .get_or_create_stream(work_queue(REPORTS_STREAM, "caustic.reports.*"))
            .await
            .context("creating the report stream")?;
        // The bucket's stream as async-nats would make it; its own
        // create_key_value first reads the account info, which it cannot
        // parse from nats-server 2.9.
        js.get_or_create_stream(stream::Config {
            name: format!("KV_{JOBS_BUCKET}"),
            subjects: vec![format!("$KV.{JOBS_BUCKET}.>")],
            max_messages_per_subject: 1,
            storage: stream::StorageType::File,
            allow_rollup: true,
            deny_delete: true,
            allow_direct: true,
            discard: stream::DiscardPolicy::New,
            num_replicas: replicas,
            ..Default::default()
        })
        .await
        .context("creating the job bucket")?;
        let jobs = js
            .get_key_value(JOBS_BUCKET)
            .await
            .context("opening the job bucket")?;
        let objects = object_store(js, OBJECTS_BUCKET, replicas).await?;
        let accumulations = object_store(js, ACCUMULATIONS_BUCKET, replicas).await?;
        for stream in [&mut units, &mut reports] {
            warn_on_replicas(stream, replicas).await;
        }
        for name in [
            format!("KV_{JOBS_BUCKET}"),
            format!("OBJ_{OBJECTS_BUCKET}"),
            format!("OBJ_{ACCUMULATIONS_BUCKET}"),
        ] {
            if let Ok(mut stream) = js.get_stream(&name).await {
                warn_on_replicas(&mut stream, replicas).await;
            }
        }
        Ok(Cluster {
            client: client.clone(),
            js: js.clone(),
            jobs,
            objects,
            accumulations,
            units,
            reports,
            config: config.clone(),
        })
    }

    pub fn connected(&self) -> bool {
        self.client.connection_state() == async_nats::connection::State::Connected
    }

    fn consumer_config(&self, name: &str) -> consumer::pull::Config {
        consumer::pull::Config {
            durable_name: Some(name.to_owned()),
            ack_policy: consumer::AckPolicy::Explicit,
            ack_wait: self.config.ack_wait,
            max_deliver: self.config.max_deliver,
            max_ack_pending: 10_000,
            ..Default::default()
        }
    }

    /// The workers' shared consumer of units (each unit goes to one of them).
    pub async fn unit_consumer(&self) -> Result<consumer::PullConsumer> {
        self.consumer(&self.units, WORKERS_CONSUMER).await
    }

    /// The front end's consumer of reports.
    pub async fn report_consumer(&self) -> Result<consumer::PullConsumer> {
        self.consumer(&self.reports, FRONT_END_CONSUMER).await
    }

    /// The durable consumer `name`, created with this process's settings
    /// where missing; an existing one keeps its own (the first process to
    /// start made it), which is logged when they differ.
    async fn consumer(
        &self,
        stream: &stream::Stream,
        name: &str,
    ) -> Result<consumer::PullConsumer> {
        let mut consumer: consumer::PullConsumer = stream
            .get_or_create_consumer(name, self.consumer_config(name))
            .await
            .with_context(|| format!("the consumer {name}"))?;
        let ack_wait = consumer.info().await?.config.ack_wait;
        if ack_wait != self.config.ack_wait {
            tracing::warn!(
                consumer = name,
                existing_s = ack_wait.as_secs_f64(),
                asked_s = self.config.ack_wait.as_secs_f64(),
                "the consumer exists with another ack wait, which it keeps (--ack-wait-s should match across the cluster)"
            );
        }
        Ok(consumer)
    }

    /// Publishes a unit, deduplicated by its id within two minutes.
    pub async fn publish_unit(&self, unit: &Unit, attempt: u32) -> Result<()> {
        let payload = serde_json::to_vec(unit)?;
        let publish = jetstream::message::PublishMessage::build()
            .payload(payload.into())
            .message_id(unit.message_id(attempt));
        self.js
            .send_publish(format!("caustic.units.{}", unit.job), publish)
            .await?
            .await
            .context("publishing a work unit")?;
        Ok(())
    }

    /// Drops the job's units not yet delivered (a cancel).
    pub async fn purge_units(&self, job: &str) -> Result<()> {
        self.units
            .purge()
            .filter(format!("caustic.units.{job}"))
            .await
            .context("purging the job's units")?;
        Ok(())
    }

    pub async fn publish_report(&self, report: &Report) -> Result<()> {
        let payload = serde_json::to_vec(report)?;
        self.js
            .publish(format!("caustic.reports.{}", report.job), payload.into())
            .await?
            .await
            .context("publishing a report")?;
        Ok(())
    }

    /// Says what this worker holds and renders (core NATS: a lost claim
    /// only delays).
    pub async fn publish_claim(&self, claim: &unit::Claim) -> Result<()> {
        let payload = serde_json::to_vec(claim)?;
        // The claim carries the name itself.
        let token = name_token(&claim.worker);
        self.client
            .publish(format!("{CLAIMS_SUBJECT}.{token}"), payload.into())
            .await
            .context("publishing a claim")?;
        Ok(())
    }

    /// Every worker's claims, as they are said.
    pub async fn claims(&self) -> Result<async_nats::Subscriber> {
        Ok(self.client.subscribe(format!("{CLAIMS_SUBJECT}.*")).await?)
    }

    /// Asks the workers holding samples of `job` to report them now.
    pub async fn request_reports(&self, job: &str) -> Result<()> {
        self.client
            .publish(format!("{FLUSH_SUBJECT}.{job}"), Default::default())
            .await
            .context("asking for reports")?;
        Ok(())
    }

    /// The front end's requests to report, as job ids.
    pub async fn report_requests(&self) -> Result<async_nats::Subscriber> {
        Ok(self.client.subscribe(format!("{FLUSH_SUBJECT}.*")).await?)
    }

    pub async fn record(&self, job: &str) -> Result<Option<JobRecord>> {
        match self.jobs.get(job).await.context("reading a job record")? {
            None => Ok(None),
            Some(bytes) => Ok(Some(
                serde_json::from_slice(&bytes).context("a job record in the bucket")?,
            )),
        }
    }

    pub async fn put_record(&self, record: &JobRecord) -> Result<()> {
        self.jobs
            .put(&record.job, serde_json::to_vec(record)?.into())
            .await
            .context("writing a job record")?;
        Ok(())
    }

    pub async fn delete_record(&self, job: &str) -> Result<()> {
        self.jobs
            .purge(job)
            .await
            .context("deleting a job record")?;
        Ok(())
    }

    /// The bucket an object lives in: accumulations in their own.
    fn store_of(&self, name: &str) -> &object_store::ObjectStore {
        if name.starts_with(ACCUMULATION_PREFIX) {
            &self.accumulations
        } else {
            &self.objects
        }
    }

    pub async fn put_object(&self, name: &str, bytes: &[u8]) -> Result<()> {
        let mut reader = bytes;
        self.store_of(name)
            .put(name, &mut reader)
            .await
            .with_context(|| format!("storing object {name}"))?;
        Ok(())
    }

    /// Stores `bytes` under `name` unless an object of that name exists.
    pub async fn put_object_once(&self, name: &str, bytes: &[u8]) -> Result<()> {
        if self.store_of(name).info(name).await.is_ok() {
            return Ok(());
        }
        self.put_object(name, bytes).await
    }

    /// The object's bytes; None when there is no such object.
    pub async fn get_object(&self, name: &str) -> Result<Option<Vec<u8>>> {
        // async-nats's object reader unwraps the creation of its consumer,
        // which fails while a clustered JetStream elects a stream's leader
        // (and, after a server is lost, for tens of seconds more): the read
        // runs as a task of its own, and where it fails the chunks are read
        // again one request each, which needs no consumer.
        let store = self.store_of(name).clone();
        let owned = name.to_owned();
        let failed = match tokio::spawn(async move { read_object(&store, &owned).await }).await {
            Ok(Ok(read)) => return Ok(read),
            Ok(Err(e)) => format!("{e:#}"),
            Err(e) if e.is_panic() => "the NATS client panicked mid-read".to_owned(),
            Err(_) => "the read was cancelled".to_owned(),
        };
        tracing::info!(object = name, "{failed}; reading its chunks one by one");
        self.get_object_by_requests(name)
            .await
            .with_context(|| format!("reading object {name} ({failed}, then by requests)"))
    }

    /// The object's chunks read one request each from its stream's leader
    /// (the next message of the object's chunk subject from a sequence on):
    /// slower than async-nats's reader for large objects, but without a
    /// consumer to create. What `get_object` falls back to.
    pub async fn get_object_by_requests(&self, name: &str) -> Result<Option<Vec<u8>>> {
        let store = self.store_of(name);
        let info = match store.info(name).await {
            Ok(info) if !info.deleted => info,
            Ok(_) => return Ok(None),
            Err(e) if e.kind() == object_store::InfoErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        let stream = self
            .js
            .get_stream_no_info(format!("OBJ_{}", info.bucket))
            .await?;
        let subject = format!("$O.{}.C.{}", info.bucket, info.nuid);
        let mut bytes = Vec::with_capacity(info.size);
        let mut from = 1;
        for chunk in 0..info.chunks {
            let message = stream
                .raw_message_builder()
                .sequence(from)
                .next_by_subject(subject.clone())
                .send()
                .await
                .with_context(|| format!("chunk {chunk} of {}", info.chunks))?;
            bytes.extend_from_slice(&message.payload);
            from = message.sequence + 1;
        }
        anyhow::ensure!(
            bytes.len() == info.size,
            "{} bytes in its chunks, its info says {}",
            bytes.len(),
            info.size
        );
        Ok(Some(bytes))
    }

    pub async fn delete_object(&self, name: &str) {
        if let Err(e) = self.store_of(name).delete(name).await {
            tracing::debug!(object = name, "deleting: {e}");
        }
    }
}

async fn read_object(store: &object_store::ObjectStore, name: &str) -> Result<Option<Vec<u8>>> {
    let mut object = match store.get(name).await {
        Ok(o) => o,
        Err(e) if e.kind() == object_store::GetErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading object {name}")),
    };
    let mut bytes = Vec::new();
    object
        .read_to_end(&mut bytes)
        .await
        .with_context(|| format!("reading object {name}"))?;
    Ok(Some(bytes))
}

/// A worker's name as one subject token or path segment (a host name may
/// hold dots): at most 64 letters, digits and dashes, others made `_`.
fn name_token(name: &str) -> String {
    let token: String = name
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if token.is_empty() { "_".into() } else { token }
}

pub fn scene_object(digest: &str) -> String {
    format!("scene/{digest}")
}

const ACCUMULATION_PREFIX: &str = "acc/";

/// The object of `worker`'s accumulation of `ranges`: `acc/JOB/WORKER/S0-S1`
/// for one range, and for several their hull, count and a digest of the
/// list. Two workers given copies of the same units (a tail published
/// again) can report the same ranges: each writes its own object, so that
/// dropping one copy never deletes the other.
pub fn accumulation_object(job: &str, worker: &str, ranges: &unit::RangeSet) -> String {
    let worker = name_token(worker);
    let all: Vec<(u32, u32)> = ranges.iter().collect();
    match all.as_slice() {
        [] => format!("{ACCUMULATION_PREFIX}{job}/{worker}/none"),
        [(a, b)] => format!("{ACCUMULATION_PREFIX}{job}/{worker}/{a}-{b}"),
        [first, .., last] => {
            let mut digest = ring::digest::Context::new(&ring::digest::SHA256);
            for (a, b) in &all {
                digest.update(&a.to_le_bytes());
                digest.update(&b.to_le_bytes());
            }
            let hex: String = digest.finish().as_ref()[..6]
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            format!(
                "{ACCUMULATION_PREFIX}{job}/{worker}/{}-{}.{}.{hex}",
                first.0,
                last.1,
                all.len()
            )
        }
    }
}

/// A stream made earlier with another replica count keeps it (JetStream
/// changes it only by an explicit update): said, not ignored.
async fn warn_on_replicas(stream: &mut stream::Stream, wanted: usize) {
    if let Ok(info) = stream.info().await
        && info.config.num_replicas != wanted
    {
        tracing::warn!(
            stream = %info.config.name,
            replicas = info.config.num_replicas,
            wanted,
            "the stream exists with another replica count and keeps it (nats stream edit changes it)"
        );
    }
}

/// How long a client waits for a forming NATS cluster to take its streams.
const CLUSTER_FORMING_PATIENCE: Duration = Duration::from_secs(30);

/// Whether creating a stream failed because the NATS cluster has not formed
/// yet (too few servers joined for the replicas, no meta leader yet, or no
/// answer), rather than for good.
fn forming(error: &anyhow::Error) -> bool {
    use jetstream::ErrorCode;
    use jetstream::context::CreateStreamErrorKind;
    error.chain().any(|cause| {
        cause
            .downcast_ref::<jetstream::context::CreateStreamError>()
            .is_some_and(|e| match e.kind() {
                CreateStreamErrorKind::JetStream(js) => matches!(
                    js.error_code(),
                    ErrorCode::CLUSTER_NO_PEERS | ErrorCode::CLUSTER_NOT_AVAILABLE
                ),
                CreateStreamErrorKind::TimedOut => true,
                _ => false,
            })
    })
}

/// The object store `bucket`, created (file storage, `replicas` copies)
/// where missing.
async fn object_store(
    js: &jetstream::Context,
    bucket: &str,
    replicas: usize,
) -> Result<object_store::ObjectStore> {
    match js.get_object_store(bucket).await {
        Ok(store) => Ok(store),
        Err(_) => js
            .create_object_store(object_store::Config {
                bucket: bucket.to_owned(),
                storage: stream::StorageType::File,
                num_replicas: replicas,
                ..Default::default()
            })
            .await
            .with_context(|| format!("creating the object store {bucket}")),
    }
}

/// A job's merged film at its `generation`-th commit: each commit writes a
/// new object and the record names it, so a crash between the two writes
/// leaves the record with the film it describes.
pub fn checkpoint_object(job: &str, generation: u64) -> String {
    format!("film/{job}/{generation}")
}

/// Attempts at a confirmed acknowledgement.
const ACK_ATTEMPTS: u32 = 4;

/// Acknowledges `message` and waits for its consumer's leader to confirm,
/// trying again while none answers. An unconfirmed ack can be lost while a
/// clustered JetStream elects a leader, and the message comes back after
/// the ack wait: a unit rendered twice, a report read again after its
/// object was deleted. (async-nats's `double_ack` takes a no-responders
/// status for a confirmation.)
pub async fn acknowledge(message: &jetstream::Message) {
    let Some(reply) = message.reply.clone() else {
        return;
    };
    let mut wait = Duration::from_millis(250);
    for attempt in 1..=ACK_ATTEMPTS {
        let asked = message
            .context
            .client()
            .request(reply.clone(), "+ACK".into())
            .await;
        match asked {
            Ok(_) => return,
            Err(e) if attempt == ACK_ATTEMPTS => {
                tracing::warn!(subject = %message.subject, "acknowledging: {e}; it may be delivered again");
            }
            Err(e) => {
                tracing::debug!(subject = %message.subject, attempt, "acknowledging: {e}; trying again");
                tokio::time::sleep(wait).await;
                wait *= 2;
            }
        }
    }
}
