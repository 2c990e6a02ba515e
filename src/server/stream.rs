//! `GET /api/v1/jobs/{id}/stream`: the WebSocket of a job's progressive image.
//!
//! Text messages are JSON events (protocol.rs's `StreamEvent`: `progress`,
//! `state`, `checkpoint`, `error`; `progress` carries the image's estimated
//! relMSE while the frame has the film's planes); binary ones are tiles: a
//! u32 little-endian length N, N bytes of JSON header (`TileHeader`), then
//! the tile's PNG. A viewer gets every tile on connecting, then only tiles
//! that changed since its last copy. It always reads the newest frame (a
//! `watch` channel), so a slow viewer skips stale versions and never holds
//! up the renderer. A viewer may send `{"type":"view", "exposure",
//! "tonemap", "channel", "denoised", "statistics"}` (view.rs): every tile is then sent
//! again in that look, with `view` in the header counting the view
//! messages accepted so far (tiles of an older view can be told apart).
//! With `window` (bytes) a viewer asks for flow control: it acknowledges
//! the tile bytes it received (`{"type":"ack","bytes"}`) and the server
//! keeps at most `window` unacknowledged, so that a new view's tiles never
//! queue behind a socket's worth of old ones.
//! The same choice can be made in the URL (`?view=raw|denoised&exposure=
//! &tonemap=&channel=`): the socket of a finished job closes once its
//! tiles are sent, so a viewer of one reconnects to change its view.

use super::App;
use super::frame::FramePlanes;
use super::jobs::{Frame, Job, JobView};
use super::persist;
use super::protocol::{ActiveTilesEvent, Progress, StreamEvent, TileHeader};
use super::view::{ViewChoice, ViewerMessage};
use axum::extract::ws::{Message, WebSocket};
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// The largest message a viewer may send (its `view` and `ack` messages are
/// under 200 bytes).
pub const VIEWER_MESSAGE_BYTES: usize = 4 << 10;
/// The socket's read buffer per viewer.
pub const VIEWER_READ_BUFFER_BYTES: usize = 4 << 10;

pub async fn viewer(mut socket: WebSocket, job: Arc<Job>, app: Arc<App>, first: ViewChoice) {
    app.viewers.fetch_add(1, Ordering::Relaxed);
    let mut rx = job.subscribe();
    let mut sent = Sent::default();
    let mut choice = first;
    let mut planes = job.plane_interest(choice.needs_planes());
    // A finished job keeps its image in the result cache or on disk.
    let mut stored = None;
    loop {
        if let Some(next) = sent.pending_view.take() {
            if next.denoised != choice.denoised {
                stored = None;
            }
            choice = next;
            planes = job.plane_interest(choice.needs_planes());
            sent.new_view();
        }
        let view: Arc<JobView> = rx.borrow_and_update().clone();
        if view.frame.is_none() && stored.is_none() {
            stored = stored_frame(&app, &job, choice.denoised).await;
        }
        let stored_view = stored.as_ref().map(|(f, d)| (f, *d));
        // A frame of a newer camera than the one being sent makes the rest
        // of the older view's tiles worthless.
        let newer_view = || {
            let latest = rx.borrow().frame.as_ref().map(|f| f.camera_moves);
            let sending = view.frame.as_ref().map(|f| f.camera_moves);
            latest > sending
        };
        if send_view(
            &mut socket,
            &app,
            &view,
            stored_view,
            &choice,
            &mut sent,
            &newer_view,
        )
        .await
        .is_err()
        {
            break;
        }
        // A view message came (while tiles waited for acks, or below).
        if sent.pending_view.is_some() {
            continue;
        }
        if view.info.state.is_terminal() {
            let _ = tokio::time::timeout(
                app.config.viewer_send_timeout,
                socket.send(Message::Close(None)),
            )
            .await;
            break;
        }
        tokio::select! {
            changed = rx.changed() => if changed.is_err() { break },
            incoming = socket.recv() => match incoming {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(Message::Text(text))) => match ViewerMessage::parse(&text) {
                    Ok(ViewerMessage::View(next)) => sent.pending_view = Some(next),
                    Ok(ViewerMessage::Ack(bytes)) => sent.acknowledge(bytes),
                    Err(message) => {
                        let event = StreamEvent::Error { job: job.id().to_owned(), message };
                        if send_event(&mut socket, &app, &event).await.is_err() {
                            break;
                        }
                    }
                },
                Some(Ok(_)) => {}
            },
        }
    }
    drop(planes);
    app.viewers.fetch_sub(1, Ordering::Relaxed);
}

