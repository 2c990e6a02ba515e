//! The glTF extensions caustic implements, and a file's `extensionsRequired`
//! checked against them. The gltf crate refuses a required extension outside
//! its own short list (EXT_mesh_gpu_instancing, say), even one caustic reads:
//! so the check is ours, on the JSON, and the extensions it accepts are taken
//! off the file's requirements before the crate validates the rest.

use anyhow::{Context, Result, bail};
use std::borrow::Cow;

/// Extensions whose meaning the loader honours (the rest are reported).
pub const SUPPORTED_EXTENSIONS: &[&str] = &[
    "KHR_texture_transform",
    "KHR_materials_specular",
    "KHR_materials_emissive_strength",
    "KHR_materials_ior",
    "KHR_materials_transmission",
    "KHR_materials_volume",
    "KHR_materials_clearcoat",
    "KHR_materials_variants",
    "EXT_mesh_gpu_instancing",
    "KHR_lights_punctual",
    "KHR_materials_unlit",
    "KHR_mesh_quantization",
    "EXT_meshopt_compression",
    "EXT_texture_webp",
];

/// The file (glTF JSON or GLB) with the implemented extensions taken off
/// `extensionsRequired`; an error naming every required extension caustic
/// does not implement. Files without requirements come back unchanged.
pub fn accept_requirements(bytes: &[u8]) -> Result<Cow<'_, [u8]>> {
    let glb = bytes.starts_with(b"glTF");
    let (json, rest) = if glb {
        let length = bytes
            .get(12..16)
            .map(|b| u32::from_le_bytes(b.try_into().expect("four bytes")) as usize)
            .context("invalid glTF: the GLB has no JSON chunk")?;
        let end = 20usize
            .checked_add(length)
            .context("invalid glTF: the JSON chunk runs past the file")?;
        let json = bytes
            .get(20..end)
            .context("invalid glTF: the JSON chunk runs past the file")?;
        (json, &bytes[end..])
    } else {
        (bytes, &[][..])
    };
    let mut root: serde_json::Value =
        serde_json::from_slice(json).map_err(|e| anyhow::anyhow!("invalid glTF: {e}"))?;
    let Some(required) = root.get("extensionsRequired") else {
        return Ok(Cow::Borrowed(bytes));
    };
    let required = required
        .as_array()
        .context("invalid glTF: `extensionsRequired` is not an array")?;
    let mut missing = Vec::new();
    for ext in required {
        let name = ext
            .as_str()
            .context("invalid glTF: `extensionsRequired` holds a non-string")?;
        if !SUPPORTED_EXTENSIONS.contains(&name) {
            missing.push(name.to_string());
        }
    }
    if !missing.is_empty() {
        bail!(
            "the file requires glTF extensions caustic does not implement: {}",
            missing.join(", ")
        );
    }
    root.as_object_mut()
        .context("invalid glTF: the root is not an object")?
        .remove("extensionsRequired");
    let mut json = serde_json::to_vec(&root).expect("a JSON value serialises");
    if !glb {
        return Ok(Cow::Owned(json));
    }
    // A GLB's chunks are 4-byte aligned; JSON pads with spaces.
    json.resize(json.len().next_multiple_of(4), b' ');
    let total = 12 + 8 + json.len() + rest.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&bytes[..8]);
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(rest);
    Ok(Cow::Owned(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
        let mut json = json.to_vec();
        json.resize(json.len().next_multiple_of(4), b' ');
        let total = 12 + 8 + json.len() + 8 + bin.len();
        let mut out = b"glTF".to_vec();
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&json);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(bin);
        out
    }

    #[test]
    fn implemented_requirements_are_accepted_and_taken_off() {
        let json = br#"{"asset": {"version": "2.0"}, "extensionsUsed": ["EXT_mesh_gpu_instancing"], "extensionsRequired": ["EXT_mesh_gpu_instancing", "KHR_materials_volume"]}"#;
        let out = accept_requirements(json).unwrap();
        let root: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert!(root.get("extensionsRequired").is_none());
        assert_eq!(root["extensionsUsed"][0], "EXT_mesh_gpu_instancing");
        // In a GLB, the binary chunk and the header's length follow.
        let file = glb(json, &[1, 2, 3, 4]);
        let out = accept_requirements(&file).unwrap();
        let total = u32::from_le_bytes(out[8..12].try_into().unwrap()) as usize;
        assert_eq!(total, out.len());
        let json_len = u32::from_le_bytes(out[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        let root: serde_json::Value = serde_json::from_slice(&out[20..20 + json_len]).unwrap();
        assert!(root.get("extensionsRequired").is_none());
        assert_eq!(&out[out.len() - 4..], &[1, 2, 3, 4]);
    }

    #[test]
    fn other_requirements_are_refused_by_name() {
        let json = br#"{"asset": {"version": "2.0"}, "extensionsRequired": ["KHR_draco_mesh_compression", "KHR_materials_ior", "EXT_other"]}"#;
        let e = accept_requirements(json).unwrap_err().to_string();
        assert!(
            e.contains("KHR_draco_mesh_compression, EXT_other") && !e.contains("KHR_materials_ior"),
            "{e}"
        );
        let plain = br#"{"asset": {"version": "2.0"}}"#;
        assert!(matches!(
            accept_requirements(plain).unwrap(),
            Cow::Borrowed(_)
        ));
    }
}
