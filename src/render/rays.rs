//! Ray throughput by kind (shaders/bench/rays.wgsl): primary, diffuse and
//! occlusion rays traced in batches with nothing else around them, the
//! figure traversal papers and the 1 Gray/s target are stated in.
//! Each kind's batch is dispatched repeatedly in one submission and timed
//! by the wall clock around it (the repeats trace the same rays), after an
//! untimed submission of the same. Secondary rays are timed twice: one per
//! primary hit in the image's workgroups, and as a full batch of at least
//! one ray per pixel from the listed hits, since a scene that covers an
//! eighth of the image leaves the per-pixel batch too small to fill a GPU
//! (its figure is then the dispatch's tail, not the traversal's rate).

use crate::gpu::GpuContext;
use crate::gpu::bindings::{bind_buffers, storage_entry, uniform_entry};
use crate::gpu::readback::read_buffers;
use crate::gpu::scene::GpuScene;
use crate::gpu::shaders::{RAYS, ShaderDef, compute_pipeline};
use crate::integrator::KernelVariant;
use crate::layout::{self, GpuCamera, LayoutOptions};
use crate::scene::Scene;
use anyhow::Result;
use bytemuck::{Pod, Zeroable};
use serde::Serialize;
use std::time::{Duration, Instant};

/// `RayParams` in shaders/bench/rays.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct RayParams {
    camera: GpuCamera,
    width: u32,
    height: u32,
    seed: u32,
    hits: u32,
    rays: u32,
    _pad: [u32; 3],
}

#[derive(Clone, Debug, Serialize)]
pub struct RayThroughput {
    pub scene: String,
    /// The BVH traced: "wide" or "binary", with ", instanced" for two levels.
    pub bvh: String,
    pub triangles: usize,
    /// The BVH builds' time on this machine's CPU.
    pub bvh_build_ms: f64,
    pub width: u32,
    pub height: u32,
    /// Pixels whose primary ray hit: the per-pixel secondary batch's size.
    pub primary_hits: u64,
    /// The full secondary batch: a whole number of rays from each hit, at
    /// least one per pixel.
    pub batch_rays: u64,
    pub primary_grays_per_second: f64,
    pub diffuse_grays_per_second: f64,
    pub occlusion_grays_per_second: f64,
    pub diffuse_batch_grays_per_second: f64,
    pub occlusion_batch_grays_per_second: f64,
}

/// The width of `batched` in shaders/bench/rays.wgsl.
const BATCH_GROUP: u32 = 64;

/// Each kind is repeated until its batches take at least this long.
const MIN_TIMED: Duration = Duration::from_millis(250);

