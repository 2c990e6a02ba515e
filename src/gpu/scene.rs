//! The scene on the GPU: the buffers of shaders/scene.wgsl and their bind group.

use crate::gpu::GpuContext;
use crate::gpu::bindings::bind_buffers;
use crate::layout::SceneLayout;
use anyhow::Result;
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
        let parts = layout.storage_buffers();
        layout.check_binding(
            ctx.limits.max_storage_buffer_binding_size,
            &ctx.adapter_name(),
        )?;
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
