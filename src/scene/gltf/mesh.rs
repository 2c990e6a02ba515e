//! Primitives as meshes (with the accessor checks the gltf crate's readers
//! need) and EXT_mesh_gpu_instancing placements.

use crate::scene::Mesh;
use anyhow::{Context, Result, bail};
use glam::{DMat4, DQuat, DVec3, Vec3};
use gltf::mesh::Mode;

/// What makes two primitives the same geometry: the accessors they read
/// (meshes differ in material, not in these).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub(super) struct GeometryKey {
    mode: u32,
    indices: Option<usize>,
    /// POSITION, NORMAL, TEXCOORD_0, TEXCOORD_1, COLOR_0.
    attributes: [Option<usize>; 5],
}

impl GeometryKey {
    pub(super) fn of(prim: &gltf::Primitive) -> Self {
        use gltf::Semantic;
        let accessor = |s: Semantic| prim.get(&s).map(|a| a.index());
        GeometryKey {
            mode: prim.mode().as_gl_enum(),
            indices: prim.indices().map(|a| a.index()),
            attributes: [
                accessor(Semantic::Positions),
                accessor(Semantic::Normals),
                accessor(Semantic::TexCoords(0)),
                accessor(Semantic::TexCoords(1)),
                accessor(Semantic::Colors(0)),
            ],
        }
    }
}

/// The node's EXT_mesh_gpu_instancing transforms (TRS per instance, in the
/// node's space), or None when it has none.
pub(super) fn gpu_instances(
    node: &gltf::Node,
    document: &gltf::Document,
    buffers: &[Vec<u8>],
) -> Result<Option<Vec<DMat4>>> {
    let Some(ext) = node.extension_value("EXT_mesh_gpu_instancing") else {
        return Ok(None);
    };
    let at = format!(
        "node `{}`: EXT_mesh_gpu_instancing",
        node.name().unwrap_or("(unnamed)")
    );
    let attributes = ext
        .get("attributes")
        .and_then(|a| a.as_object())
        .with_context(|| format!("{at}: no attributes"))?;
    fn attribute<R: Row>(
        attributes: &serde_json::Map<String, serde_json::Value>,
        name: &str,
        at: &str,
        document: &gltf::Document,
        buffers: &[Vec<u8>],
    ) -> Result<Option<Vec<R>>> {
        let Some(index) = attributes.get(name) else {
            return Ok(None);
        };
        let accessor = index
            .as_u64()
            .and_then(|i| document.accessors().nth(i as usize))
            .with_context(|| format!("{at}.{name}: no such accessor {index}"))?;
        read_rows(&accessor, buffers)
            .with_context(|| format!("{at}.{name}"))
            .map(Some)
    }
    let translations: Option<Vec<[f64; 3]>> =
        attribute(attributes, "TRANSLATION", &at, document, buffers)?;
    let rotations: Option<Vec<[f64; 4]>> =
        attribute(attributes, "ROTATION", &at, document, buffers)?;
    let scales: Option<Vec<[f64; 3]>> = attribute(attributes, "SCALE", &at, document, buffers)?;
    let counts: Vec<usize> = [
        translations.as_ref().map(Vec::len),
        rotations.as_ref().map(Vec::len),
        scales.as_ref().map(Vec::len),
    ]
    .into_iter()
    .flatten()
    .collect();
    let Some(&count) = counts.first() else {
        bail!("{at}: needs TRANSLATION, ROTATION or SCALE");
    };
    if counts.iter().any(|&c| c != count) {
        bail!("{at}: the attributes' counts differ ({counts:?})");
    }
    let instance = |i: usize| -> Result<DMat4> {
        let t = translations
            .as_ref()
            .map_or(DVec3::ZERO, |v| DVec3::from_array(v[i]));
        let r = rotations
            .as_ref()
            .map_or(DQuat::IDENTITY, |v| DQuat::from_array(v[i]));
        let s = scales
            .as_ref()
            .map_or(DVec3::ONE, |v| DVec3::from_array(v[i]));
        let m = DMat4::from_scale_rotation_translation(s, r.normalize(), t);
        if !m.is_finite() || m.determinant() == 0.0 {
            bail!("{at}: instance {i} has a singular or non-finite transform");
        }
        Ok(m)
    };
    (0..count).map(instance).collect::<Result<_>>().map(Some)
}

