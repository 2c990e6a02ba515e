//! Images decoded to RGBA8 and material slots' references to them
//! (UV set, KHR_texture_transform, wrap modes).

use super::document::read_uri;
use crate::scene::assets::Assets;
use crate::scene::budget::{self, Budget};
use crate::scene::{Texture, TextureRef, Warning, WarningKind, Wrap};
use anyhow::{Context, Result, bail};
use std::collections::HashMap;

fn wrap(mode: gltf::texture::WrappingMode) -> Wrap {
    match mode {
        gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
        gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
        gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
    }
}

/// KHR_texture_transform's parameters.
pub(super) struct UvTransform {
    pub(super) offset: [f32; 2],
    pub(super) rotation: f32,
    pub(super) scale: [f32; 2],
    pub(super) tex_coord: Option<u32>,
}

impl UvTransform {
    /// From the extension's JSON object, with its defaults for what it omits.
    pub(super) fn from_json(v: &serde_json::Value) -> Self {
        let pair = |key: &str, default: f32| {
            let get = |i: usize| {
                v.get(key)
                    .and_then(|a| a.get(i))
                    .and_then(|x| x.as_f64())
                    .map_or(default, |x| x as f32)
            };
            [get(0), get(1)]
        };
        UvTransform {
            offset: pair("offset", 0.0),
            rotation: v.get("rotation").and_then(|r| r.as_f64()).unwrap_or(0.0) as f32,
            scale: pair("scale", 1.0),
            tex_coord: v.get("texCoord").and_then(|t| t.as_u64()).map(|t| t as u32),
        }
    }
}

/// A slot's texture reference, with KHR_texture_transform as a 2x3 matrix
/// T * R * S.
pub(super) fn texture_ref(
    texture: &gltf::Texture,
    tex_coord: u32,
    transform: Option<UvTransform>,
) -> TextureRef {
    let sampler = texture.sampler();
    let mut r = TextureRef {
        texture: texture.index(),
        tex_coord,
        transform: TextureRef::IDENTITY,
        wrap: [wrap(sampler.wrap_s()), wrap(sampler.wrap_t())],
    };
    if let Some(t) = transform {
        let ([ox, oy], rot, [sx, sy]) = (t.offset, t.rotation, t.scale);
        let (c, s) = (rot.cos(), rot.sin());
        // uv' = T R S uv with R = [[cos, sin], [-sin, cos]] (row-major): the
        // extension's GLSL matrix read as rows, which is what its sample
        // model TextureTransformTest checks (the column reading turns the
        // arrow the opposite way).
        r.transform = [c * sx, s * sy, ox, -s * sx, c * sy, oy];
        if let Some(set) = t.tex_coord {
            r.tex_coord = set;
        }
    }
    r
}

/// Every texture's image decoded to RGBA8, in texture order. A texture's
/// image is its EXT_texture_webp source where it has one, else its core
/// `source`; a KHR_texture_basisu (KTX2) image is never decoded (the
/// extension is refused where required, and its fallback used where it is
/// optional). Images come from the GLB, data: URIs or files beside the
/// scene; each is decoded once, and only when a texture uses it.
pub(super) fn load_textures(
    document: &gltf::Document,
    buffers: &[Vec<u8>],
    assets: &dyn Assets,
    budget: &Budget,
    warnings: &mut Vec<Warning>,
) -> Result<Vec<Texture>> {
    let images: Vec<gltf::Image> = document.images().collect();
    let mut decoded: HashMap<usize, Texture> = HashMap::new();
    let mut basisu_fallbacks = Vec::new();
    let mut out = Vec::new();
    for t in document.textures() {
        let at = format!("textures[{}]", t.index());
        let webp = extension_source(&t, "EXT_texture_webp");
        if extension_source(&t, "KHR_texture_basisu").is_some() && webp.is_none() {
            basisu_fallbacks.push(t.index().to_string());
        }
        let index = match (webp, t.source()) {
            (Some(i), _) => i,
            (None, Some(image)) => image.index(),
            (None, None) => {
                bail!("{at}: no image caustic can decode (no `source`, no EXT_texture_webp source)")
            }
        };
        let image = images
            .get(index)
            .with_context(|| format!("{at}: no image {index}"))?;
        if let Some(texture) = decoded.get(&index) {
            out.push(texture.clone());
            continue;
        }
        let texture = decode(image, buffers, assets, budget)?;
        decoded.insert(index, texture.clone());
        out.push(texture);
    }
    if !basisu_fallbacks.is_empty() {
        warnings.push(Warning::new(
            WarningKind::UnsupportedExtension,
            format!(
                "KHR_texture_basisu: caustic does not decode KTX2 images; textures {} render their fallback image",
                basisu_fallbacks.join(", ")
            ),
        ));
    }
    Ok(out)
}

/// The image index an extension (EXT_texture_webp, KHR_texture_basisu)
/// gives a texture.
fn extension_source(texture: &gltf::Texture, extension: &str) -> Option<usize> {
    texture
        .extension_value(extension)
        .and_then(|e| e.get("source"))
        .and_then(|s| s.as_u64())
        .map(|s| s as usize)
}

fn decode(
    image: &gltf::Image,
    buffers: &[Vec<u8>],
    assets: &dyn Assets,
    budget: &Budget,
) -> Result<Texture> {
    let at = format!("images[{}]", image.index());
    let bytes = match image.source() {
        gltf::image::Source::View { view, .. } => {
            let buffer = buffers
                .get(view.buffer().index())
                .with_context(|| format!("{at}: missing buffer"))?;
            let end = view.offset() + view.length();
            buffer
                .get(view.offset()..end)
                .with_context(|| format!("{at}: buffer view out of range"))?
                .to_vec()
        }
        gltf::image::Source::Uri { uri, .. } => {
            read_uri(uri, assets).with_context(|| at.clone())?
        }
    };
    let (declared_w, declared_h) = budget::image_dimensions(&bytes)
        .with_context(|| format!("{at}: cannot read the image's header"))?;
    budget.take_image(&at, declared_w, declared_h, 4)?;
    let decoded = image::load_from_memory(&bytes)
        .with_context(|| format!("{at}: cannot decode the image"))?;
    let rgba = decoded.into_rgba8();
    let (width, height) = rgba.dimensions();
    let texels = rgba
        .chunks_exact(4)
        .map(|p| [p[0], p[1], p[2], p[3]])
        .collect();
    Ok(Texture {
        name: image.name().map_or_else(|| at.clone(), str::to_owned),
        width,
        height,
        texels: std::sync::Arc::new(texels),
    })
}
