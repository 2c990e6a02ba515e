//! Ray throughput by kind (shaders/bench/rays.wgsl): primary, diffuse and
//! occlusion rays traced in batches with nothing else around them, the
//! figure traversal papers and the 1 Gray/s target are stated in.
//! Each kind's batch is dispatched repeatedly in one submission and timed
//! by the wall clock around it (the repeats trace the same rays), after an
//! untimed submission of the same.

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
use wgpu::util::DeviceExt;

/// `RayParams` in shaders/bench/rays.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct RayParams {
    camera: GpuCamera,
    width: u32,
    height: u32,
    seed: u32,
    _pad: u32,
}

#[derive(Clone, Debug, Serialize)]
pub struct RayThroughput {
    pub scene: String,
    /// The BVH traced: "wide" or "binary", with ", instanced" for two levels.
    pub bvh: String,
    pub triangles: usize,
    pub width: u32,
    pub height: u32,
    /// Pixels whose primary ray hit: the diffuse and occlusion batch size.
    pub primary_hits: u64,
    pub primary_grays_per_second: f64,
    pub diffuse_grays_per_second: f64,
    pub occlusion_grays_per_second: f64,
}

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
    let pixels = width as u64 * height as u64;
    let params = RayParams {
        camera: GpuCamera::new(&scene.camera, layout.origin, width as f64 / height as f64),
        width,
        height,
        seed: 1,
        _pad: 0,
    };
    let uniform = ctx
        .device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("ray params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
    let storage = |label: &str, size: u64| {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    };
    let surfaces = storage("primary surfaces", pixels * 32);
    let results = storage("ray results", pixels * 4);
    let group = bind_buffers(
        &ctx.device,
        "rays",
        &group_layout,
        &[&uniform, &surfaces, &results],
    );
    let run = |pipeline: &wgpu::ComputePipeline, repeats: u32| -> Result<Duration> {
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &gpu_scene.bind_group, &[]);
            pass.set_bind_group(1, &group, &[]);
            for _ in 0..repeats {
                pass.dispatch_workgroups(width.div_ceil(8), height.div_ceil(8), 1);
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
    let grays = |pipeline: &wgpu::ComputePipeline, rays: u64| -> Result<f64> {
        let once = run(pipeline, 1)?.max(Duration::from_micros(1));
        let repeats = (MIN_TIMED.as_secs_f64() / once.as_secs_f64())
            .ceil()
            .clamp(1.0, 1000.0) as u32;
        run(pipeline, repeats)?;
        let timed = run(pipeline, repeats)?;
        Ok(rays as f64 * repeats as f64 / timed.as_secs_f64() / 1e9)
    };
    let primary_grays = grays(&primary, pixels)?;
    let data = read_buffers(ctx, &[(&results, pixels * 4)])?;
    let hit_t: &[f32] = bytemuck::cast_slice(&data[0]);
    let primary_hits = hit_t.iter().filter(|&&t| t < f32::MAX).count() as u64;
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
        width,
        height,
        primary_hits,
        primary_grays_per_second: primary_grays,
        diffuse_grays_per_second: grays(&diffuse, primary_hits)?,
        occlusion_grays_per_second: grays(&occlusion, primary_hits)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
            })
        );
    }
}
