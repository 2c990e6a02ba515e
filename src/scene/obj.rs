//! Wavefront OBJ meshes: `v`, `vn`, `f` (polygons fan-triangulated, negative
//! indices, `v`, `v/vt`, `v//vn`, `v/vt/vn`), and `usemtl` to split the file into
//! one mesh per material. Texture coordinates, `mtllib` and the rest are ignored
//! until textures land. Hand-written because `tobj` maps `usemtl` to materials
//! only through a .mtl library, while scenes here bind them by name.

use super::Mesh;
use super::validate::MAX_COORDINATE;
use anyhow::{Context, Result, bail};
use glam::DVec3;
use std::collections::HashMap;

/// Meshes of the file `name`, one per `usemtl` run, with their materials:
/// `fixed_material`, or else the scene material named by the `usemtl`.
pub fn load(
    bytes: &[u8],
    name: &str,
    fixed_material: Option<usize>,
    by_name: &dyn Fn(&str) -> Result<usize>,
) -> Result<Vec<(Mesh, usize)>> {
    let text = std::str::from_utf8(bytes).with_context(|| format!("{name}: not UTF-8 text"))?;
    parse(text, fixed_material, by_name).with_context(|| name.to_owned())
}

struct Builder {
    mesh: Mesh,
    material: usize,
    // (position index, normal index) -> vertex of this mesh.
    vertices: HashMap<(usize, Option<usize>), u32>,
}

pub fn parse(
    text: &str,
    fixed_material: Option<usize>,
    by_name: &dyn Fn(&str) -> Result<usize>,
) -> Result<Vec<(Mesh, usize)>> {
    let mut positions: Vec<DVec3> = Vec::new();
    let mut normals: Vec<DVec3> = Vec::new();
    let mut finished: Vec<(Mesh, usize)> = Vec::new();
    let mut current: Option<Builder> = None;
    let mut material = fixed_material;
    let new_builder = |material: usize| Builder {
        mesh: Mesh::default(),
        material,
        vertices: HashMap::new(),
    };

    for (number, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        let Some(keyword) = words.next() else {
            continue;
        };
        let at = || format!("line {}", number + 1);
        match keyword {
            "v" | "vn" => {
                let v: Vec<f64> = words
                    .take(3)
                    .map(|w| w.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("{}: bad number in `{line}`", at()))?;
                if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                    bail!("{}: `{keyword}` needs three finite numbers", at());
                }
                if v.iter().any(|x| x.abs() > MAX_COORDINATE) {
                    bail!(
                        "{}: `{keyword}` {v:?} is outside the renderable range of +-{MAX_COORDINATE:e}",
                        at()
                    );
                }
                let p = DVec3::new(v[0], v[1], v[2]);
                if keyword == "v" {
                    positions.push(p);
                } else {
                    normals.push(p);
                }
            }
            "usemtl" => {
                let name = words.collect::<Vec<_>>().join(" ");
                if fixed_material.is_none() {
                    let next = by_name(&name).with_context(at)?;
                    if material != Some(next) {
                        finished.extend(current.take().map(|b| (b.mesh, b.material)));
                    }
                    material = Some(next);
                }
            }
            "f" => {
                let material = material.with_context(|| {
                    format!(
                        "{}: face before any `usemtl`, and the mesh has no `material`",
                        at()
                    )
                })?;
                let builder = current.get_or_insert_with(|| new_builder(material));
                let mut corners = Vec::new();
                for word in words {
                    let mut parts = word.split('/');
                    let p = resolve(parts.next(), positions.len()).with_context(at)?;
                    let n = match parts.nth(1) {
                        Some("") | None => None,
                        some => Some(resolve(some, normals.len()).with_context(at)?),
                    };
                    let next_index = builder.mesh.positions.len() as u32;
                    let index = *builder.vertices.entry((p, n)).or_insert_with(|| {
                        builder.mesh.positions.push(positions[p]);
                        next_index
                    });
                    if let Some(n) = n {
                        let list = builder.mesh.normals.get_or_insert_with(Vec::new);
                        list.resize(builder.mesh.positions.len(), DVec3::ZERO);
                        list[index as usize] = normals[n];
                    }
                    corners.push(index);
                }
                if corners.len() < 3 {
                    bail!("{}: a face needs at least three vertices", at());
                }
                for i in 1..corners.len() - 1 {
                    builder
                        .mesh
                        .triangles
                        .push([corners[0], corners[i], corners[i + 1]]);
                }
            }
            _ => {}
        }
    }
    finished.extend(current.map(|b| (b.mesh, b.material)));
    for (mesh, _) in &mut finished {
        // Vertices without a normal in a mesh that has some: fall back to flat.
        if mesh
            .normals
            .as_ref()
            .is_some_and(|n| n.len() != mesh.positions.len() || n.contains(&DVec3::ZERO))
        {
            mesh.normals = None;
        }
    }
    if finished.is_empty() {
        bail!("no faces");
    }
    Ok(finished)
}

/// A 1-based (or negative, relative) OBJ index into a list of `len` items.
fn resolve(word: Option<&str>, len: usize) -> Result<usize> {
    let word = word.unwrap_or("");
    let i: i64 = word
        .parse()
        .with_context(|| format!("bad vertex index `{word}`"))?;
    let index = if i > 0 { i - 1 } else { len as i64 + i };
    if i == 0 || index < 0 || index >= len as i64 {
        bail!("vertex index {i} out of range (have {len})");
    }
    Ok(index as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn named(name: &str) -> Result<usize> {
        match name {
            "a" => Ok(0),
            "b" => Ok(1),
            _ => bail!("unknown material `{name}`"),
        }
    }

    #[test]
    fn splits_by_usemtl_and_triangulates_polygons() {
        let text =
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl a\nf 1 2 3 4\nusemtl b\nf -4 -3 -2\n";
        let meshes = parse(text, None, &named).unwrap();
        assert_eq!(meshes.len(), 2);
        assert_eq!(meshes[0].1, 0);
        assert_eq!(meshes[0].0.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(meshes[1].1, 1);
        assert_eq!(meshes[1].0.triangles.len(), 1);
    }

    #[test]
    fn reports_bad_indices_and_unknown_materials_with_line_numbers() {
        let err = parse("v 0 0 0\nusemtl a\nf 1 2 3\n", None, &named).unwrap_err();
        assert!(format!("{err:#}").contains("line 3"), "{err:#}");
        let err = parse("usemtl zz\n", None, &named).unwrap_err();
        assert!(format!("{err:#}").contains("zz"), "{err:#}");
    }
}