pub fn measure(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    options: &LayoutOptions,
    width: u32,
    height: u32,
) -> Result<RayThroughput> {
    let layout = layout::build_with(scene, options)?;
    let gpu_scene = GpuScene::upload(ctx, &layout)?;
    let defs = KernelVariant::of_layout(&layout).shader_defs();
    let occlusion_defs: Vec<ShaderDef> = defs
        .iter()
        .copied()
        .chain([ShaderDef::Flag("OCCLUSION")])
        .collect();
    let group_layout = ctx
        .device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("rays"),
            entries: &[
                uniform_entry(0),
                storage_entry(1, false),
                storage_entry(2, false),
                storage_entry(3, true),
                storage_entry(4, false),
            ],
        });
    let pipeline_layout = ctx
        .device
        .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("rays"),
            bind_group_layouts: &[Some(&ctx.layouts.scene), Some(&group_layout)],
            immediate_size: 0,
        });
    let pipeline = |defs: &[ShaderDef], entry: &str| {
        compute_pipeline(&ctx.device, &RAYS, defs, entry, &pipeline_layout)
    };
    let (primary, diffuse, occlusion) = (
        pipeline(&defs, "primary")?,
        pipeline(&defs, "secondary")?,
        pipeline(&occlusion_defs, "secondary")?,
    );
    let (diffuse_batch, occlusion_batch) = (
        pipeline(&defs, "batched")?,
        pipeline(&occlusion_defs, "batched")?,
    );
    let pixels = width as u64 * height as u64;
    let params = RayParams {
        camera: GpuCamera::new(&scene.camera, layout.origin, width as f64 / height as f64),
        width,
        height,
        seed: 1,
        hits: 0,
        rays: 0,
        _pad: [0; 3],
    };
    let storage = |label: &str, size: u64, usage: wgpu::BufferUsages| {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(4),
            usage: wgpu::BufferUsages::STORAGE | usage,
            mapped_at_creation: false,
        })
    };
    let copy_src = wgpu::BufferUsages::COPY_SRC;
    let copy_dst = wgpu::BufferUsages::COPY_DST;
    let uniform = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("ray params"),
        size: size_of::<RayParams>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | copy_dst,
        mapped_at_creation: false,
    });
    ctx.queue
        .write_buffer(&uniform, 0, bytemuck::bytes_of(&params));
    let surfaces = storage("primary surfaces", pixels * 32, copy_src);
    let results = storage("ray results", pixels * 4, copy_src);
    // The batch's buffers hold its most rays (fewer than two per pixel), so
    // that one bind group serves every kernel before the hits are known.
    let hit_pixels = storage("hit pixels", pixels * 4, copy_dst);
    let batch_results = storage("batch results", 2 * pixels * 4, copy_src);
    let group = bind_buffers(
        &ctx.device,
        "rays",
        &group_layout,
        &[&uniform, &surfaces, &results, &hit_pixels, &batch_results],
    );
    let image_groups = (width.div_ceil(8), height.div_ceil(8));
    let run =
        |pipeline: &wgpu::ComputePipeline, groups: (u32, u32), repeats: u32| -> Result<Duration> {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &gpu_scene.bind_group, &[]);
                pass.set_bind_group(1, &group, &[]);
                for _ in 0..repeats {
                    pass.dispatch_workgroups(groups.0, groups.1, 1);
                }
            }
            let start = Instant::now();
            ctx.queue.submit([encoder.finish()]);
            ctx.wait_idle()?;
            Ok(start.elapsed())
        };
    // Rays per second of one kind: a first batch (which also compiles and
    // warms the caches) sizes the repeats, which run once untimed so that
    // the GPU is at its clocks (on the H100 the first layout timed in a
    // process otherwise came out at a third of its speed).
    let grays = |pipeline: &wgpu::ComputePipeline, groups: (u32, u32), rays: u64| -> Result<f64> {
        let once = run(pipeline, groups, 1)?.max(Duration::from_micros(1));
        let repeats = (MIN_TIMED.as_secs_f64() / once.as_secs_f64())
            .ceil()
            .clamp(1.0, 1000.0) as u32;
        run(pipeline, groups, repeats)?;
        let timed = run(pipeline, groups, repeats)?;
        Ok(rays as f64 * repeats as f64 / timed.as_secs_f64() / 1e9)
    };
    let read_f32 = |buffer: &wgpu::Buffer, count: u64| -> Result<Vec<f32>> {
        let data = read_buffers(ctx, &[(buffer, count.max(1) * 4)])?;
        Ok(bytemuck::cast_slice(&data[0]).to_vec())
    };
    let primary_grays = grays(&primary, image_groups, pixels)?;
    let hits = hits_in_workgroup_order(&read_f32(&results, pixels)?, width, height);
    let primary_hits = hits.len() as u64;
    let rays_per_hit = pixels.div_ceil(primary_hits.max(1));
    let batch_rays = primary_hits * rays_per_hit;
    ctx.queue
        .write_buffer(&hit_pixels, 0, bytemuck::cast_slice(&hits));
    ctx.queue.write_buffer(
        &uniform,
        0,
        bytemuck::bytes_of(&RayParams {
            hits: primary_hits as u32,
            rays: batch_rays as u32,
            ..params
        }),
    );
    let batch_groups = batch_rays.div_ceil(BATCH_GROUP as u64);
    let row = batch_groups.clamp(1, ctx.limits.max_compute_workgroups_per_dimension as u64);
    let batch_groups = (row as u32, batch_groups.div_ceil(row) as u32);
    // Each kind per pixel, then as the full batch, whose first ray from
    // each hit must be the per-pixel kernel's: a batch that traced other
    // rays (or none) would make its figure meaningless.
    let secondary = |per_pixel: &wgpu::ComputePipeline,
                     batched: &wgpu::ComputePipeline,
                     kind: &str|
     -> Result<(f64, f64)> {
        let per_pixel_grays = grays(per_pixel, image_groups, primary_hits)?;
        let by_pixel = read_f32(&results, pixels)?;
        let batch_grays = grays(batched, batch_groups, batch_rays)?;
        let batch = read_f32(&batch_results, batch_rays)?;
        let differing = hits
            .iter()
            .zip(batch.iter().step_by(rays_per_hit as usize))
            .filter(|&(&pixel, &b)| !same_result(by_pixel[pixel as usize], b))
            .count();
        anyhow::ensure!(
            differing * 1000 <= hits.len(),
            "the batched {kind} rays differ from the per-pixel ones at {differing} of {primary_hits} hits"
        );
        Ok((per_pixel_grays, batch_grays))
    };
    let (diffuse_grays, diffuse_batch_grays) = secondary(&diffuse, &diffuse_batch, "diffuse")?;
    let (occlusion_grays, occlusion_batch_grays) =
        secondary(&occlusion, &occlusion_batch, "occlusion")?;
    Ok(RayThroughput {
        scene: name.to_string(),
        bvh: format!(
            "{}{}",
            if layout.nodes.is_wide() {
                "wide"
            } else {
                "binary"
            },
            if layout.instance_count > 0 {
                ", instanced"
            } else {
                ""
            }
        ),
        triangles: scene.triangle_count(),
        bvh_build_ms: layout.bvh_build_time.as_secs_f64() * 1e3,
        width,
        height,
        primary_hits,
        batch_rays,
        primary_grays_per_second: primary_grays,
        diffuse_grays_per_second: diffuse_grays,
        occlusion_grays_per_second: occlusion_grays,
        diffuse_batch_grays_per_second: diffuse_batch_grays,
        occlusion_batch_grays_per_second: occlusion_batch_grays,
    })
}

