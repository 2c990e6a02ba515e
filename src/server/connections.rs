//! The accept loop: hyper over tokio with the bounds `axum::serve` does not
//! offer.
//!
//! - At most `max_connections` connections are open, so descriptors are
//!   never exhausted. At the limit a new connection evicts the longest-open
//!   idle one (no request in progress: freshly opened, or kept alive between
//!   requests), as nginx reuses idle keep-alive connections; with none idle
//!   it evicts the connection whose request body crawls slowest (under
//!   `CRAWLING_BYTES_PER_S` after `CRAWL_GRACE`), and with none of those
//!   either it is closed on arrival. So a flood of idle connections, or of
//!   bodies trickled a byte at a time, cannot keep `/healthz` from answering.
//! - A client must send a request's headers within `header_timeout`, which
//!   also closes idle keep-alive connections.
//!
//! Body reads are bounded in body.rs (each route's limit, `body_timeout`,
//! the body memory budget), WebSocket messages and sends in stream.rs.

use super::App;
use axum::Router;
use axum::body::Bytes;
use hyper::body::{Body as _, Frame, Incoming, SizeHint};
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::BTreeMap;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::net::TcpListener;
use tokio::sync::{Notify, watch};
use tower::ServiceExt;

/// A body that has arrived slower than this on average, for at least
/// `CRAWL_GRACE`, crawls: at the connection limit it is closed for a new
/// connection (a real upload over a slow link sends far more).
const CRAWLING_BYTES_PER_S: f64 = 16.0 * 1024.0;
const CRAWL_GRACE: Duration = Duration::from_secs(1);
/// How long an evicted connection may finish a request it began after it
/// was found idle.
const EVICTED_GRACE: Duration = Duration::from_secs(1);

/// The body of a connection's current request, while it is arriving.
#[derive(Default)]
struct BodyProgress {
    /// When the body began to arrive; `None` when no body is arriving.
    since: Mutex<Option<Instant>>,
    bytes: AtomicU64,
}

impl BodyProgress {
    fn begin(&self) {
        self.bytes.store(0, Ordering::SeqCst);
        *self.since.lock().unwrap() = Some(Instant::now());
    }

    fn end(&self) {
        *self.since.lock().unwrap() = None;
    }

    /// Bytes per second of a body that crawls; `None` for any other.
    fn crawl_rate(&self) -> Option<f64> {
        let elapsed = (*self.since.lock().unwrap())?.elapsed();
        let rate = self.bytes.load(Ordering::SeqCst) as f64 / elapsed.as_secs_f64();
        (elapsed >= CRAWL_GRACE && rate < CRAWLING_BYTES_PER_S).then_some(rate)
    }
}

/// A request body that tells its connection's `BodyProgress` what arrived.
struct Counted {
    inner: Incoming,
    progress: Arc<BodyProgress>,
}

