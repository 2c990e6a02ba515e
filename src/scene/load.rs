//! Format detection and the one entry point every front end uses.

use super::assets::{Assets, Directory};
use super::budget::Budget;
use super::{Scene, cis565, gltf, native, validate};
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
    let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    load_scene_from_bytes(&bytes, &Directory(base)).with_context(|| format!("{}", path.display()))
}

/// A scene given as text, its files relative to `base_dir`.
pub fn load_scene_from_str(text: &str, base_dir: &Path) -> Result<(Scene, SceneFormat)> {
    load_scene_from_bytes(text.as_bytes(), &Directory(base_dir.to_path_buf()))
}

/// A scene file's bytes in any format, its external files from `assets`.
/// A loader that panics on malformed input (a third-party parser meeting
/// data it did not expect) yields an error, never a crash.
pub fn load_scene_from_bytes(bytes: &[u8], assets: &dyn Assets) -> Result<(Scene, SceneFormat)> {
    load_scene_within(bytes, assets, &Budget::unlimited())
}

/// As `load_scene_from_bytes`, refusing scenes that would decode more than
/// `budget` allows (the server's per-job limit).
pub fn load_scene_within(
    bytes: &[u8],
    assets: &dyn Assets,
    budget: &Budget,
) -> Result<(Scene, SceneFormat)> {
    let attempt = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        detect_and_load(bytes, assets, budget)
    }));
    match attempt {
        Ok(Ok((scene, format))) => {
            validate::check(&scene)?;
            Ok((scene, format))
        }
        Ok(Err(e)) => Err(e),
        Err(panic) => bail!("malformed scene file: {}", crate::panic_message(&*panic)),
    }
}

fn detect_and_load(
    bytes: &[u8],
    assets: &dyn Assets,
    budget: &Budget,
) -> Result<(Scene, SceneFormat)> {
    if bytes.starts_with(b"glTF") {
        return Ok((gltf::parse(bytes, assets, budget)?, SceneFormat::Gltf));
    }
    let text = std::str::from_utf8(bytes).context("not UTF-8 text, and not a GLB file")?;
    let root: serde_json::Value = serde_json::from_str(text).context("invalid JSON")?;
    if root
        .get("asset")
        .is_some_and(|a| a.get("version").is_some())
    {
        return Ok((gltf::parse(bytes, assets, budget)?, SceneFormat::Gltf));
    }
    if cis565::detect(&root) {
        return Ok((cis565::parse(&root)?, SceneFormat::Cis565));
    }
    if root.get("camera").is_some() && root.get("shapes").is_some() {
        return Ok((native::parse(text, assets, budget)?, SceneFormat::Native));
    }
    bail!(
        "unrecognised scene: expected caustic JSON (camera, shapes), CIS 565 JSON (Materials, Camera, Objects) or glTF"
    )
}
