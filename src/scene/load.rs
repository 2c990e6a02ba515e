//! Format detection and the one entry point every front end uses.

use super::assets::{Assets, Directory};
use super::budget::Budget;
use super::{Scene, cis565, gltf, native, validate};
use anyhow::{Context, Result, bail};
use serde::de::IgnoredAny;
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
    // The top-level keys decide the format; nothing else is kept, so a large
    // native scene is not held as a JSON tree beside its typed parse.
    let probe: Probe = serde_json::from_str(text).context("invalid JSON")?;
    if probe.asset.is_some_and(|a| a.get("version").is_some()) {
        return Ok((gltf::parse(bytes, assets, budget)?, SceneFormat::Gltf));
    }
    if probe.materials_cis.is_some() && probe.camera_cis.is_some() && probe.objects.is_some() {
        let root: serde_json::Value = serde_json::from_str(text).context("invalid JSON")?;
        return Ok((cis565::parse(&root, assets, budget)?, SceneFormat::Cis565));
    }
    if probe.camera.is_some() && probe.shapes.is_some() {
        return Ok((native::parse(text, assets, budget)?, SceneFormat::Native));
    }
    bail!(
        "unrecognised scene: expected caustic JSON (camera, shapes), CIS 565 JSON (Materials, Camera, Objects) or glTF"
    )
}

/// The keys that tell the JSON formats apart (values skipped, not stored).
#[derive(serde::Deserialize)]
struct Probe {
    asset: Option<serde_json::Value>,
    camera: Option<IgnoredAny>,
    shapes: Option<IgnoredAny>,
    #[serde(rename = "Materials")]
    materials_cis: Option<IgnoredAny>,
    #[serde(rename = "Camera")]
    camera_cis: Option<IgnoredAny>,
    #[serde(rename = "Objects")]
    objects: Option<IgnoredAny>,
}