impl hyper::body::Body for Counted {
    type Data = Bytes;
    type Error = hyper::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, hyper::Error>>> {
        let polled = Pin::new(&mut self.inner).poll_frame(cx);
        match &polled {
            Poll::Ready(Some(Ok(frame))) => {
                if let Some(data) = frame.data_ref() {
                    (self.progress.bytes).fetch_add(data.len() as u64, Ordering::SeqCst);
                }
            }
            Poll::Ready(_) => self.progress.end(),
            Poll::Pending => {}
        }
        polled
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// One open connection, as the eviction sees it.
struct Open {
    requests_in_progress: Arc<AtomicUsize>,
    body: Arc<BodyProgress>,
    /// Asks an idle connection to close once its request (if one began
    /// meanwhile) is answered.
    evict: Arc<Notify>,
    /// Closes a crawling connection at once, its request unanswered.
    kill: Arc<Notify>,
    /// Told to close: no longer counted against the limit.
    evicted: bool,
}

/// Open connections by the order they were accepted.
#[derive(Default)]
struct Table {
    open: Mutex<BTreeMap<u64, Open>>,
}

impl Table {
    /// Makes room for one more connection under `limit`: true if there is
    /// room, after evicting the oldest idle connection, else the slowest
    /// crawling one, if needed.
    fn make_room(&self, limit: usize) -> bool {
        let mut open = self.open.lock().unwrap();
        let live = open.values().filter(|c| !c.evicted).count();
        if live < limit {
            return true;
        }
        let idle = open
            .values_mut()
            .find(|c| !c.evicted && c.requests_in_progress.load(Ordering::SeqCst) == 0);
        if let Some(c) = idle {
            c.evicted = true;
            c.evict.notify_one();
            return true;
        }
        let crawling = open
            .values_mut()
            .filter(|c| !c.evicted)
            .filter_map(|c| c.body.crawl_rate().map(|rate| (rate, c)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match crawling {
            Some((rate, c)) => {
                tracing::debug!(rate, "a crawling request body closed for a new connection");
                c.evicted = true;
                c.kill.notify_one();
                true
            }
            None => false,
        }
    }
}

pub async fn serve(
    listener: TcpListener,
    router: Router,
    app: Arc<App>,
    mut stop: watch::Receiver<bool>,
) {
    let table = Arc::new(Table::default());
    let mut tasks = tokio::task::JoinSet::new();
    let limit = app.config.max_connections.max(1);
    for number in 0u64.. {
        let accepted = tokio::select! {
            accepted = listener.accept() => accepted,
            _ = stop.changed() => break,
        };
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of descriptors or similar: wait instead of spinning.
                tracing::warn!("accept failed: {e}");
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
        };
        if !table.make_room(limit) {
            tracing::debug!(%peer, "every connection is busy: closed");
            continue;
        }
        let _ = stream.set_nodelay(true);
        let requests_in_progress = Arc::new(AtomicUsize::new(0));
        let body = Arc::new(BodyProgress::default());
        let (evict, kill) = (Arc::new(Notify::new()), Arc::new(Notify::new()));
        table.open.lock().unwrap().insert(
            number,
            Open {
                requests_in_progress: requests_in_progress.clone(),
                body: body.clone(),
                evict: evict.clone(),
                kill: kill.clone(),
                evicted: false,
            },
        );
        let service = {
            let router = router.clone();
            hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
                let (router, counter) = (router.clone(), requests_in_progress.clone());
                let progress = body.clone();
                counter.fetch_add(1, Ordering::SeqCst);
                if !request.body().is_end_stream() {
                    progress.begin();
                }
                let request = request.map(|inner| {
                    axum::body::Body::new(Counted {
                        inner,
                        progress: progress.clone(),
                    })
                });
                async move {
                    let response = router.oneshot(request).await;
                    progress.end();
                    counter.fetch_sub(1, Ordering::SeqCst);
                    response
                }
            })
        };
        let (app, table, mut stop) = (app.clone(), table.clone(), stop.clone());
        tasks.spawn(async move {
            app.connections.fetch_add(1, Ordering::Relaxed);
            let connection = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(app.config.header_timeout)
                .serve_connection(TokioIo::new(stream), service)
                .with_upgrades();
            tokio::pin!(connection);
            let result = tokio::select! {
                result = connection.as_mut() => result,
                _ = kill.notified() => Ok(()),
                _ = stop.changed() => {
                    connection.as_mut().graceful_shutdown();
                    tokio::select! {
                        result = connection.as_mut() => result,
                        _ = kill.notified() => Ok(()),
                    }
                }
                _ = evict.notified() => {
                    tracing::debug!(%peer, "idle connection evicted for a new one");
                    connection.as_mut().graceful_shutdown();
                    // A request that began after it was found idle (its
                    // headers were still arriving) gets a moment, not the
                    // body timeout: an evicted connection no longer counts
                    // against the limit, so it must not stay open.
                    tokio::select! {
                        result = connection.as_mut() => result,
                        _ = kill.notified() => Ok(()),
                        _ = tokio::time::sleep(EVICTED_GRACE) => Ok(()),
                    }
                }
            };
            if let Err(e) = result {
                tracing::debug!(%peer, "connection ended: {e}");
            }
            table.open.lock().unwrap().remove(&number);
            app.connections.fetch_sub(1, Ordering::Relaxed);
        });
        // Reap finished connection tasks as we go.
        while tasks.try_join_next().is_some() {}
    }
    while tasks.join_next().await.is_some() {}
}

/// `wanted` connections, lowered to fit the process's descriptor limit
/// (raised to its hard limit first) with room for files and the GPU.
pub fn connection_limit(wanted: usize) -> usize {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit and setrlimit read and write the struct passed.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) != 0 {
            return wanted;
        }
        if limit.rlim_cur < limit.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: limit.rlim_max,
                rlim_max: limit.rlim_max,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &raised) == 0 {
                limit = raised;
            }
        }
    }
    let room = (limit.rlim_cur as usize).saturating_sub(256).max(16);
    if wanted > room {
        tracing::warn!(
            wanted,
            room,
            "fewer connections than asked: the descriptor limit"
        );
    }
    wanted.min(room)
}
