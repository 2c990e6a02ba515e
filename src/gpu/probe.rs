//! Test kernels (shaders/tests/sampling_probe.wgsl) that run the shaders'
//! sampling routines and return the raw samples, for the statistical tests.

use crate::gpu::GpuContext;
use crate::gpu::bindings::{storage_entry, uniform_entry};
use crate::gpu::readback::read_buffers;
use crate::gpu::scene::GpuScene;
use crate::gpu::shaders::{SAMPLING_PROBE, compute_pipeline};
use crate::layout::GpuEnvironment;
use crate::layout::GpuShadedMaterial;
use crate::scene::EnvironmentMap;
use anyhow::Result;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use wgpu::util::DeviceExt;

/// `ProbeParams` in the probe shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct ProbeParams {
    material: GpuShadedMaterial,
    wo: [f32; 3],
    count: u32,
    ng: [f32; 3],
    seed: u32,
    ns: [f32; 3],
    light_count: u32,
    environment: GpuEnvironment,
}

/// Where a BSDF is sampled: outgoing direction, geometric and shading normals.
#[derive(Clone, Copy, Debug)]
pub struct BsdfQuery {
    pub material: GpuShadedMaterial,
    pub wo: Vec3,
    pub ng: Vec3,
    pub ns: Vec3,
}

impl ProbeParams {
    /// `count` items with RNG `seed`; no BSDF query, no environment map.
    fn new(scene: &GpuScene, count: u32, seed: u32) -> Self {
        ProbeParams {
            material: GpuShadedMaterial::zeroed(),
            wo: [0.0; 3],
            count,
            ng: [0.0; 3],
            seed,
            ns: [0.0; 3],
            light_count: scene.light_count,
            environment: GpuEnvironment::zeroed(),
        }
    }

