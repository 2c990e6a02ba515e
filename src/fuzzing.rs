//! The entry points of the fuzz targets (`fuzz/`, docs/fuzzing.md): each
//! hands untrusted bytes to one parser the way the server does, within the
//! server's kind of memory budget. An error is a fine outcome; a panic, a
//! hang or an allocation past the fuzzer's limit is the bug looked for.
//! The loader's own guard turns panics into errors; fuzz builds abort on
//! panic, so the fuzzer still sees them. Each returns whether the input was
//! accepted (the seeds' test checks that they are).

use crate::scene::assets::Uploads;
use crate::scene::budget::Budget;
use crate::scene::{self, validate};

/// Texels a fuzzed scene may decode (as the server's budget, smaller).
const FUZZ_TEXEL_BYTES: u64 = 64 << 20;

fn budget() -> Budget {
    Budget::texels(FUZZ_TEXEL_BYTES)
}

/// caustic's native JSON scene.
pub fn native_json(bytes: &[u8]) -> bool {
    std::str::from_utf8(bytes).is_ok_and(|text| {
        scene::native::parse(text, &Uploads::default(), &budget())
            .is_ok_and(|scene| validate::check(&scene).is_ok())
    })
}

/// CIS 565 path-tracer JSON.
pub fn cis565_json(bytes: &[u8]) -> bool {
    serde_json::from_slice::<serde_json::Value>(bytes).is_ok_and(|root| {
        scene::cis565::parse(&root, &Uploads::default(), &budget())
            .is_ok_and(|scene| validate::check(&scene).is_ok())
    })
}

/// glTF JSON or GLB.
pub fn gltf(bytes: &[u8]) -> bool {
    scene::gltf::parse(bytes, &Uploads::default(), &budget())
        .is_ok_and(|scene| validate::check(&scene).is_ok())
}

pub fn obj(bytes: &[u8]) -> bool {
    scene::obj::load(bytes, "fuzz.obj", None, &|_| Ok(0)).is_ok()
}

pub fn ply(bytes: &[u8]) -> bool {
    scene::ply::load(bytes, "fuzz.ply").is_ok()
}

/// An environment map (Radiance HDR or OpenEXR), counted against the
/// budget from its header first, as the native loader does.
pub fn environment_map(bytes: &[u8]) -> bool {
    let Ok((width, height)) = scene::budget::image_dimensions(bytes) else {
        return false;
    };
    budget().take_image("map", width, height, 12).is_ok()
        && scene::EnvironmentMap::decode(bytes, "fuzz").is_ok()
}

/// A texture (PNG, JPEG) through the scene loader: a glTF whose one
/// material's base colour is the uploaded file.
pub fn texture(bytes: &[u8]) -> bool {
    const GLTF: &str = r#"{"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": []}],
        "images": [{"uri": "t.img"}], "textures": [{"source": 0}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]}"#;
    let mut files = Uploads::default();
    files.0.insert("t.img".into(), bytes.to_vec());
    scene::load_scene_within(GLTF.as_bytes(), &files, &budget())
        .is_ok_and(|(scene, _)| scene.textures.len() == 1)
}

/// A multipart/form-data submission body (boundary `fuzz`), read as the
/// API reads uploads.
pub fn multipart(bytes: &[u8]) -> bool {
    let request = axum::http::Request::builder()
        .method("POST")
        .header("content-type", "multipart/form-data; boundary=fuzz")
        .body(axum::body::Body::from(bytes.to_vec()))
        .expect("a valid request");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .build()
        .expect("a tokio runtime");
    runtime
        .block_on(crate::server::read_multipart(request, 1 << 20))
        .is_ok()
}

#[cfg(test)]
mod tests {
    /// A target's entry point: whether it accepted the input.
    type Target = fn(&[u8]) -> bool;

    /// Every target refuses the empty input and accepts its seeds in
    /// fuzz/seeds, except those named `bad_*`, which it refuses (the test
    /// command's smoke run drives the instrumented targets themselves).
    #[test]
    fn every_target_takes_its_seeds() {
        let seeds = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds");
        let targets: [(&str, Target); 9] = [
            ("native_json", super::native_json),
            ("cis565_json", super::cis565_json),
            ("gltf", super::gltf),
            ("obj", super::obj),
            ("ply", super::ply),
            ("hdr", super::environment_map),
            ("exr", super::environment_map),
            ("texture", super::texture),
            ("multipart", super::multipart),
        ];
        for (name, target) in targets {
            assert!(!target(b""), "{name} accepted nothing");
            let dir = seeds.join(name);
            let entries: Vec<_> = std::fs::read_dir(&dir)
                .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
                .map(|e| e.unwrap().path())
                .collect();
            assert!(!entries.is_empty(), "{name} has no seeds");
            for path in entries {
                let bad = path
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with("bad_");
                let accepted = target(&std::fs::read(&path).unwrap());
                assert_eq!(accepted, !bad, "{name}: {}", path.display());
            }
        }
    }

    /// Inputs the fuzzers found crashing a target (fuzz/regressions/NAME/):
    /// each is now refused with an error.
    #[test]
    fn the_crashes_found_by_fuzzing_are_refused() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
        let targets: [(&str, Target); 1] = [("gltf", super::gltf)];
        for (name, target) in targets {
            for entry in std::fs::read_dir(root.join(name)).unwrap() {
                let path = entry.unwrap().path();
                assert!(
                    !target(&std::fs::read(&path).unwrap()),
                    "{}",
                    path.display()
                );
            }
        }
    }
}