/// The finished image of `job` (its denoised one if asked and kept), from
/// the server's cache or decoded from disk into it.
pub async fn stored_frame(app: &Arc<App>, job: &Job, denoised: bool) -> Option<(Arc<Frame>, bool)> {
    let dir = job.result_dir.lock().unwrap().clone()?;
    let info = job.info();
    let tile = info.settings.tile_size();
    let app = app.clone();
    tokio::task::spawn_blocking(move || {
        let file = if denoised && dir.join(persist::DENOISED_EXR).exists() {
            persist::DENOISED_EXR
        } else {
            persist::EXR
        };
        let denoised = file == persist::DENOISED_EXR;
        let spp = if denoised {
            info.denoised_spp.unwrap_or(info.spp_done)
        } else {
            info.spp_done
        };
        app.results
            .get_or_load(&info.id, denoised, || {
                let image = crate::output::Image::read_exr(&dir.join(file)).ok()?;
                let mut frame = Frame::whole(image, spp, tile);
                let planes = dir.join(persist::PLANES_EXR);
                if !denoised && planes.exists() {
                    match FramePlanes::read_exr(&planes, &frame.image) {
                        Ok(p) => frame = frame.with_planes(p),
                        Err(e) => tracing::warn!("the job's planes are unusable: {e:#}"),
                    }
                }
                Some(Arc::new(frame))
            })
            .map(|frame| (frame, denoised))
    })
    .await
    .ok()
    .flatten()
}

/// What a viewer already has.
#[derive(Default)]
struct Sent {
    /// Per tile, the version sent, for raw and denoised frames separately.
    raw: Vec<u64>,
    denoised: Vec<u64>,
    state: Option<super::jobs::JobState>,
    checkpoint_spp: Option<u32>,
    /// View messages accepted so far.
    views: u64,
    /// The viewer was told its look needs planes this frame lacks.
    told_no_planes: bool,
    /// Tile bytes sent, and those the viewer acknowledged (flow control).
    tile_bytes: u64,
    acked_bytes: u64,
    /// A view message read while waiting for acks, for the main loop.
    pending_view: Option<ViewChoice>,
}

impl Sent {
    fn acknowledge(&mut self, bytes: u64) {
        self.acked_bytes = self.acked_bytes.max(bytes.min(self.tile_bytes));
    }

    fn versions(&mut self, denoised: bool) -> &mut Vec<u64> {
        if denoised {
            &mut self.denoised
        } else {
            &mut self.raw
        }
    }

    fn new_view(&mut self) {
        self.raw.clear();
        self.denoised.clear();
        self.views += 1;
        self.told_no_planes = false;
    }
}

