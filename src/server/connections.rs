//! The accept loop: hyper over tokio with the bounds `axum::serve` does not
//! offer. At most `max_connections` connections are open (more are closed
//! on arrival, so descriptors are never exhausted and `/healthz` keeps
//! answering); a client must send a request's headers within
//! `header_timeout`, which also closes idle keep-alive connections. Body
//! reads are bounded in api.rs (`body_timeout`), WebSocket sends in
//! stream.rs.

use super::App;
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::net::TcpListener;
use tokio::sync::watch;

pub async fn serve(
    listener: TcpListener,
    router: Router,
    app: Arc<App>,
    mut stop: watch::Receiver<bool>,
) {
    let limit = Arc::new(tokio::sync::Semaphore::new(
        app.config.max_connections.max(1),
    ));
    let mut open = tokio::task::JoinSet::new();
    loop {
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
        let Ok(permit) = limit.clone().try_acquire_owned() else {
            tracing::debug!(%peer, "connection limit reached: closed");
            drop(stream);
            continue;
        };
        let _ = stream.set_nodelay(true);
        let service = TowerToHyperService::new(router.clone());
        let (app, mut stop) = (app.clone(), stop.clone());
        let header_timeout = app.config.header_timeout;
        open.spawn(async move {
            app.connections.fetch_add(1, Ordering::Relaxed);
            let connection = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                .serve_connection(TokioIo::new(stream), service)
                .with_upgrades();
            tokio::pin!(connection);
            tokio::select! {
                result = connection.as_mut() => {
                    if let Err(e) = result {
                        tracing::debug!(%peer, "connection ended: {e}");
                    }
                }
                _ = stop.changed() => {
                    connection.as_mut().graceful_shutdown();
                    let _ = connection.await;
                }
            }
            app.connections.fetch_sub(1, Ordering::Relaxed);
            drop(permit);
        });
        // Reap finished connection tasks as we go.
        while open.try_join_next().is_some() {}
    }
    while open.join_next().await.is_some() {}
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
