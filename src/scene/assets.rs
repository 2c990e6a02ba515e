//! Where a scene's external files (meshes, glTF buffers) come from. The CLI
//! reads them from the scene's folder; the server only from the parts the
//! client uploaded with the scene, so a posted scene can never make the
//! server read a path of its choosing.

use anyhow::{Result, bail};
use std::collections::HashMap;
use std::path::PathBuf;

pub trait Assets: Send + Sync {
    /// The bytes of `name`, a path relative to the scene file.
    fn read(&self, name: &str) -> Result<Vec<u8>>;
}

/// Files relative to a folder on disk (the scene file's).
pub struct Directory(pub PathBuf);

/// A folder inside another source: where a glTF file placed by a native
/// scene finds its external buffers and images.
pub struct Subfolder<'a> {
    pub parent: &'a dyn Assets,
    /// The folder, with its trailing `/` (empty for the parent's root).
    pub prefix: String,
}

impl Assets for Subfolder<'_> {
    fn read(&self, name: &str) -> Result<Vec<u8>> {
        self.parent
            .read(&format!("{}{}", self.prefix, confined_path(name)?))
    }
}

impl Assets for Directory {
    fn read(&self, name: &str) -> Result<Vec<u8>> {
        let path = self.0.join(confined_path(name)?);
        std::fs::read(&path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))
    }
}

/// A folder whose files may name others anywhere under a root above it
/// (`render --assets-root`: a student's `../scenes/...` in the layout of
/// their repository), refusing paths that climb out of the root.
pub struct Rooted {
    pub root: PathBuf,
    /// The scene's folder relative to the root, with its trailing `/`
    /// (empty for the root itself).
    pub folder: String,
}

impl Assets for Rooted {
    fn read(&self, name: &str) -> Result<Vec<u8>> {
        let within = confined_path(&format!("{}{name}", self.folder)).map_err(|_| {
            anyhow::anyhow!(
                "`{name}` points outside the assets root {}",
                self.root.display()
            )
        })?;
        let path = self.root.join(within);
        std::fs::read(&path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))
    }
}

/// Uploaded files by their relative name; nothing else exists. It notes
/// which were read, so the ones a scene never names can be reported.
#[derive(Default)]
pub struct Uploads(pub HashMap<String, Vec<u8>>, std::sync::Mutex<Vec<String>>);

impl Uploads {
    pub fn new(files: HashMap<String, Vec<u8>>) -> Self {
        Uploads(files, Default::default())
    }

    /// Two names that cannot both be files: one is a folder of the other
    /// (`a` and `a/b`).
    pub fn folder_clash(&self) -> Option<(&str, &str)> {
        let mut names: Vec<&str> = self.0.keys().map(String::as_str).collect();
        names.sort_unstable();
        // Sorted, a name's descendants follow it (`a`, `a/b`, `a0`): check
        // each name against every later one that shares its prefix.
        for (i, file) in names.iter().enumerate() {
            let inside = names[i + 1..]
                .iter()
                .take_while(|n| n.starts_with(file))
                .find(|n| n.as_bytes().get(file.len()) == Some(&b'/'));
            if let Some(inside) = inside {
                return Some((file, inside));
            }
        }
        None
    }

    /// The uploaded files nothing has read, sorted.
    pub fn unread(&self) -> Vec<String> {
        let read = self.1.lock().unwrap();
        let mut names: Vec<String> = self
            .0
            .keys()
            .filter(|k| !read.contains(k))
            .cloned()
            .collect();
        names.sort();
        names
    }
}

impl Assets for Uploads {
    fn read(&self, name: &str) -> Result<Vec<u8>> {
        let key = confined_path(name)?;
        match self.0.get(&key) {
            Some(bytes) => {
                self.1.lock().unwrap().push(key);
                Ok(bytes.clone())
            }
            None => bail!("`{name}` was not uploaded with the scene"),
        }
    }
}

/// `name` as a normalised relative path that stays inside the scene's folder:
/// no absolute paths, no `..` climbing out, no URL schemes, percent-escapes
/// decoded (glTF URIs are URI references).
pub fn confined_path(name: &str) -> Result<String> {
    let decoded = percent_decode(name)?;
    if decoded.is_empty() {
        bail!("empty file name");
    }
    if decoded.contains(':') || decoded.starts_with('/') || decoded.starts_with('\\') {
        bail!("`{name}`: only relative paths inside the scene's folder are allowed");
    }
    let mut parts: Vec<&str> = Vec::new();
    for part in decoded.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => {
                if parts.pop().is_none() {
                    bail!("`{name}` points outside the scene's folder");
                }
            }
            p if p.len() > MAX_NAME_BYTES => {
                bail!("`{name}`: a path component is over {MAX_NAME_BYTES} bytes")
            }
            p if p.contains('\0') => bail!("`{name}`: a file name cannot hold NUL"),
            p => parts.push(p),
        }
    }
    if parts.is_empty() {
        bail!("`{name}` names no file");
    }
    Ok(parts.join("/"))
}

/// The longest file name common file systems store (ext4, XFS, NTFS).
const MAX_NAME_BYTES: usize = 255;

fn percent_decode(s: &str) -> Result<String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = s
                .get(i + 1..i + 3)
                .and_then(|h| u8::from_str_radix(h, 16).ok());
            match hex {
                Some(b) => out.push(b),
                None => bail!("`{s}`: bad percent-escape"),
            }
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| anyhow::anyhow!("`{s}` is not UTF-8"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confined_paths_stay_inside_the_scene_folder() {
        assert_eq!(confined_path("a/b/../c.bin").unwrap(), "a/c.bin");
        assert_eq!(confined_path("./my%20mesh.obj").unwrap(), "my mesh.obj");
        for bad in [
            "../x.bin",
            "a/../../x",
            "/etc/passwd",
            "C:\\x",
            "http://h/x",
            "file:///x",
            "%2e%2e/x",
            "",
            "a/..",
            &format!("a/{}.bin", "x".repeat(252)),
            "a%00b",
        ] {
            assert!(confined_path(bad).is_err(), "{bad:?} accepted");
        }
        assert!(confined_path(&format!("a/{}.b", "x".repeat(251))).is_ok());
    }

    #[test]
    fn a_name_that_is_also_a_folder_clashes() {
        let named = |names: &[&str]| {
            Uploads::new(names.iter().map(|n| (n.to_string(), Vec::new())).collect())
        };
        assert_eq!(
            named(&["a", "a-b", "a/b"]).folder_clash(),
            Some(("a", "a/b"))
        );
        assert_eq!(
            named(&["x/a", "x/a/b/c"]).folder_clash(),
            Some(("x/a", "x/a/b/c"))
        );
        assert_eq!(named(&["a", "ab", "a.bin", "b/a"]).folder_clash(), None);
    }

    #[test]
    fn uploads_serve_only_what_was_uploaded() {
        let mut u = Uploads::default();
        u.0.insert("mesh.obj".into(), b"v 0 0 0".to_vec());
        assert!(u.read("./mesh.obj").is_ok());
        assert!(u.read("other.obj").is_err());
        assert!(u.read("../mesh.obj").is_err());
    }
}
