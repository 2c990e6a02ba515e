//! Format detection and the one entry point every front end uses.

use super::assets::{Assets, Directory, Rooted};
use super::budget::Budget;
use super::mesh_scene::{self, MeshFormat};
use super::{Scene, cis565, gltf, native, validate};
use anyhow::{Context, Result, bail};
use serde::de::IgnoredAny;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneFormat {
    Native,
    Cis565,
    Gltf,
    /// A bare OBJ or PLY mesh (src/scene/mesh_scene.rs).
    Mesh,
}

/// The formats, as an error that refuses a file lists them.
const READS: &str = "caustic reads native JSON scenes, CIS 565 JSON scenes, glTF 2.0 (.gltf, .glb) and OBJ or PLY meshes (as the scene, or placed in a native scene)";

/// Loads a scene file, detecting its format from the extension and content.
/// Errors name the file and the offending element.
pub fn load_scene(path: &Path) -> Result<(Scene, SceneFormat)> {
    let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    load_file(path, &Directory(base))
}

/// A scene file read, its format told by its extension and content, its
/// files from `assets`; errors name the file.
fn load_file(path: &Path, assets: &dyn Assets) -> Result<(Scene, SceneFormat)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    load_checked(&bytes, extension.as_deref(), assets, &Budget::unlimited())
        .with_context(|| format!("{}", path.display()))
}

/// As `load_scene`, its files allowed anywhere under `root` (a folder
/// above the scene's), never outside it.
pub fn load_scene_rooted(path: &Path, root: &Path) -> Result<(Scene, SceneFormat)> {
    let root = root
        .canonicalize()
        .with_context(|| format!("--assets-root {}", root.display()))?;
    let folder = path
        .canonicalize()
        .with_context(|| format!("cannot read {}", path.display()))?
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let Ok(inside) = folder.strip_prefix(&root) else {
        bail!(
            "{} is not inside --assets-root {}",
            path.display(),
            root.display()
        );
    };
    let mut folder = inside.to_string_lossy().replace('\\', "/");
    if !folder.is_empty() {
        folder.push('/');
    }
    load_file(path, &Rooted { root, folder })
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
    load_checked(bytes, None, assets, budget)
}

