//! The accept loop: hyper over tokio with the bounds `axum::serve` does not
//! offer.
//!
//! - At most `max_connections` connections are open, so descriptors are
//!   never exhausted. At the limit a new connection evicts the longest-open
//!   idle one (no request in progress: freshly opened, or kept alive between
//!   requests), as nginx reuses idle keep-alive connections; with none idle
//!   it is closed on arrival. So a flood of idle connections cannot keep
//!   `/healthz` from answering.
//! - A client must send a request's headers within `header_timeout`, which
//!   also closes idle keep-alive connections.
//!
//! Body reads are bounded in api.rs (`body_timeout`), WebSocket sends in
//! stream.rs.

use super::App;
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use tokio::net::TcpListener;
use tokio::sync::{Notify, watch};
use tower::ServiceExt;

/// One open connection, as the eviction sees it.
struct Open {
    requests_in_progress: Arc<AtomicUsize>,
    evict: Arc<Notify>,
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
    /// room, after evicting the oldest idle connection if needed.
    fn make_room(&self, limit: usize) -> bool {
        let mut open = self.open.lock().unwrap();
        let live = open.values().filter(|c| !c.evicted).count();
        if live < limit {
            return true;
        }
        let idle = open
            .values_mut()
            .find(|c| !c.evicted && c.requests_in_progress.load(Ordering::SeqCst) == 0);
        match idle {
            Some(c) => {
                c.evicted = true;
                c.evict.notify_one();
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
        let evict = Arc::new(Notify::new());
        table.open.lock().unwrap().insert(
            number,
            Open {
                requests_in_progress: requests_in_progress.clone(),
                evict: evict.clone(),
                evicted: false,
            },
        );
        let service = {
            let router = router.clone();
            hyper::service::service_fn(move |request: hyper::Request<hyper::body::Incoming>| {
                let (router, counter) = (router.clone(), requests_in_progress.clone());
                counter.fetch_add(1, Ordering::SeqCst);
                async move {
                    let response = router.oneshot(request.map(axum::body::Body::new)).await;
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
                _ = stop.changed() => {
                    connection.as_mut().graceful_shutdown();
                    connection.await
                }
                _ = evict.notified() => {
                    tracing::debug!(%peer, "idle connection evicted for a new one");
                    connection.as_mut().graceful_shutdown();
                    connection.await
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
