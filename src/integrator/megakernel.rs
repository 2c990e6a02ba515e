//! The megakernel (shaders/integrator/megakernel.wgsl): one invocation per
//! pixel traces whole paths, all samples of the pass, in one dispatch.

use super::{Integrator, KernelVariant, Pass};
use crate::film::Film;
use crate::gpu::GpuContext;
use crate::gpu::scene::GpuScene;
use crate::gpu::shaders::{MEGAKERNEL, compute_pipeline};
use anyhow::Result;

/// Workgroup size of the `render` entry point (8 x 8 pixels).
const TILE: u32 = 8;

pub struct Megakernel {
    pipeline: wgpu::ComputePipeline,
}

impl Megakernel {
    pub fn new(ctx: &GpuContext, variant: KernelVariant) -> Result<Self> {
        let layout = ctx.layouts.pipeline_layout(&ctx.device, "megakernel", &[]);
        let pipeline = compute_pipeline(
            &ctx.device,
            &MEGAKERNEL,
            &variant.shader_defs(),
            "render",
            &layout,
        )?;
        Ok(Megakernel { pipeline })
    }
}

impl Integrator for Megakernel {
    fn encode_pass(
        &self,
        _queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        film: &Film,
        frame: &wgpu::BindGroup,
        pass: &Pass,
    ) {
        let mut cpass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("megakernel"),
            timestamp_writes: None,
        });
        cpass.set_pipeline(&self.pipeline);
        cpass.set_bind_group(0, &scene.bind_group, &[]);
        cpass.set_bind_group(1, &film.bind_group, &[]);
        cpass.set_bind_group(2, frame, &[]);
        cpass.dispatch_workgroups(film.width.div_ceil(TILE), pass.band_rows.div_ceil(TILE), 1);
    }
}
