//! The scene on the GPU: the buffers of shaders/scene.wgsl and their bind group.

use crate::gpu::GpuContext;
use crate::gpu::bindings::bind_buffers;
use crate::layout::SceneLayout;
use anyhow::{Result, bail};
use wgpu::util::DeviceExt;

pub struct GpuScene {
    pub bind_group: wgpu::BindGroup,
    pub light_count: u32,
    pub prim_count: usize,
    /// Bytes of all scene buffers.
    pub memory_bytes: u64,
    _buffers: Vec<wgpu::Buffer>,
}

impl GpuScene {
    pub fn upload(ctx: &GpuContext, layout: &SceneLayout) -> Result<Self> {
        let parts: [(&str, &[u8]); 12] = [
            ("BVH nodes", layout.nodes.bytes()),
            ("primitive geometry", bytemuck::cast_slice(&layout.geometry)),
            ("primitive info", bytemuck::cast_slice(&layout.info)),
            (
                "vertex attributes",
                bytemuck::cast_slice(&layout.attributes),
            ),
            ("materials", bytemuck::cast_slice(&layout.materials)),
            ("lights", lights_bytes(layout)),
            (
                "environment texels",
                bytemuck::cast_slice(&layout.env_texels),
            ),
            ("environment CDFs", bytemuck::cast_slice(&layout.env_cdf)),
            ("texture texels", bytemuck::cast_slice(&layout.texels)),
            ("texture slots", bytemuck::cast_slice(&layout.texture_slots)),
            (
                "punctual lights",
                bytemuck::cast_slice(&layout.punctual_lights),
            ),
            (
                "material layers",
                bytemuck::cast_slice(&layout.material_layers),
            ),
        ];
        let max = ctx.limits.max_storage_buffer_binding_size;
        for (name, bytes) in &parts {
            if bytes.len() as u64 > max {
                bail!(
                    "the scene's {name} take {} MiB, more than the {} MiB one storage binding of {} holds",
                    bytes.len() >> 20,
                    max >> 20,
                    ctx.adapter_name()
                );
            }
        }
        let buffers: Vec<wgpu::Buffer> = parts
            .iter()
            .map(|(name, bytes)| {
                ctx.device
                    .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some(name),
                        contents: bytes,
                        usage: wgpu::BufferUsages::STORAGE,
                    })
            })
            .collect();
        let refs: Vec<&wgpu::Buffer> = buffers.iter().collect();
        let bind_group = bind_buffers(&ctx.device, "scene", &ctx.layouts.scene, &refs);
        Ok(GpuScene {
            bind_group,
            light_count: layout.light_count(),
            prim_count: layout.prim_count(),
            memory_bytes: parts.iter().map(|(_, b)| b.len() as u64).sum(),
            _buffers: buffers,
        })
    }
}

/// The light table, padded to one entry when the scene has no lights
/// (wgpu rejects empty bindings; `light_count` stays 0).
fn lights_bytes(layout: &SceneLayout) -> &[u8] {
    const EMPTY: [crate::layout::GpuLight; 1] = [crate::layout::GpuLight { cdf: 1.0, prim: 0 }];
    if layout.lights.is_empty() {
        bytemuck::cast_slice(&EMPTY)
    } else {
        bytemuck::cast_slice(&layout.lights)
    }
}
