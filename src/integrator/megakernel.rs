//! The megakernel (shaders/integrator/megakernel.wgsl): one invocation per
//! pixel traces whole paths, all samples of the pass, in one dispatch.

use super::{Integrator, IntegratorSetup, Pass, PassResources};
use crate::gpu::GpuContext;
use crate::gpu::shaders::{MEGAKERNEL, PipelineKey, ShaderDef, compute_pipeline};
use anyhow::Result;

pub struct Megakernel {
    pipeline: wgpu::ComputePipeline,
    /// Pixels per workgroup (width, height).
    tile: [u32; 2],
}

impl Megakernel {
    pub fn new(ctx: &GpuContext, setup: &IntegratorSetup) -> Result<Self> {
        let tile = setup.tuning.megakernel_tile;
        anyhow::ensure!(
            tile[0] > 0
                && tile[1] > 0
                && tile[0] * tile[1] <= ctx.limits.max_compute_invocations_per_workgroup,
            "megakernel tile {}x{} exceeds the adapter's {} invocations per workgroup",
            tile[0],
            tile[1],
            ctx.limits.max_compute_invocations_per_workgroup
        );
        let mut defs = setup.variant.shader_defs();
        defs.extend([
            ShaderDef::UInt("TILE_WIDTH", tile[0]),
            ShaderDef::UInt("TILE_HEIGHT", tile[1]),
        ]);
        let key = PipelineKey::new(&MEGAKERNEL, &defs, "render", "megakernel");
        let pipeline = ctx.pipelines.get_or_create(key, || {
            let layout = ctx.layouts.pipeline_layout(&ctx.device, "megakernel", &[]);
            compute_pipeline(&ctx.device, &MEGAKERNEL, &defs, "render", &layout)
        })?;
        Ok(Megakernel { pipeline, tile })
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
            resources.film.width.div_ceil(self.tile[0]),
            pass.band_rows.div_ceil(self.tile[1]),
            1,
        );
    }
}