    fn with_query(self, q: &BsdfQuery) -> Self {
        ProbeParams {
            material: q.material,
            wo: q.wo.to_array(),
            ng: q.ng.to_array(),
            ns: q.ns.to_array(),
            ..self
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct BsdfProbeSample {
    pub wi: Vec3,
    pub pdf: f32,
    pub weight: Vec3,
    pub eta_scale: f32,
}

#[derive(Clone, Copy, Debug)]
pub struct LightProbeSample {
    pub p: Vec3,
    pub pdf_area: f32,
    pub n: Vec3,
}

pub struct Probe {
    layout: wgpu::BindGroupLayout,
    bsdf: wgpu::ComputePipeline,
    bsdf_eval: wgpu::ComputePipeline,
    lights: wgpu::ComputePipeline,
    environment: wgpu::ComputePipeline,
}

impl Probe {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("probe"),
                entries: &[uniform_entry(0), storage_entry(1, false)],
            });
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("probe"),
                bind_group_layouts: &[Some(&ctx.layouts.scene), Some(&layout)],
                immediate_size: 0,
            });
        // The probe samples every BSDF, the clear coat included.
        let bsdf = compute_pipeline(
            &ctx.device,
            &SAMPLING_PROBE,
            &[crate::gpu::shaders::ShaderDef::Flag("CLEARCOAT")],
            "probe_bsdf",
            &pipeline_layout,
        )?;
        let bsdf_eval = compute_pipeline(
            &ctx.device,
            &SAMPLING_PROBE,
            &[crate::gpu::shaders::ShaderDef::Flag("CLEARCOAT")],
            "probe_bsdf_eval",
            &pipeline_layout,
        )?;
        // Light samples with the emission textures and vertex colours read.
        let lights = compute_pipeline(
            &ctx.device,
            &SAMPLING_PROBE,
            &[crate::gpu::shaders::ShaderDef::Flag("VARYING_EMISSION")],
            "probe_lights",
            &pipeline_layout,
        )?;
        let environment = compute_pipeline(
            &ctx.device,
            &SAMPLING_PROBE,
            &[],
            "probe_environment",
            &pipeline_layout,
        )?;
        Ok(Probe {
            layout,
            bsdf,
            bsdf_eval,
            lights,
            environment,
        })
    }

    /// Runs `pipeline` over `params.count` items; `input` (two vec4 per item)
    /// initialises the output buffer.
    fn run(
        &self,
        ctx: &GpuContext,
        pipeline: &wgpu::ComputePipeline,
        scene: &GpuScene,
        params: ProbeParams,
        input: Option<&[[f32; 4]]>,
    ) -> Result<Vec<[f32; 4]>> {
        let uniform = ctx
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("probe params"),
                contents: bytemuck::bytes_of(&params),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        let size = params.count as u64 * 32;
        let out = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("probe out"),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if let Some(input) = input {
            ctx.queue.write_buffer(&out, 0, bytemuck::cast_slice(input));
        }
        let group = crate::gpu::bindings::bind_buffers(
            &ctx.device,
            "probe",
            &self.layout,
            &[&uniform, &out],
        );
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &scene.bind_group, &[]);
            pass.set_bind_group(1, &group, &[]);
            pass.dispatch_workgroups(params.count.div_ceil(64), 1, 1);
        }
        ctx.queue.submit([encoder.finish()]);
        let data = read_buffers(ctx, &[(&out, size)])?;
        Ok(bytemuck::pod_collect_to_vec(&data[0]))
    }

    /// `count` samples of `bsdf_sample(material, wo, ng, ns, ...)`.
    pub fn sample_bsdf(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        query: &BsdfQuery,
        count: u32,
        seed: u32,
    ) -> Result<Vec<BsdfProbeSample>> {
        let params = ProbeParams::new(scene, count, seed).with_query(query);
        let raw = self.run(ctx, &self.bsdf, scene, params, None)?;
        Ok(raw
            .chunks_exact(2)
            .map(|c| BsdfProbeSample {
                wi: Vec3::new(c[0][0], c[0][1], c[0][2]),
                pdf: c[0][3],
                weight: Vec3::new(c[1][0], c[1][1], c[1][2]),
                eta_scale: c[1][3],
            })
            .collect())
    }

    /// `bsdf_eval(material, wo, wi, ng, ns)` = (f * cos, pdf) for each `wi`.
    pub fn eval_bsdf(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        query: &BsdfQuery,
        directions: &[Vec3],
    ) -> Result<Vec<(Vec3, f32)>> {
        let params = ProbeParams::new(scene, directions.len() as u32, 0).with_query(query);
        let input: Vec<[f32; 4]> = directions
            .iter()
            .flat_map(|d| [d.extend(0.0).to_array(), [0.0; 4]])
            .collect();
        let raw = self.run(ctx, &self.bsdf_eval, scene, params, Some(&input))?;
        Ok(raw
            .chunks_exact(2)
            .map(|c| (Vec3::new(c[1][0], c[1][1], c[1][2]), c[1][3]))
            .collect())
    }

    /// `count` samples of the scene's environment map: (direction, pdf,
    /// radiance, environment_pdf(direction)).
    pub fn sample_environment(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        map: &EnvironmentMap,
        count: u32,
        seed: u32,
    ) -> Result<Vec<(Vec3, f32, Vec3, f32)>> {
        let params = ProbeParams {
            environment: GpuEnvironment::map(map, true),
            ..ProbeParams::new(scene, count, seed)
        };
        let raw = self.run(ctx, &self.environment, scene, params, None)?;
        Ok(raw
            .chunks_exact(2)
            .map(|c| {
                (
                    Vec3::new(c[0][0], c[0][1], c[0][2]),
                    c[0][3],
                    Vec3::new(c[1][0], c[1][1], c[1][2]),
                    c[1][3],
                )
            })
            .collect())
    }

    /// `count` samples of `pick` and `sample_area_light` over the scene's area lights.
    pub fn sample_lights(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        count: u32,
        seed: u32,
    ) -> Result<Vec<LightProbeSample>> {
        anyhow::ensure!(scene.light_count > 0, "the scene has no lights to sample");
        let params = ProbeParams::new(scene, count, seed);
        let raw = self.run(ctx, &self.lights, scene, params, None)?;
        Ok(raw
            .chunks_exact(2)
            .map(|c| LightProbeSample {
                p: Vec3::new(c[0][0], c[0][1], c[0][2]),
                pdf_area: c[0][3],
                n: Vec3::new(c[1][0], c[1][1], c[1][2]),
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader() {
        let wgsl = crate::gpu::reflect::Reflected::compose(&SAMPLING_PROBE, &[]);
        assert_eq!(
            wgsl.struct_layout(None, "ProbeParams"),
            crate::rust_layout!(ProbeParams {
                material,
                wo,
                count,
                ng,
                seed,
                ns,
                light_count,
                environment,
            })
        );
    }
}
