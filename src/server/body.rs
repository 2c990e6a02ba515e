//! Request bodies: every route that reads one names its size limit, the body
//! must arrive within `body_timeout`, and the bytes of bodies being read are
//! charged, as they arrive, to one memory budget. A client that trickles a
//! body holds only the bytes it sent and no parse permit (those are taken
//! after the body is in, api.rs), so slow clients cannot hold back the others.

use super::App;
use super::error::ApiError;
use axum::body::{Body, Bytes};
use axum::extract::Request;
use futures_util::StreamExt;
use std::sync::{Arc, Mutex};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// The largest body a route other than `POST /jobs` reads: a camera (PATCH)
/// is a few hundred bytes.
pub const SMALL_BODY_BYTES: usize = 64 << 10;

/// Memory for request bodies being read: `max_parsing` uploads of
/// `max_upload_bytes` (ServeConfig::upload_memory_bytes).
pub struct BodyBudget {
    bytes: Arc<Semaphore>,
    capacity: usize,
}

impl BodyBudget {
    pub fn new(capacity: usize) -> Self {
        // tokio's semaphore counts at most usize::MAX >> 3 permits.
        let capacity = capacity.clamp(1, usize::MAX >> 3);
        BodyBudget {
            bytes: Arc::new(Semaphore::new(capacity)),
            capacity,
        }
    }

    /// Bytes of the budget in use now (for /metrics).
    pub fn in_use(&self) -> usize {
        self.capacity - self.bytes.available_permits()
    }
}

/// The budget one body holds until it is dropped: what its bytes cost while
/// they (or what is parsed from them) are in memory.
#[derive(Clone, Default)]
pub struct Charge {
    held: Arc<Mutex<Option<OwnedSemaphorePermit>>>,
}

impl Charge {
    async fn take(&self, budget: &Arc<Semaphore>, capacity: usize, bytes: usize) {
        // One chunk never waits for more than the whole budget.
        let mut left = bytes.min(capacity);
        while left > 0 {
            let step = left.min(u32::MAX as usize);
            let permit = budget
                .clone()
                .acquire_many_owned(step as u32)
                .await
                .expect("the body budget is never closed");
            let mut held = self.held.lock().unwrap();
            match held.as_mut() {
                Some(p) => p.merge(permit),
                None => *held = Some(permit),
            }
            left -= step;
        }
    }
}

/// `request` with its body charged to the server's budget as it arrives
/// (a chunk waits while the budget is spent, which slows that client's
/// sending), and the charge that keeps the bytes counted.
pub fn metered(app: &App, request: Request) -> (Request, Charge) {
    let charge = Charge::default();
    let (budget, capacity) = (app.bodies.bytes.clone(), app.bodies.capacity);
    let meter = charge.clone();
    let (parts, body) = request.into_parts();
    let stream = body.into_data_stream().then(move |chunk| {
        let (budget, meter) = (budget.clone(), meter.clone());
        async move {
            let chunk = chunk?;
            meter.take(&budget, capacity, chunk.len()).await;
            Ok::<Bytes, axum::Error>(chunk)
        }
    });
    (
        Request::from_parts(parts, Body::from_stream(stream)),
        charge,
    )
}

/// Runs `reading` (which reads a metered body) within the server's body
/// timeout: a body that stops arriving is a 408.
pub async fn within_timeout<T>(
    app: &App,
    reading: impl Future<Output = Result<T, ApiError>>,
) -> Result<T, ApiError> {
    tokio::time::timeout(app.config.body_timeout, reading)
        .await
        .map_err(|_| {
            ApiError::timeout(format!(
                "the request body did not arrive within {} s",
                app.config.body_timeout.as_secs()
            ))
        })?
}

/// The whole body of `request`, at most `SMALL_BODY_BYTES` (413 beyond),
/// within the body timeout, charged to the budget while the returned charge
/// lives.
pub async fn read_small(app: &App, request: Request) -> Result<(Bytes, Charge), ApiError> {
    let (request, charge) = metered(app, request);
    let bytes = within_timeout(app, read_all(request.into_body(), SMALL_BODY_BYTES)).await?;
    Ok((bytes, charge))
}

/// The whole of `body`, at most `limit` bytes: 413 beyond, 400 if the
/// connection breaks.
pub async fn read_all(body: Body, limit: usize) -> Result<Bytes, ApiError> {
    axum::body::to_bytes(body, limit).await.map_err(|e| {
        let message = e.to_string();
        let mut source: Option<&(dyn std::error::Error + 'static)> = Some(&e);
        while let Some(err) = source {
            if err.to_string().contains("length limit exceeded") {
                return too_large(limit);
            }
            source = err.source();
        }
        ApiError::bad_request(format!("reading the request body: {message}"))
    })
}

/// The 413 of a body over `limit` bytes.
pub fn too_large(limit: usize) -> ApiError {
    if limit >= 1 << 20 {
        ApiError::too_large(format!("the upload exceeds {} MiB", limit >> 20))
    } else {
        ApiError::too_large(format!("the request body exceeds {} KiB", limit >> 10))
    }
}
