//! Textures: every image of the scene packed into one RGBA8 texel array
//! (halved until it fits the adapter's storage binding), and the slots
//! through which materials sample them.

use crate::scene::{Scene, Texture, TextureRef, Wrap};
use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// "No texture" in a material's texture slots.
pub const NO_TEXTURE: u32 = u32::MAX;

/// `TextureSlot` in shaders/texture.wgsl: one material slot's texture.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GpuTextureSlot {
    /// First texel (RGBA8 in one u32) of the image in the texel buffer.
    pub offset: u32,
    pub width: u32,
    pub height: u32,
    /// wrap_s | wrap_t << 2 | tex_coord << 4 | srgb << 5.
    pub flags: u32,
    /// Rows of the 2x3 UV transform; `row_u[3]` is the normal map's scale.
    pub row_u: [f32; 4],
    pub row_v: [f32; 4],
}

/// The texture slots of a scene's materials, as they are added.
pub(super) struct TextureSlots<'a> {
    textures: &'a PackedTextures,
    pub slots: Vec<GpuTextureSlot>,
}

impl<'a> TextureSlots<'a> {
    pub fn new(textures: &'a PackedTextures) -> Self {
        TextureSlots {
            textures,
            slots: Vec::new(),
        }
    }

    /// A slot sampling `texture` (NO_TEXTURE for none); `scale` is a normal
    /// map's strength.
    pub fn add(&mut self, texture: &Option<TextureRef>, srgb: bool, scale: f32) -> u32 {
        let Some(r) = texture else { return NO_TEXTURE };
        let (offset, width, height) = self.textures.placement[r.texture];
        let wrap = |w: Wrap| match w {
            Wrap::Repeat => 0,
            Wrap::Clamp => 1,
            Wrap::Mirror => 2,
        };
        let t = r.transform;
        self.slots.push(GpuTextureSlot {
            offset,
            width,
            height,
            flags: wrap(r.wrap[0])
                | wrap(r.wrap[1]) << 2
                | r.tex_coord.min(1) << 4
                | (srgb as u32) << 5,
            row_u: [t[0], t[1], t[2], scale],
            row_v: [t[3], t[4], t[5], 0.0],
        });
        self.slots.len() as u32 - 1
    }

    /// The slots, with one unused element when there are none (wgpu
    /// rejects empty buffers).
    pub fn finish(mut self) -> Vec<GpuTextureSlot> {
        if self.slots.is_empty() {
            self.slots.push(GpuTextureSlot::zeroed());
        }
        self.slots
    }
}

/// Every texture of a scene in one texel array.
pub(super) struct PackedTextures {
    pub texels: Vec<u32>,
    /// (first texel, width, height) of each scene texture.
    placement: Vec<(u32, u32, u32)>,
    /// Mean of each texture as sRGB-decoded RGB (for light power).
    pub mean_srgb: Vec<Vec3>,
    pub downscaled: Vec<String>,
}

/// All textures in one texel array (RGBA8 packed in u32, row-major), halving
/// the largest until the total fits `max_bytes`.
pub(super) fn pack(scene: &Scene, max_bytes: u64) -> PackedTextures {
    let mut images: Vec<Texture> = scene.textures.clone();
    let mut downscaled = Vec::new();
    let bytes = |imgs: &[Texture]| {
        imgs.iter()
            .map(|t| t.width as u64 * t.height as u64 * 4)
            .sum::<u64>()
    };
    while bytes(&images) > max_bytes {
        let Some(largest) = images
            .iter_mut()
            .max_by_key(|t| t.width as u64 * t.height as u64)
        else {
            break;
        };
        if largest.width <= 1 && largest.height <= 1 {
            break;
        }
        *largest = halve(largest);
        if !downscaled.contains(&largest.name) {
            downscaled.push(largest.name.clone());
        }
    }
    let mut texels = Vec::with_capacity((bytes(&images) / 4) as usize + 1);
    let mut placement = Vec::new();
    let mut mean_srgb = Vec::new();
    for t in &images {
        placement.push((texels.len() as u32, t.width, t.height));
        texels.extend(t.texels.iter().map(|p| u32::from_le_bytes(*p)));
        mean_srgb.push(t.mean_linear());
    }
    if texels.is_empty() {
        texels.push(0);
    }
    PackedTextures {
        texels,
        placement,
        mean_srgb,
        downscaled,
    }
}

/// A 2x box-filtered copy.
fn halve(t: &Texture) -> Texture {
    let (w, h) = ((t.width / 2).max(1), (t.height / 2).max(1));
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0u32; 4];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let sx = (2 * x + dx).min(t.width - 1);
                let sy = (2 * y + dy).min(t.height - 1);
                let p = t.texels[(sy * t.width + sx) as usize];
                for c in 0..4 {
                    acc[c] += p[c] as u32;
                }
            }
            out.push(acc.map(|a| ((a + 2) / 4) as u8));
        }
    }
    Texture {
        name: t.name.clone(),
        width: w,
        height: h,
        texels: std::sync::Arc::new(out),
    }
}
