//! The document's containers: what the gltf crate would panic on, checked
//! first, and the buffers' bytes.

use crate::scene::assets::{Assets, confined_path};
use anyhow::{Context, Result, bail};
use base64::Engine;

/// Refuses accessors whose elements run past their buffer view, and views
/// past their buffer: the gltf crate's readers assert on them (found by
/// fuzzing, fuzz/regressions/gltf).
pub(super) fn check_accessor_bounds(document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<()> {
    let view_fits = |view: &gltf::buffer::View, at: &str| -> Result<()> {
        let held = buffers.get(view.buffer().index()).map_or(0, Vec::len);
        if view.offset().saturating_add(view.length()) > held {
            bail!(
                "{at}: bufferViews[{}] ends at byte {}, its buffer holds {held}",
                view.index(),
                view.offset().saturating_add(view.length())
            );
        }
        Ok(())
    };
    // Bytes `count` elements of `element` bytes take from `offset` at `stride`.
    let span = |offset: usize, count: usize, element: usize, stride: usize| {
        if count == 0 {
            offset
        } else {
            offset
                .saturating_add(stride.saturating_mul(count - 1))
                .saturating_add(element)
        }
    };
    for accessor in document.accessors() {
        let at = format!("accessors[{}]", accessor.index());
        let element = accessor.size();
        if let Some(view) = accessor.view() {
            view_fits(&view, &at)?;
            let stride = view.stride().unwrap_or(element);
            if stride < element {
                bail!("{at}: a byteStride of {stride} is shorter than its {element}-byte elements");
            }
            let end = span(accessor.offset(), accessor.count(), element, stride);
            if end > view.length() {
                bail!(
                    "{at}: {} elements need {end} bytes of bufferViews[{}], which has {}",
                    accessor.count(),
                    view.index(),
                    view.length()
                );
            }
        }
        if let Some(sparse) = accessor.sparse() {
            let (indices, values) = (sparse.indices(), sparse.values());
            let index_size = match indices.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            for (view, offset, size) in [
                (indices.view(), indices.offset(), index_size),
                (values.view(), values.offset(), element),
            ] {
                view_fits(&view, &at)?;
                let end = span(offset, sparse.count(), size, size);
                if end > view.length() {
                    bail!(
                        "{at}: its sparse part needs {end} bytes of bufferViews[{}], which has {}",
                        view.index(),
                        view.length()
                    );
                }
            }
        }
    }
    Ok(())
}

/// The bytes of every buffer: the GLB's binary chunk, `data:` URIs, or files
/// beside the scene (confined to its folder).
pub(super) fn load_buffers(
    document: &gltf::Document,
    mut blob: Option<Vec<u8>>,
    assets: &dyn Assets,
) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for buffer in document.buffers() {
        let at = format!("buffers[{}]", buffer.index());
        let data = match buffer.source() {
            // Filled by decoding the views compressed elsewhere.
            _ if super::meshopt::is_fallback(&buffer) => vec![0; buffer.length()],
            gltf::buffer::Source::Bin => blob
                .take()
                .with_context(|| format!("{at}: the GLB has no binary chunk"))?,
            gltf::buffer::Source::Uri(uri) => read_uri(uri, assets).with_context(|| at.clone())?,
        };
        if data.len() < buffer.length() {
            bail!(
                "{at}: holds {} bytes, the file declares {}",
                data.len(),
                buffer.length()
            );
        }
        out.push(data);
    }
    Ok(out)
}

/// Refuses a GLB whose header's total length is not the file's: a shorter
/// one would let chunks run past the declared end unnoticed.
pub(super) fn check_glb_length(bytes: &[u8]) -> Result<()> {
    let declared = bytes
        .get(8..12)
        .map(|b| u32::from_le_bytes(b.try_into().expect("four bytes")) as usize)
        .context("invalid glTF: the GLB header is shorter than 12 bytes")?;
    if declared != bytes.len() {
        bail!(
            "invalid glTF: the GLB header declares {declared} bytes, the file has {}",
            bytes.len()
        );
    }
    Ok(())
}

/// Refuses what the gltf crate would panic on instead of reporting (each
/// found by fuzzing, fuzz/regressions/gltf): a primitive whose POSITION
/// names an accessor the file does not have (its validation indexes it
/// unchecked), an image with neither `uri` nor `bufferView`, or with a
/// `bufferView` and no `mimeType` (`Image::source` unwraps them), and JSON
/// that is not strictly valid (invalid UTF-8 in a value the crate skips).
pub(super) fn check_what_validation_misses(bytes: &[u8]) -> Result<()> {
    let json = if bytes.starts_with(b"glTF") {
        let length = bytes
            .get(12..16)
            .map(|b| u32::from_le_bytes(b.try_into().expect("four bytes")) as usize)
            .context("invalid glTF: the GLB has no JSON chunk")?;
        bytes
            .get(20..20 + length)
            .context("invalid glTF: the JSON chunk runs past the file")?
    } else {
        bytes
    };
    // Strict JSON (UTF-8 everywhere): the gltf crate's parser skips what it
    // ignores unchecked, so a file it accepts could escape these checks.
    let root: serde_json::Value =
        serde_json::from_slice(json).map_err(|e| anyhow::anyhow!("invalid glTF: {e}"))?;
    let accessors = root
        .get("accessors")
        .and_then(|a| a.as_array())
        .map_or(0, Vec::len);
    let images = root.get("images").and_then(|m| m.as_array());
    for (i, image) in images.into_iter().flatten().enumerate() {
        let (uri, view) = (image.get("uri"), image.get("bufferView"));
        if uri.is_none() && view.is_none() {
            bail!("invalid glTF: images[{i}] has neither `uri` nor `bufferView`");
        }
        if view.is_some() && image.get("mimeType").is_none() {
            bail!("invalid glTF: images[{i}] has a `bufferView` and no `mimeType`");
        }
    }
    let meshes = root.get("meshes").and_then(|m| m.as_array());
    for (m, mesh) in meshes.into_iter().flatten().enumerate() {
        let primitives = mesh.get("primitives").and_then(|p| p.as_array());
        for (p, primitive) in primitives.into_iter().flatten().enumerate() {
            let position = primitive
                .get("attributes")
                .and_then(|a| a.get("POSITION"))
                .and_then(|i| i.as_u64());
            if let Some(i) = position
                && i as usize >= accessors
            {
                bail!(
                    "invalid glTF: meshes[{m}].primitives[{p}].attributes.POSITION names accessor {i}, the file has {accessors}"
                );
            }
        }
    }
    Ok(())
}

/// A glTF URI: an embedded base64 `data:` URI, or a relative file reference.
pub(super) fn read_uri(uri: &str, assets: &dyn Assets) -> Result<Vec<u8>> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, payload) = rest
            .split_once(";base64,")
            .context("only base64 data: URIs are supported")?;
        return base64::engine::general_purpose::STANDARD
            .decode(payload)
            .context("invalid base64 in a data: URI");
    }
    assets.read(&confined_path(uri)?)
}
