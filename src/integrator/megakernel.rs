//! The megakernel (shaders/integrator/megakernel.wgsl): one invocation per
//! pixel traces whole paths, all samples of the pass, in one dispatch.

use super::{Integrator, KernelVariant, Pass, PassResources};
use crate::gpu::GpuContext;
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
        encoder: &mut wgpu::CommandEncoder,
        resources: &PassResources,
        pass: &Pass,
    ) {
        let mut cpass = resources.begin(encoder, "megakernel");
        cpass.set_pipeline(&self.pipeline);
        cpass.dispatch_workgroups(
            resources.film.width.div_ceil(TILE),
            pass.band_rows.div_ceil(TILE),
            1,
        );
    }
}