/// Elements of an accessor as rows of f64: floats, normalized integers
/// (mapped as the specification says, to [-1, 1] or [0, 1]) or plain
/// integers (their values: KHR_mesh_quantization's attributes, dequantized
/// by the node's transform or the texture transform).
pub(super) trait Row: Sized {
    fn read(accessor: &gltf::Accessor, buffers: &[Vec<u8>]) -> Result<Vec<Self>>;
}

macro_rules! row_of {
    ($n:literal) => {
        impl Row for [f64; $n] {
            fn read(accessor: &gltf::Accessor, buffers: &[Vec<u8>]) -> Result<Vec<Self>> {
                use gltf::accessor::{DataType, Iter};
                let dims = accessor.dimensions().multiplicity();
                if dims != $n {
                    bail!("expected {} components, the accessor has {dims}", $n);
                }
                let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
                let bad = || {
                    anyhow::anyhow!(
                        "accessor {} is out of its buffer's bounds",
                        accessor.index()
                    )
                };
                macro_rules! rows {
                    ($t:ty, $to:expr) => {
                        Iter::<[$t; $n]>::new(accessor.clone(), get)
                            .ok_or_else(bad)?
                            .map(|v| v.map($to))
                            .collect::<Vec<Self>>()
                    };
                }
                let rows = match (accessor.data_type(), accessor.normalized()) {
                    (DataType::F32, _) => rows!(f32, |x: f32| x as f64),
                    (DataType::I8, true) => rows!(i8, |x: i8| (x as f64 / 127.0).max(-1.0)),
                    (DataType::U8, true) => rows!(u8, |x: u8| x as f64 / 255.0),
                    (DataType::I16, true) => {
                        rows!(i16, |x: i16| (x as f64 / 32767.0).max(-1.0))
                    }
                    (DataType::U16, true) => rows!(u16, |x: u16| x as f64 / 65535.0),
                    (DataType::I8, false) => rows!(i8, |x: i8| x as f64),
                    (DataType::U8, false) => rows!(u8, |x: u8| x as f64),
                    (DataType::I16, false) => rows!(i16, |x: i16| x as f64),
                    (DataType::U16, false) => rows!(u16, |x: u16| x as f64),
                    (t, _) => bail!("component type {t:?} is not allowed here"),
                };
                if rows.iter().flatten().any(|x| !x.is_finite()) {
                    bail!("non-finite value");
                }
                Ok(rows)
            }
        }
    };
}
row_of!(2);
row_of!(3);
row_of!(4);

fn read_rows<R: Row>(accessor: &gltf::Accessor, buffers: &[Vec<u8>]) -> Result<Vec<R>> {
    R::read(accessor, buffers)
}

/// Refuses attributes and indices whose accessor type the glTF spec does not
/// allow for them: the gltf crate's readers meet them with `unreachable!`
/// (found by fuzzing, fuzz/regressions/gltf).
fn check_accessor_types(prim: &gltf::Primitive) -> Result<()> {
    use gltf::Semantic;
    use gltf::accessor::{DataType::*, Dimensions::*};
    let check = |what: String, a: &gltf::Accessor| -> Result<()> {
        let (t, d, n) = (a.data_type(), a.dimensions(), a.normalized());
        let allowed = match what.as_str() {
            "indices" => d == Scalar && matches!(t, U8 | U16 | U32),
            // With KHR_mesh_quantization's integer types beside F32.
            "POSITION" => d == Vec3 && matches!(t, F32 | I8 | U8 | I16 | U16),
            "NORMAL" => d == Vec3 && (t == F32 || (n && matches!(t, I8 | I16))),
            "TANGENT" => d == Vec4 && (t == F32 || (n && matches!(t, I8 | I16))),
            w if w.starts_with("TEXCOORD") => d == Vec2 && matches!(t, F32 | I8 | U8 | I16 | U16),
            w if w.starts_with("COLOR") => {
                matches!(d, Vec3 | Vec4) && (t == F32 || (n && matches!(t, U8 | U16)))
            }
            _ => true,
        };
        if !allowed {
            bail!(
                "accessor {} for {what} is {d:?} of {t:?}{}, which glTF does not allow there",
                a.index(),
                if n { " normalized" } else { "" }
            );
        }
        Ok(())
    };
    if let Some(indices) = prim.indices() {
        check("indices".into(), &indices)?;
    }
    for (semantic, accessor) in prim.attributes() {
        let name = match semantic {
            Semantic::Positions => "POSITION".to_string(),
            Semantic::Normals => "NORMAL".to_string(),
            Semantic::Tangents => "TANGENT".to_string(),
            Semantic::TexCoords(i) => format!("TEXCOORD_{i}"),
            Semantic::Colors(i) => format!("COLOR_{i}"),
            _ => continue,
        };
        check(name, &accessor)?;
    }
    Ok(())
}

