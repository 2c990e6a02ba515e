//! PLY meshes (ASCII and binary) through `ply-rs-bw`: vertex x, y, z (and nx,
//! ny, nz when present) and faces from `vertex_indices` (or `vertex_index`),
//! fan-triangulated.

use super::Mesh;
use super::validate::MAX_COORDINATE;
use anyhow::{Context, Result, bail};
use glam::DVec3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

/// The mesh of the PLY file `name` with contents `bytes`.
pub fn load(bytes: &[u8], name: &str) -> Result<Mesh> {
    check_counts(bytes).with_context(|| format!("{name}: invalid PLY"))?;
    let mut reader = std::io::Cursor::new(bytes);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .with_context(|| format!("{name}: invalid PLY"))?;
    parse(&ply.payload).with_context(|| name.to_owned())
}

/// The header's element counts against the file's size before the parser
/// allocates for them: every entry of an element with properties takes at
/// least a byte, and an element without properties would be a loop of
/// empty entries (a header claiming a billion of them ran out of memory).
fn check_counts(bytes: &[u8]) -> Result<()> {
    let header =
        Parser::<DefaultElement>::new().read_ply_header(&mut std::io::Cursor::new(bytes))?;
    for (element, def) in &header.elements {
        if def.count > 0 && def.properties.is_empty() {
            bail!(
                "element `{element}` has {} entries but no properties",
                def.count
            );
        }
        if def.count > bytes.len() {
            bail!(
                "element `{element}` claims {} entries, more than the file's {} bytes can hold",
                def.count,
                bytes.len()
            );
        }
    }
    Ok(())
}

fn scalar(e: &DefaultElement, key: &str) -> Option<f64> {
    Some(match e.get(key)? {
        Property::Float(v) => *v as f64,
        Property::Double(v) => *v,
        Property::Char(v) => *v as f64,
        Property::UChar(v) => *v as f64,
        Property::Short(v) => *v as f64,
        Property::UShort(v) => *v as f64,
        Property::Int(v) => *v as f64,
        Property::UInt(v) => *v as f64,
        _ => return None,
    })
}

fn index_list(e: &DefaultElement) -> Option<Vec<i64>> {
    let p = e.get("vertex_indices").or_else(|| e.get("vertex_index"))?;
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&i| i as i64).collect(),
        Property::ListUChar(v) => v.iter().map(|&i| i as i64).collect(),
        Property::ListShort(v) => v.iter().map(|&i| i as i64).collect(),
        Property::ListUShort(v) => v.iter().map(|&i| i as i64).collect(),
        Property::ListInt(v) => v.iter().map(|&i| i as i64).collect(),
        Property::ListUInt(v) => v.iter().map(|&i| i as i64).collect(),
        _ => return None,
    })
}

fn parse(payload: &ply_rs_bw::ply::Payload<DefaultElement>) -> Result<Mesh> {
    let vertices = payload.get("vertex").context("no `vertex` element")?;
    let faces = payload.get("face").context("no `face` element")?;
    let mut positions = Vec::with_capacity(vertices.len());
    let mut normals = Vec::with_capacity(vertices.len());
    for (i, v) in vertices.iter().enumerate() {
        let get = |k: &str| scalar(v, k);
        let p = match (get("x"), get("y"), get("z")) {
            (Some(x), Some(y), Some(z)) => DVec3::new(x, y, z),
            _ => bail!("vertex {i}: needs numeric x, y, z"),
        };
        if !p.is_finite() {
            bail!("vertex {i}: non-finite position");
        }
        if p.abs().max_element() > MAX_COORDINATE {
            bail!(
                "vertex {i}: position {p} is outside the renderable range of +-{MAX_COORDINATE:e}"
            );
        }
        positions.push(p);
        if let (Some(x), Some(y), Some(z)) = (get("nx"), get("ny"), get("nz")) {
            normals.push(DVec3::new(x, y, z).normalize_or_zero());
        }
    }
    let mut triangles = Vec::with_capacity(faces.len());
    for (i, f) in faces.iter().enumerate() {
        let list = index_list(f).with_context(|| format!("face {i}: no vertex_indices list"))?;
        if list.len() < 3 {
            bail!("face {i}: needs at least three vertices");
        }
        if let Some(bad) = list
            .iter()
            .find(|&&j| j < 0 || j as usize >= positions.len())
        {
            bail!("face {i}: vertex index {bad} out of range");
        }
        for k in 1..list.len() - 1 {
            triangles.push([list[0] as u32, list[k] as u32, list[k + 1] as u32]);
        }
    }
    let has_normals = normals.len() == positions.len() && normals.iter().all(|n| *n != DVec3::ZERO);
    Ok(Mesh {
        positions,
        normals: has_normals.then_some(normals),
        triangles,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(bytes: &[u8]) -> String {
        format!("{:#}", load(bytes, "mesh.ply").unwrap_err())
    }

    #[test]
    fn counts_the_file_cannot_hold_are_refused_before_parsing() {
        // The fuzzer's case: a billion entries of an element without
        // properties ran the parser out of memory.
        let empty =
            b"ply\nformat binary_little_endian 1.0\nelement vtrxee 822222222\nend_header\n\x04\x00";
        assert!(error(empty).contains("`vtrxee` has 822222222 entries but no properties"));
        let many =
            b"ply\nformat ascii 1.0\nelement vertex 5000000\nproperty float x\nend_header\n0\n";
        assert!(
            error(many).contains("more than the file's"),
            "{}",
            error(many)
        );
        let fine = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        assert!(load(fine, "mesh.ply").is_ok());
    }
}