async fn send_view(
    socket: &mut WebSocket,
    app: &App,
    view: &JobView,
    stored: Option<(&Arc<Frame>, bool)>,
    choice: &ViewChoice,
    sent: &mut Sent,
    newer_view: &(dyn Fn() -> bool + Sync),
) -> Result<(), axum::Error> {
    let info = &view.info;
    let progress = StreamEvent::Progress(Box::new(Progress {
        job: info.id.clone(),
        state: info.state,
        spp_done: info.spp_done,
        spp_target: info.spp_target,
        camera: info.camera.clone(),
        camera_moves: info.camera_moves,
        elapsed_ms: info.elapsed_ms,
        samples_per_second: info.samples_per_second,
        workers: info.workers.clone(),
        integrator: info.integrator,
        denoiser: info.denoiser.clone(),
        adaptive: info.adaptive,
        estimated_rel_mse: view
            .frame
            .as_ref()
            .and_then(|f| f.planes.as_ref())
            .map(|p| p.estimated_rel_mse),
        active_tiles: view.active_tiles.as_ref().map(|t| ActiveTilesEvent {
            tile: t.tile,
            tiles_x: t.tiles_x,
            tiles_y: t.tiles_y,
            bits: t.hex(),
        }),
    }));
    send_event(socket, app, &progress).await?;
    if let Some(d) = &view.denoised
        && sent.checkpoint_spp != Some(d.spp)
    {
        let event = StreamEvent::Checkpoint {
            job: info.id.clone(),
            spp: d.spp,
            denoiser: info.denoiser.clone(),
        };
        send_event(socket, app, &event).await?;
        sent.checkpoint_spp = Some(d.spp);
    }
    let (chosen, denoised) = match (&view.frame, stored) {
        (None, Some((frame, denoised))) => (Some(frame), denoised),
        _ if choice.denoised && view.denoised.is_some() => (view.denoised.as_ref(), true),
        _ => (view.frame.as_ref(), false),
    };
    if let Some(frame) = chosen {
        let look = choice.look;
        if look.needs_planes() && frame.planes.is_none() {
            // A running job publishes them at its next frame; a finished
            // one read back from disk has only its estimate.
            if view.frame.is_none() && !sent.told_no_planes {
                let event = StreamEvent::Error { job: info.id.clone(),
                    message: "this finished job's image was read back from disk without its planes (it was cancelled, or finished before planes were kept): its other channels and its error view are gone".into() };
                send_event(socket, app, &event).await?;
                sent.told_no_planes = true;
            }
        } else {
            let tiles = Tiles {
                job: &info.id,
                frame,
                denoised,
                choice,
            };
            send_tiles(socket, app, tiles, sent, newer_view).await?;
        }
    }
    if sent.state != Some(info.state) {
        let event = StreamEvent::State {
            job: info.id.clone(),
            state: info.state,
            error: info.error.clone(),
        };
        send_event(socket, app, &event).await?;
        if let Some(e) = &info.error {
            let event = StreamEvent::Error {
                job: info.id.clone(),
                message: e.clone(),
            };
            send_event(socket, app, &event).await?;
        }
        sent.state = Some(info.state);
    }
    Ok(())
}

/// What `send_tiles` sends from.
struct Tiles<'a> {
    job: &'a str,
    frame: &'a Arc<Frame>,
    denoised: bool,
    choice: &'a ViewChoice,
}

/// The tiles of `frame` newer than the viewer's copies, in its look:
/// encoded one by one on the blocking pool and sent as each is ready (the
/// first tile of a new view goes out without waiting for the rest), until
/// `newer_view` says a newer camera's frame is waiting.
async fn send_tiles(
    socket: &mut WebSocket,
    app: &App,
    tiles: Tiles<'_>,
    sent: &mut Sent,
    newer_view: &(dyn Fn() -> bool + Sync),
) -> Result<(), axum::Error> {
    let Tiles {
        job,
        frame,
        denoised,
        choice,
    } = tiles;
    let views = sent.views;
    let sent_versions = sent.versions(denoised);
    if sent_versions.len() != frame.tile_count() {
        *sent_versions = vec![0; frame.tile_count()];
    }
    let stale: Vec<usize> = (0..frame.tile_count())
        .filter(|&t| frame.tile_versions[t] > sent_versions[t])
        .collect();
    if stale.is_empty() {
        return Ok(());
    }
    let (tx, mut encoded) = tokio::sync::mpsc::channel::<(usize, Vec<u8>)>(4);
    let frame_for_encoding = frame.clone();
    let job_id = job.to_string();
    let look = choice.look;
    // PNG encoding happens there, never on the render thread; it stops at
    // its next tile once this side stops listening.
    tokio::task::spawn_blocking(move || {
        for t in stale {
            let Some(png) = frame_for_encoding.tile_png_in(t, &look) else {
                continue;
            };
            let message = tile_message(&job_id, &frame_for_encoding, t, denoised, views, &png);
            if tx.blocking_send((t, message)).is_err() {
                return;
            }
        }
    });
    while let Some((t, bytes)) = encoded.recv().await {
        if !within_window(socket, app, job, choice.window, sent).await? {
            break;
        }
        app.bytes_streamed
            .fetch_add(bytes.len() as u64, Ordering::Relaxed);
        sent.tile_bytes += bytes.len() as u64;
        send(socket, app, Message::Binary(bytes.into())).await?;
        sent.versions(denoised)[t] = frame.tile_versions[t];
        if newer_view() {
            break;
        }
    }
    Ok(())
}