/// The primitive as a mesh; `tangent_set` (when the file has normal maps)
/// generates MikkTSpace tangents on that UV set where it gives none.
pub(super) fn primitive_mesh(
    prim: &gltf::Primitive,
    buffers: &[Vec<u8>],
    tangent_set: Option<u32>,
) -> Result<Option<Mesh>> {
    check_accessor_types(prim)?;
    use gltf::Semantic;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
    let attribute = |semantic: Semantic| prim.get(&semantic);
    let positions: Vec<DVec3> = read_rows::<[f64; 3]>(
        &attribute(Semantic::Positions).context("no POSITION attribute")?,
        buffers,
    )
    .context("POSITION")?
    .into_iter()
    .map(DVec3::from_array)
    .collect();
    // Quantized normals are only nearly unit length.
    let normals: Option<Vec<DVec3>> = match attribute(Semantic::Normals) {
        Some(a) => Some(
            read_rows::<[f64; 3]>(&a, buffers)
                .context("NORMAL")?
                .into_iter()
                .map(|n| DVec3::from_array(n).normalize_or_zero())
                .collect(),
        ),
        None => None,
    };
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if let Some(bad) = indices.iter().find(|&&i| i as usize >= positions.len()) {
        bail!("index {bad} out of range ({} vertices)", positions.len());
    }
    let triangles: Vec<[u32; 3]> = match prim.mode() {
        Mode::Triangles => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        // Strips alternate winding so every triangle keeps the first one's orientation.
        Mode::TriangleStrip => (2..indices.len())
            .map(|i| {
                let (a, b, c) = (indices[i - 2], indices[i - 1], indices[i]);
                if i % 2 == 0 { [a, b, c] } else { [b, a, c] }
            })
            .collect(),
        Mode::TriangleFan => (2..indices.len())
            .map(|i| [indices[0], indices[i - 1], indices[i]])
            .collect(),
        Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip => return Ok(None),
    };
    let normals =
        normals.filter(|n| n.len() == positions.len() && n.iter().all(|v| *v != DVec3::ZERO));
    let uv_set = |set: u32| -> Result<Option<Vec<glam::Vec2>>> {
        let Some(a) = attribute(Semantic::TexCoords(set)) else {
            return Ok(None);
        };
        let uvs: Vec<glam::Vec2> = read_rows::<[f64; 2]>(&a, buffers)
            .with_context(|| format!("TEXCOORD_{set}"))?
            .into_iter()
            .map(|[u, v]| glam::Vec2::new(u as f32, v as f32))
            .collect();
        Ok((uvs.len() == positions.len()).then_some(uvs))
    };
    let colors = reader
        .read_colors(0)
        .map(|c| c.into_rgba_f32().map(glam::Vec4::from).collect::<Vec<_>>())
        .filter(|c| c.len() == positions.len() && c.iter().all(|v| v.is_finite()));
    let uvs = [uv_set(0)?, uv_set(1)?];
    let tangents = match attribute(Semantic::Tangents) {
        Some(a) => Some(
            read_rows::<[f64; 4]>(&a, buffers)
                .context("TANGENT")?
                .into_iter()
                .map(|[x, y, z, w]| {
                    let xyz = DVec3::new(x, y, z).normalize_or_zero().as_vec3();
                    xyz.extend(if w < 0.0 { -1.0 } else { 1.0 })
                })
                .collect::<Vec<_>>(),
        ),
        None => None,
    }
    .filter(|t| {
        t.len() == positions.len()
            && t.iter()
                .all(|v| v.is_finite() && v.truncate() != Vec3::ZERO && v.w != 0.0)
    });
    let mut mesh = Mesh {
        positions,
        normals,
        triangles,
        uvs,
        colors,
        tangents,
    };
    if let (None, Some(set)) = (&mesh.tangents, tangent_set) {
        crate::scene::tangents::generate(&mut mesh, set.min(1) as usize);
    }
    Ok(Some(mesh))
}
