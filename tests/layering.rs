//! The layering docs/ARCHITECTURE.md describes, checked on the sources:
//! scene -> layout -> gpu -> integrator -> render -> bench / server /
//! cluster / CLI. The layers above `render` reach the GPU, the integrators
//! and the layout through it, and the scene compiler uses no wgpu.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Lines of the sources under `roots` (files or folders) that contain one
/// of `forbidden`, outside `#[cfg(test)]` modules.
fn offending_lines(roots: &[&str], forbidden: &[&str]) -> Vec<String> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    for root in roots {
        let path = src.join(root);
        if path.is_dir() {
            rust_files(&path, &mut files);
        } else {
            files.push(path);
        }
    }
    let mut found = Vec::new();
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        // Test modules (last in a file) and test-only files may reach anywhere.
        let body = text.split("#[cfg(test)]\nmod tests {").next().unwrap();
        if file.file_name().is_some_and(|n| n == "tests.rs") {
            continue;
        }
        for (i, line) in body.lines().enumerate() {
            let code = line.trim_start();
            if !code.starts_with("//") && forbidden.iter().any(|f| code.contains(f)) {
                found.push(format!("{}:{}: {}", file.display(), i + 1, line.trim()));
            }
        }
    }
    found
}

#[test]
fn the_layers_above_render_go_through_it() {
    let found = offending_lines(
        &["server", "cluster", "bench", "main.rs"],
        &[
            "crate::gpu",
            "crate::integrator",
            "crate::layout",
            "caustic::gpu",
            "caustic::integrator",
            "caustic::layout",
        ],
    );
    assert!(found.is_empty(), "{}", found.join("\n"));
}

#[test]
fn the_scene_compiler_uses_no_gpu() {
    let found = offending_lines(
        &["layout", "bvh.rs", "scene"],
        &["wgpu::", "crate::gpu", "crate::integrator", "crate::render"],
    );
    assert!(found.is_empty(), "{}", found.join("\n"));
}

/// The scan sees imports: `render` itself reaches the GPU layer.
#[test]
fn the_scan_finds_an_import_where_there_is_one() {
    assert!(!offending_lines(&["render"], &["crate::gpu"]).is_empty());
}