/// The pixels whose primary ray hit (its distance is finite), in the order
/// the image's 8x8 workgroups run them, so that the batch's neighbouring
/// invocations start from neighbouring surfaces as the per-pixel ones do.
fn hits_in_workgroup_order(hit_t: &[f32], width: u32, height: u32) -> Vec<u32> {
    let mut hits = Vec::new();
    for group_y in (0..height).step_by(8) {
        for group_x in (0..width).step_by(8) {
            for y in group_y..(group_y + 8).min(height) {
                for x in group_x..(group_x + 8).min(width) {
                    let pixel = y * width + x;
                    if hit_t[pixel as usize] < f32::MAX {
                        hits.push(pixel);
                    }
                }
            }
        }
    }
    hits
}

/// The same ray's result from two kernels: both miss, or both hit at a
/// distance equal to a few ulps (the two pipelines are compiled apart).
fn same_result(a: f32, b: f32) -> bool {
    a == b || (a < f32::MAX && b < f32::MAX && (a - b).abs() <= 1e-5 * a.abs().max(b.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hits_are_listed_by_workgroup_then_row() {
        // 10x9: the workgroups' columns 0-7 and 8-9, rows 0-7 and 8.
        let (width, height) = (10u32, 9u32);
        let mut hit_t = vec![f32::MAX; 90];
        for pixel in [0u32, 9, 17, 70, 88, 89, 8] {
            hit_t[pixel as usize] = 1.0;
        }
        assert_eq!(
            hits_in_workgroup_order(&hit_t, width, height),
            vec![0, 17, 70, 8, 9, 88, 89]
        );
    }

    #[test]
    fn params_match_the_shader() {
        let wgsl = crate::gpu::reflect::Reflected::compose(&RAYS, &[]);
        assert_eq!(
            wgsl.struct_layout(None, "RayParams"),
            crate::rust_layout!(RayParams {
                camera,
                width,
                height,
                seed,
                hits,
                rays,
            })
        );
        wgsl.assert_constants(None, &crate::rust_constants![BATCH_GROUP]);
    }
}