/// Under flow control, waits until the viewer's acks leave room for
/// another tile (the socket's buffers then never hold more than `window`
/// of stale tiles ahead of a new view's). False when a view message came
/// meanwhile: the current tiles are of the old view.
async fn within_window(
    socket: &mut WebSocket,
    app: &App,
    job: &str,
    window: u64,
    sent: &mut Sent,
) -> Result<bool, axum::Error> {
    while window > 0 && sent.tile_bytes - sent.acked_bytes > window {
        let incoming = tokio::time::timeout(app.config.viewer_send_timeout, socket.recv())
            .await
            .map_err(|_| {
                tracing::info!("a viewer stopped acknowledging tiles: dropped");
                axum::Error::new(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "the viewer stopped acknowledging tiles",
                ))
            })?;
        match incoming {
            None | Some(Ok(Message::Close(_))) => {
                return Err(axum::Error::new(std::io::Error::new(
                    std::io::ErrorKind::ConnectionAborted,
                    "the viewer left",
                )));
            }
            Some(Err(e)) => return Err(e),
            Some(Ok(Message::Text(text))) => match ViewerMessage::parse(&text) {
                Ok(ViewerMessage::Ack(bytes)) => sent.acknowledge(bytes),
                Ok(ViewerMessage::View(next)) => {
                    sent.pending_view = Some(next);
                    return Ok(false);
                }
                Err(message) => {
                    let event = StreamEvent::Error {
                        job: job.to_owned(),
                        message,
                    };
                    send_event(socket, app, &event).await?;
                }
            },
            Some(Ok(_)) => {}
        }
    }
    Ok(true)
}

async fn send_event(
    socket: &mut WebSocket,
    app: &App,
    event: &StreamEvent,
) -> Result<(), axum::Error> {
    let text = event.to_text();
    app.bytes_streamed
        .fetch_add(text.len() as u64, Ordering::Relaxed);
    send(socket, app, Message::Text(text.into())).await
}

/// One send, given up (and the viewer with it) when it stalls: a viewer
/// that stops reading must not hold its connection and buffers forever.
async fn send(socket: &mut WebSocket, app: &App, message: Message) -> Result<(), axum::Error> {
    match tokio::time::timeout(app.config.viewer_send_timeout, socket.send(message)).await {
        Ok(sent) => sent,
        Err(_) => {
            tracing::info!("a viewer stopped reading: dropped");
            Err(axum::Error::new(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                "the viewer stopped reading",
            )))
        }
    }
}

/// A binary tile message: length-prefixed JSON header, then the PNG.
pub fn tile_message(
    job: &str,
    frame: &Frame,
    tile: usize,
    denoised: bool,
    view: u64,
    png: &[u8],
) -> Vec<u8> {
    let (x, y, w, h) = frame.tile_rect(tile);
    TileHeader {
        job: job.to_owned(),
        x,
        y,
        w,
        h,
        spp: frame.spp,
        seq: frame.tile_versions[tile],
        denoised,
        view,
        camera: frame.camera_moves,
    }
    .message(png)
}
