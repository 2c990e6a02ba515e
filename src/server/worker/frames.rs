//! What viewers and the job's status see of a running job: its progress
//! and its image, read back, split into tiles and published.

use super::Active;
use crate::render::GpuContext;
use crate::server::convergence::ConvergencePoint;
use crate::server::frame::{Frame, FramePlanes};
use std::sync::Arc;
use std::time::Instant;

pub(super) fn update_progress(active: &Active) {
    let p = active.render.progress();
    let workers = active.render.workers();
    active.job.update(
        |i| {
            set_progress(
                i,
                &p,
                active.render.settings().width,
                active.render.settings().height,
            );
            i.workers = workers;
        },
        None,
    );
}

fn set_progress(
    info: &mut crate::server::jobs::JobInfo,
    p: &crate::render::Progress,
    width: u32,
    height: u32,
) {
    info.integrator = Some(p.integrator);
    info.adaptive = p.adaptive;
    info.spp_done = p.spp_done;
    info.spp_target = p.spp_target;
    info.elapsed_ms = p.elapsed.as_millis() as u64;
    let secs = p.elapsed.as_secs_f64();
    info.samples_per_second = if secs > 0.0 {
        p.spp_done as f64 * width as f64 * height as f64 / secs
    } else {
        0.0
    };
}

/// Reads the image back, marks the tiles that changed, and publishes it.
pub(super) fn publish(ctx: &GpuContext, active: &mut Active) -> anyhow::Result<()> {
    // The planes beside the estimate cost three more buffers' readback:
    // read when a viewer or the pixel endpoint wants them, and at the end
    // (the finished or cancelled frame is kept with them).
    let last = active.render.finished() || active.job.state().is_terminal();
    let (image, planes) = if active.job.wants_planes() || last {
        let snapshot = active.render.snapshot(ctx)?;
        let mean = snapshot.mean();
        let planes = FramePlanes::of(&snapshot, &mean);
        (mean, Some(planes))
    } else {
        (active.render.mean(ctx)?, None)
    };
    if let Some(i) = image
        .pixels
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        let (x, y) = (i as u32 % image.width, i as u32 / image.width);
        anyhow::bail!("the image is not finite at pixel ({x}, {y}): the film's sums overflowed");
    }
    active.seq += 1;
    let seq = active.seq;
    let tile = active.tile_size;
    let (tx, ty) = (image.width.div_ceil(tile), image.height.div_ceil(tile));
    let previous = active.last_image.as_ref();
    let mut versions = Vec::with_capacity((tx * ty) as usize);
    for t in 0..tx * ty {
        let (x0, y0) = ((t % tx) * tile, (t / tx) * tile);
        let changed = match previous {
            None => true,
            Some(prev) => (y0..(y0 + tile).min(image.height)).any(|y| {
                let row = (y * image.width) as usize;
                let (a, b) = (
                    row + x0 as usize,
                    row + (x0 + tile).min(image.width) as usize,
                );
                image.pixels[a..b] != prev.image.pixels[a..b]
            }),
        };
        versions.push(if changed {
            seq
        } else {
            previous.map_or(seq, |p| p.tile_versions[t as usize])
        });
    }
    let progress = active.render.progress();
    let camera_moves = active.job.info().camera_moves;
    let mut frame = Frame::new(image, progress.spp_done, tile, versions).of_camera(camera_moves);
    if let Some(planes) = planes {
        let point = ConvergencePoint {
            elapsed_ms: progress.elapsed.as_millis() as u64,
            spp: progress.spp_done,
            estimated_rel_mse: planes.estimated_rel_mse,
        };
        active.job.note_convergence(camera_moves, point, last);
        frame = frame.with_planes(planes);
    }
    let frame = Arc::new(frame);
    active.last_image = Some(frame.clone());
    active.last_publish = Some(Instant::now());
    let (w, h) = (
        active.render.settings().width,
        active.render.settings().height,
    );
    // The tiles first: the frame's update then reaches viewers with them,
    // even when it is the job's last (every tile stopped at one check).
    if let Some(tiles) = active.render.active_tiles() {
        active.job.publish_active_tiles(tiles);
    }
    let workers = active.render.workers();
    active.job.update(
        |i| {
            set_progress(i, &progress, w, h);
            i.workers = workers;
        },
        Some(frame),
    );
    Ok(())
}
