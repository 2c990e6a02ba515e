//! Format detection and the one entry point every front end uses.

use super::{Scene, cis565, gltf, native};
use anyhow::{Context, Result, bail};
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneFormat {
    Native,
    Cis565,
    Gltf,
}

/// Loads a scene file, detecting its format from the extension and content.
/// Errors name the file and the offending element.
pub fn load_scene(path: &Path) -> Result<(Scene, SceneFormat)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    load_scene_from_bytes(&bytes, base).with_context(|| format!("{}", path.display()))
}

pub fn load_scene_from_str(text: &str, base_dir: &Path) -> Result<(Scene, SceneFormat)> {
    load_scene_from_bytes(text.as_bytes(), base_dir)
}

fn load_scene_from_bytes(bytes: &[u8], base_dir: &Path) -> Result<(Scene, SceneFormat)> {
    if bytes.starts_with(b"glTF") {
        return Ok((gltf::parse(bytes, base_dir)?, SceneFormat::Gltf));
    }
    let text = std::str::from_utf8(bytes).context("not UTF-8 text, and not a GLB file")?;
    let root: serde_json::Value = serde_json::from_str(text).context("invalid JSON")?;
    if root
        .get("asset")
        .is_some_and(|a| a.get("version").is_some())
    {
        return Ok((gltf::parse(bytes, base_dir)?, SceneFormat::Gltf));
    }
    if cis565::detect(&root) {
        return Ok((cis565::parse(&root)?, SceneFormat::Cis565));
    }
    if root.get("camera").is_some() && root.get("shapes").is_some() {
        return Ok((native::parse(text, base_dir)?, SceneFormat::Native));
    }
    bail!(
        "unrecognised scene: expected caustic JSON (camera, shapes), CIS 565 JSON (Materials, Camera, Objects) or glTF"
    )
}
