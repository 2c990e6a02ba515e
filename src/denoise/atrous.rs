//! The built-in GPU denoiser (shaders/denoise/atrous.wgsl): five levels of an
//! edge-avoiding a-trous wavelet filter (steps 1, 2, 4, 8, 16 pixels), on
//! demodulated irradiance, with luminance weights scaled by the estimated
//! noise.
//!
//! Parameters (`AtrousSettings`, the defaults SVGF uses where it has them):
//! - `sigma_luminance` 4: luminance differences are measured in standard
//!   deviations of the filtered variance;
//! - `sigma_normal` 128: the exponent on the normals' cosine;
//! - `sigma_depth` 0.05: tolerated relative depth change per pixel of distance;
//! - `levels` 5.

use crate::film::FilmSnapshot;
use crate::gpu::GpuContext;
use crate::gpu::bindings::{bind_buffers, storage_entry, uniform_entry};
use crate::gpu::readback::read_buffers;
use crate::gpu::shaders::{ATROUS, compute_pipeline};
use crate::output::Image;
use anyhow::Result;
use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AtrousSettings {
    pub levels: u32,
    pub sigma_luminance: f32,
    pub sigma_normal: f32,
    pub sigma_depth: f32,
    /// false: the same cascade without edge-stopping (a blur, for comparison).
    pub edge_stopping: bool,
}

impl Default for AtrousSettings {
    fn default() -> Self {
        AtrousSettings {
            levels: 5,
            sigma_luminance: 4.0,
            sigma_normal: 128.0,
            sigma_depth: 0.05,
            edge_stopping: true,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    width: u32,
    height: u32,
    step: u32,
    edge_stopping: u32,
    sigma_luminance: f32,
    sigma_normal: f32,
    sigma_depth: f32,
    _pad: f32,
}

/// Albedo below this is treated as 1 for demodulation (black or missing).
const MIN_ALBEDO: f32 = 1e-3;

pub struct Atrous {
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl Atrous {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("atrous"),
                entries: &[
                    uniform_entry(0),
                    storage_entry(1, true),
                    storage_entry(2, true),
                    storage_entry(3, false),
                ],
            });
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("atrous"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline = compute_pipeline(&ctx.device, &ATROUS, &[], "atrous", &pipeline_layout)?;
        Ok(Atrous { layout, pipeline })
    }

    /// Denoises the snapshot's mean image (which must carry AOVs).
    pub fn run(
        &self,
        ctx: &GpuContext,
        film: &FilmSnapshot,
        settings: &AtrousSettings,
    ) -> Result<Image> {
        let (color, variance) = (film.mean(), film.variance_of_mean());
        let (albedo, normal, depth) = (film.albedo(), film.normal(), film.depth());
        self.run_images(ctx, &color, &variance, &albedo, &normal, &depth, settings)
    }

    /// Denoises `color` given its per-pixel variance and the guides.
    #[allow(clippy::too_many_arguments)]
    pub fn run_images(
        &self,
        ctx: &GpuContext,
        color: &Image,
        variance: &Image,
        albedo: &Image,
        normal: &Image,
        depth: &Image,
        settings: &AtrousSettings,
    ) -> Result<Image> {
        let (w, h) = (color.width, color.height);
        let lum = |c: [f32; 3]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
        let demod: Vec<[f32; 3]> = albedo
            .pixels
            .iter()
            .map(|a| a.map(|c| if c < MIN_ALBEDO { 1.0 } else { c }))
            .collect();
        let src: Vec<[f32; 4]> = (0..color.pixels.len())
            .map(|i| {
                let (c, a) = (color.pixels[i], demod[i]);
                let v = lum(variance.pixels[i]) / lum(a).max(MIN_ALBEDO).powi(2);
                [c[0] / a[0], c[1] / a[1], c[2] / a[2], v]
            })
            .collect();
        let guide: Vec<[f32; 4]> = (0..color.pixels.len())
            .flat_map(|i| {
                let (a, n) = (albedo.pixels[i], normal.pixels[i]);
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                let n = if len > 0.0 {
                    n.map(|c| c / len)
                } else {
                    [0.0; 3]
                };
                [
                    [a[0], a[1], a[2], depth.pixels[i][0]],
                    [n[0], n[1], n[2], 0.0],
                ]
            })
            .collect();
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let init = |label: &str, data: &[u8]| {
            ctx.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: data,
                    usage,
                })
        };
        let ping = init("atrous ping", bytemuck::cast_slice(&src));
        let pong = init("atrous pong", bytemuck::cast_slice(&src));
        let guide = init("atrous guide", bytemuck::cast_slice(&guide));
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let mut uniforms = Vec::new();
        for level in 0..settings.levels {
            let params = Params {
                width: w,
                height: h,
                step: 1 << level,
                edge_stopping: settings.edge_stopping as u32,
                sigma_luminance: settings.sigma_luminance,
                sigma_normal: settings.sigma_normal,
                sigma_depth: settings.sigma_depth,
                _pad: 0.0,
            };
            let uniform = ctx
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("atrous params"),
                    contents: bytemuck::bytes_of(&params),
                    usage: wgpu::BufferUsages::UNIFORM,
                });
            let (from, to) = if level % 2 == 0 {
                (&ping, &pong)
            } else {
                (&pong, &ping)
            };
            let group = bind_buffers(
                &ctx.device,
                "atrous",
                &self.layout,
                &[&uniform, from, &guide, to],
            );
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
            drop(pass);
            uniforms.push(uniform);
        }
        ctx.queue.submit([encoder.finish()]);
        let result = if settings.levels % 2 == 1 {
            &pong
        } else {
            &ping
        };
        let data = read_buffers(ctx, &[(result, (src.len() * 16) as u64)])?;
        let filtered: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(&data[0]);
        let pixels = filtered
            .iter()
            .zip(&demod)
            .map(|(f, a)| [f[0] * a[0], f[1] * a[1], f[2] * a[2]])
            .collect();
        Ok(Image::new(w, h, pixels))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader() {
        let wgsl = crate::gpu::reflect::Reflected::compose(&ATROUS, &[]);
        assert_eq!(
            wgsl.struct_layout(None, "AtrousParams"),
            crate::rust_layout!(Params {
                width,
                height,
                step,
                edge_stopping,
                sigma_luminance,
                sigma_normal,
                sigma_depth,
            })
        );
    }
}