fn load_checked(
    bytes: &[u8],
    extension: Option<&str>,
    assets: &dyn Assets,
    budget: &Budget,
) -> Result<(Scene, SceneFormat)> {
    let attempt = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        detect_and_load(bytes, extension, assets, budget)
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

/// What a file is, from its extension where it has one, else its first bytes.
#[derive(Debug, PartialEq)]
enum Kind {
    Glb,
    Json,
    Mesh(MeshFormat),
    /// A format caustic does not read, by its usual name.
    Other(&'static str),
}

/// Extensions of scene formats users commonly try, and their names.
const OTHER_EXTENSIONS: &[(&str, &str)] = &[
    ("blend", "Blender (.blend)"),
    ("fbx", "FBX"),
    ("dae", "COLLADA (.dae)"),
    ("3ds", "3ds Max (.3ds)"),
    ("max", "3ds Max (.max)"),
    ("usd", "USD"),
    ("usda", "USD"),
    ("usdc", "USD"),
    ("usdz", "USDZ"),
    ("stl", "STL"),
    ("abc", "Alembic (.abc)"),
    ("x3d", "X3D"),
    ("3mf", "3MF"),
    ("pbrt", "pbrt"),
    ("xml", "XML (a Mitsuba scene?)"),
];

fn sniff(bytes: &[u8], extension: Option<&str>) -> Kind {
    match extension {
        Some("obj") => return Kind::Mesh(MeshFormat::Obj),
        Some("ply") => return Kind::Mesh(MeshFormat::Ply),
        Some("glb") => return Kind::Glb,
        Some(ext) => {
            if let Some((_, name)) = OTHER_EXTENSIONS.iter().find(|(e, _)| *e == ext) {
                return Kind::Other(name);
            }
        }
        None => {}
    }
    let starts = |prefix: &[u8]| bytes.starts_with(prefix);
    if starts(b"glTF") {
        return Kind::Glb;
    }
    if starts(b"ply\n") || starts(b"ply\r\n") {
        return Kind::Mesh(MeshFormat::Ply);
    }
    if starts(b"BLENDER") {
        return Kind::Other("Blender (.blend)");
    }
    if starts(b"Kaydara FBX Binary") || starts(b"; FBX") {
        return Kind::Other("FBX");
    }
    if starts(b"#usda") || starts(b"PXR-USDC") {
        return Kind::Other("USD");
    }
    if starts(b"PK\x03\x04") {
        return Kind::Other("a zip archive (USDZ or 3MF?)");
    }
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    match first {
        Some(l) if l.starts_with('{') => Kind::Json,
        Some(l) if l.starts_with("solid ") => Kind::Other("STL"),
        Some(l) if l.starts_with('<') => Kind::Other("XML (a Mitsuba or COLLADA scene?)"),
        Some(l) => {
            let keyword = l.split_whitespace().next().unwrap_or("");
            if OBJ_KEYWORDS.contains(&keyword) {
                Kind::Mesh(MeshFormat::Obj)
            } else {
                Kind::Json
            }
        }
        None => Kind::Json,
    }
}

/// The statements an OBJ file begins with.
const OBJ_KEYWORDS: &[&str] = &[
    "v", "vn", "vt", "f", "o", "g", "s", "mtllib", "usemtl", "l", "p",
];

fn detect_and_load(
    bytes: &[u8],
    extension: Option<&str>,
    assets: &dyn Assets,
    budget: &Budget,
) -> Result<(Scene, SceneFormat)> {
    match sniff(bytes, extension) {
        Kind::Glb => return Ok((gltf::parse(bytes, assets, budget)?, SceneFormat::Gltf)),
        Kind::Mesh(format) => return Ok((mesh_scene::parse(bytes, format)?, SceneFormat::Mesh)),
        Kind::Other(name) => bail!(
            "{name} files are not a scene caustic reads: {READS}; export glTF 2.0 from the program that made it (Blender: File > Export > glTF 2.0)"
        ),
        Kind::Json => {}
    }
    let text = std::str::from_utf8(bytes)
        .with_context(|| format!("not UTF-8 text, and not a GLB file: {READS}"))?;
    // The top-level keys decide the format; their values are skipped, so a
    // large native scene is not held as a JSON tree beside its typed parse.
    let keys: BTreeMap<String, IgnoredAny> = serde_json::from_str(text).map_err(|e| {
        if text.trim_start().starts_with('{') {
            anyhow::anyhow!("invalid JSON: {e}")
        } else {
            anyhow::anyhow!("not a scene caustic reads ({READS}): {e}")
        }
    })?;
    let has = |k: &str| keys.contains_key(k);
    if has("asset") {
        return Ok((gltf::parse(bytes, assets, budget)?, SceneFormat::Gltf));
    }
    if has("Materials") && has("Camera") && has("Objects") {
        let root: serde_json::Value = serde_json::from_str(text).context("invalid JSON")?;
        return Ok((cis565::parse(&root, assets, budget)?, SceneFormat::Cis565));
    }
    if has("camera") && has("shapes") {
        return Ok((native::parse(text, assets, budget)?, SceneFormat::Native));
    }
    bail!("{}", unrecognised(keys.keys().map(String::as_str)))
}

/// Top-level keys of each JSON format.
const NATIVE_KEYS: &[&str] = &[
    "camera",
    "render",
    "environment",
    "materials",
    "shapes",
    "lights",
];
const CIS565_KEYS: &[&str] = &["Materials", "Camera", "Objects"];

/// Why a JSON object is none of the formats: the keys it lacks, and what
/// each stranger key may have been meant to be.
fn unrecognised<'a>(keys: impl Iterator<Item = &'a str>) -> String {
    let keys: Vec<&str> = keys.collect();
    let known: Vec<&str> = NATIVE_KEYS.iter().chain(CIS565_KEYS).copied().collect();
    let strangers: Vec<String> = keys
        .iter()
        .filter(|k| !known.contains(k) && **k != "asset")
        .map(|k| format!("`{k}`{}", crate::suggest::did_you_mean(k, &known)))
        .collect();
    let mut why = String::from("unrecognised scene: ");
    if !strangers.is_empty() {
        why += &format!("unknown top-level key {}; ", strangers.join(", "));
    }
    let missing = |required: &[&str]| -> Vec<String> {
        required
            .iter()
            .filter(|r| !keys.contains(r))
            .map(|r| format!("`{r}`"))
            .collect()
    };
    if keys.iter().any(|k| NATIVE_KEYS.contains(k)) {
        why += &format!(
            "a caustic scene needs {} besides what it has",
            missing(&["camera", "shapes"]).join(" and ")
        );
    } else if keys.iter().any(|k| CIS565_KEYS.contains(k)) {
        why += &format!(
            "a CIS 565 scene needs {} besides what it has",
            missing(CIS565_KEYS).join(" and ")
        );
    } else {
        why += "expected caustic JSON (camera, shapes), CIS 565 JSON (Materials, Camera, Objects) or glTF (asset)";
    }
    why
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::WarningKind;

    #[test]
    fn formats_are_told_by_extension_then_content() {
        assert_eq!(sniff(b"{}", Some("obj")), Kind::Mesh(MeshFormat::Obj));
        assert_eq!(sniff(b"glTF\x02\0\0\0", None), Kind::Glb);
        assert_eq!(
            sniff(b"ply\nformat ascii 1.0\n", None),
            Kind::Mesh(MeshFormat::Ply)
        );
        assert_eq!(
            sniff(b"# Blender\nmtllib a.mtl\no Cube\nv 1 1 1\n", None),
            Kind::Mesh(MeshFormat::Obj)
        );
        assert_eq!(
            sniff(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", None),
            Kind::Mesh(MeshFormat::Obj)
        );
        assert_eq!(
            sniff(b"BLENDER-v300", None),
            Kind::Other("Blender (.blend)")
        );
        assert_eq!(sniff(b"Kaydara FBX Binary  \0", None), Kind::Other("FBX"));
        assert_eq!(sniff(b"anything", Some("fbx")), Kind::Other("FBX"));
        assert_eq!(sniff(b"  {\"camera\": 1}", None), Kind::Json);
        assert_eq!(sniff(b"solid cube\n", None), Kind::Other("STL"));
    }

    #[test]
    fn an_unknown_format_names_the_ones_read_and_the_way_there() {
        let e = load_scene_from_bytes(b"BLENDER-v300....", &Directory(".".into())).unwrap_err();
        let e = format!("{e:#}");
        assert!(e.contains("Blender (.blend) files are not a scene"), "{e}");
        assert!(e.contains("glTF 2.0") && e.contains("File > Export"), "{e}");
        let e = format!(
            "{:#}",
            load_scene_from_bytes(b"hello", &Directory(".".into())).unwrap_err()
        );
        assert!(e.starts_with("not a scene caustic reads"), "{e}");
        let e = format!(
            "{:#}",
            load_scene_from_bytes(b"{\"camera\": ", &Directory(".".into())).unwrap_err()
        );
        assert!(e.starts_with("invalid JSON"), "{e}");
    }

    #[test]
    fn a_misspelt_top_level_key_is_named_with_its_likely_meaning() {
        let why = unrecognised(["camra", "shapes", "materials"].into_iter());
        assert!(why.contains("`camra` (did you mean `camera`?)"), "{why}");
        assert!(why.contains("needs `camera`"), "{why}");
        let why = unrecognised(["Materials", "Objects", "Camara"].into_iter());
        assert!(why.contains("`Camara` (did you mean `Camera`?)"), "{why}");
        assert!(why.contains("CIS 565 scene needs `Camera`"), "{why}");
        let why = unrecognised(["foo"].into_iter());
        assert!(why.contains("unknown top-level key `foo`;"), "{why}");
        assert!(why.contains("expected caustic JSON"), "{why}");
    }

    #[test]
    fn a_bare_mesh_is_a_lit_framed_grey_scene() {
        let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n";
        let (scene, format) = load_scene_from_bytes(obj, &Directory(".".into())).unwrap();
        assert_eq!(format, SceneFormat::Mesh);
        assert_eq!(scene.materials.len(), 1);
        assert_eq!(scene.lighting, crate::scene::Lighting::Studio);
        assert!(scene.auto_camera.is_some());
        let kinds: Vec<_> = scene.warnings.iter().map(|w| w.kind).collect();
        for kind in [
            WarningKind::Skipped,
            WarningKind::DefaultLighting,
            WarningKind::DefaultCamera,
        ] {
            assert!(kinds.contains(&kind), "{:?}", scene.warnings);
        }
        let e = load_scene_from_bytes(b"v 0 0 0\n", &Directory(".".into())).unwrap_err();
        assert!(format!("{e:#}").contains("no faces"), "{e:#}");
    }
}
