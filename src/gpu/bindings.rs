//! The bind group layouts every kernel shares, created once per device:
//! group 0 the scene (shaders/scene.wgsl), group 1 the film
//! (shaders/film/accumulate.wgsl), group 2 the per-pass uniform and the
//! active-pixel list of adaptive sampling.

pub const SCENE_BINDINGS: u32 = 12;
pub const FILM_BINDINGS: u32 = 4;
/// Storage buffers of every kernel's pipeline layout: the scene's, the
/// film's and the frame group's active-pixel list.
pub const SHARED_STORAGE_BUFFERS: u32 = SCENE_BINDINGS + FILM_BINDINGS + 1;

#[derive(Clone)]
pub struct BindGroupLayouts {
    pub scene: wgpu::BindGroupLayout,
    pub film: wgpu::BindGroupLayout,
    pub frame: wgpu::BindGroupLayout,
}

pub fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

pub fn uniform_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A bind group whose entries are whole buffers at bindings 0, 1, 2, ...
pub fn bind_buffers(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

impl BindGroupLayouts {
    pub fn new(device: &wgpu::Device) -> Self {
        let layout = |label: &str, entries: &[wgpu::BindGroupLayoutEntry]| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries,
            })
        };
        let scene: Vec<_> = (0..SCENE_BINDINGS)
            .map(|b| storage_entry(b, true))
            .collect();
        let film: Vec<_> = (0..FILM_BINDINGS)
            .map(|b| storage_entry(b, false))
            .collect();
        BindGroupLayouts {
            scene: layout("scene", &scene),
            film: layout("film", &film),
            frame: layout("frame", &[uniform_entry(0), storage_entry(1, true)]),
        }
    }

    /// The pipeline layout of a kernel that binds scene, film and frame, plus
    /// any extra groups after them.
    pub fn pipeline_layout(
        &self,
        device: &wgpu::Device,
        label: &str,
        extra: &[&wgpu::BindGroupLayout],
    ) -> wgpu::PipelineLayout {
        let mut groups: Vec<Option<&wgpu::BindGroupLayout>> =
            vec![Some(&self.scene), Some(&self.film), Some(&self.frame)];
        groups.extend(extra.iter().map(|l| Some(*l)));
        device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &groups,
            immediate_size: 0,
        })
    }
}
