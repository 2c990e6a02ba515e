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
    let mut reader = std::io::Cursor::new(bytes);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .with_context(|| format!("{name}: invalid PLY"))?;
    parse(&ply.payload).with_context(|| name.to_owned())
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
