//! EXT_meshopt_compression: buffer views stored compressed in one buffer
//! and decoded (by meshoptimizer, through the `meshopt` crate) into the
//! "fallback" buffer that the accessors read. meshoptimizer asserts on
//! parameters outside its contract, so every one is checked here first.

use anyhow::{Context, Result, bail};
use serde_json::Value;

const EXTENSION: &str = "EXT_meshopt_compression";

/// A buffer that only names the space decoded views fill: the loader makes
/// it (zeros) instead of reading it.
pub(super) fn is_fallback(buffer: &gltf::Buffer) -> bool {
    buffer
        .extension_value(EXTENSION)
        .and_then(|e| e.get("fallback"))
        .and_then(Value::as_bool)
        .unwrap_or(false)
}

/// Decodes every compressed view into its place in `buffers`.
pub(super) fn decode_views(document: &gltf::Document, buffers: &mut [Vec<u8>]) -> Result<()> {
    for view in document.views() {
        let Some(ext) = view.extension_value(EXTENSION) else {
            continue;
        };
        let at = format!("bufferViews[{}].{EXTENSION}", view.index());
        let compressed = Compressed::from_json(ext).with_context(|| at.clone())?;
        let source = buffers
            .get(compressed.buffer)
            .and_then(|b| {
                b.get(compressed.offset..compressed.offset.checked_add(compressed.length)?)
            })
            .with_context(|| {
                format!("{at}: its bytes lie outside buffers[{}]", compressed.buffer)
            })?;
        let decoded = compressed.decode(source).with_context(|| at.clone())?;
        let target = buffers
            .get_mut(view.buffer().index())
            .and_then(|b| b.get_mut(view.offset()..view.offset().checked_add(decoded.len())?))
            .with_context(|| {
                format!(
                    "{at}: {} decoded bytes do not fit the view in buffers[{}]",
                    decoded.len(),
                    view.buffer().index()
                )
            })?;
        target.copy_from_slice(&decoded);
    }
    Ok(())
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Attributes,
    Triangles,
    Indices,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Filter {
    None,
    Octahedral,
    Quaternion,
    Exponential,
}

/// One view's compressed bytes and how they decode.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Compressed {
    buffer: usize,
    offset: usize,
    length: usize,
    stride: usize,
    count: usize,
    mode: Mode,
    filter: Filter,
}

impl Compressed {
    fn from_json(ext: &Value) -> Result<Self> {
        let int = |key: &str, default: Option<usize>| -> Result<usize> {
            match ext.get(key) {
                None => default.with_context(|| format!("{key}: missing")),
                Some(v) => v
                    .as_u64()
                    .map(|x| x as usize)
                    .with_context(|| format!("{key}: expected a non-negative integer, got {v}")),
            }
        };
        let mode = match ext.get("mode").and_then(Value::as_str) {
            Some("ATTRIBUTES") => Mode::Attributes,
            Some("TRIANGLES") => Mode::Triangles,
            Some("INDICES") => Mode::Indices,
            other => bail!("mode: expected ATTRIBUTES, TRIANGLES or INDICES, got {other:?}"),
        };
        let filter = match ext.get("filter").map(|f| f.as_str()) {
            None | Some(Some("NONE")) => Filter::None,
            Some(Some("OCTAHEDRAL")) => Filter::Octahedral,
            Some(Some("QUATERNION")) => Filter::Quaternion,
            Some(Some("EXPONENTIAL")) => Filter::Exponential,
            Some(other) => {
                bail!("filter: expected NONE, OCTAHEDRAL, QUATERNION or EXPONENTIAL, got {other:?}")
            }
        };
        let c = Compressed {
            buffer: int("buffer", None)?,
            offset: int("byteOffset", Some(0))?,
            length: int("byteLength", None)?,
            stride: int("byteStride", None)?,
            count: int("count", None)?,
            mode,
            filter,
        };
        c.check()?;
        Ok(c)
    }

    /// The extension's constraints, which are meshoptimizer's assertions.
    fn check(&self) -> Result<()> {
        let (stride, count) = (self.stride, self.count);
        match self.mode {
            Mode::Attributes if !(stride > 0 && stride <= 256 && stride % 4 == 0) => {
                bail!("byteStride {stride}: ATTRIBUTES needs a multiple of 4 up to 256")
            }
            Mode::Triangles | Mode::Indices if !matches!(stride, 2 | 4) => {
                bail!("byteStride {stride}: indices are 2 or 4 bytes")
            }
            Mode::Triangles if count % 3 != 0 => {
                bail!("count {count}: TRIANGLES needs a multiple of 3")
            }
            Mode::Triangles | Mode::Indices if self.filter != Filter::None => {
                bail!("filter {:?}: only ATTRIBUTES may be filtered", self.filter)
            }
            _ => {}
        }
        match self.filter {
            Filter::Octahedral if !matches!(stride, 4 | 8) => {
                bail!("byteStride {stride}: OCTAHEDRAL needs 4 or 8")
            }
            Filter::Quaternion if stride != 8 => bail!("byteStride {stride}: QUATERNION needs 8"),
            _ => {}
        }
        count
            .checked_mul(stride)
            .filter(|&n| n <= isize::MAX as usize)
            .with_context(|| format!("count {count} x byteStride {stride} overflows"))?;
        Ok(())
    }

    /// The view's bytes (count x stride).
    fn decode(&self, source: &[u8]) -> Result<Vec<u8>> {
        let bytes = self.count * self.stride;
        // Words, so the filters see their 2- and 4-byte components aligned.
        let mut words = vec![0u32; bytes.div_ceil(4)];
        let destination = words.as_mut_ptr().cast::<std::ffi::c_void>();
        let (count, stride) = (self.count, self.stride);
        // SAFETY: `words` holds at least count x stride bytes, which is what
        // each decoder writes; `source` is a live slice of its stated length;
        // the parameters meet the decoders' preconditions (`check`).
        let status = unsafe {
            match self.mode {
                Mode::Attributes => meshopt::ffi::meshopt_decodeVertexBuffer(
                    destination,
                    count,
                    stride,
                    source.as_ptr(),
                    source.len(),
                ),
                Mode::Triangles => meshopt::ffi::meshopt_decodeIndexBuffer(
                    destination,
                    count,
                    stride,
                    source.as_ptr(),
                    source.len(),
                ),
                Mode::Indices => meshopt::ffi::meshopt_decodeIndexSequence(
                    destination,
                    count,
                    stride,
                    source.as_ptr(),
                    source.len(),
                ),
            }
        };
        if status != 0 {
            bail!("malformed compressed data (meshoptimizer's decoder returned {status})");
        }
        // SAFETY: as above; the filters rewrite count x stride bytes in place.
        unsafe {
            match self.filter {
                Filter::None => {}
                Filter::Octahedral => {
                    meshopt::ffi::meshopt_decodeFilterOct(destination, count, stride)
                }
                Filter::Quaternion => {
                    meshopt::ffi::meshopt_decodeFilterQuat(destination, count, stride)
                }
                Filter::Exponential => {
                    meshopt::ffi::meshopt_decodeFilterExp(destination, count, stride)
                }
            }
        }
        let mut out: Vec<u8> = bytemuck::cast_slice(&words).to_vec();
        out.truncate(bytes);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn compressed(
        mode: &str,
        filter: &str,
        stride: usize,
        count: usize,
        length: usize,
    ) -> Compressed {
        Compressed::from_json(&json!({
            "buffer": 0, "byteLength": length, "byteStride": stride,
            "count": count, "mode": mode, "filter": filter
        }))
        .unwrap()
    }

    #[test]
    fn index_sequences_and_triangles_decode_to_what_was_encoded() {
        let indices: Vec<u32> = vec![0, 1, 2, 2, 1, 3, 3, 1, 4, 7, 5, 6];
        let sequence = meshopt::encode_index_sequence(&indices, 8).unwrap();
        let c = compressed("INDICES", "NONE", 4, indices.len(), sequence.len());
        let decoded = c.decode(&sequence).unwrap();
        assert_eq!(bytemuck::cast_slice::<u8, u32>(&decoded), &indices[..]);
        let triangles = meshopt::encode_index_buffer(&indices, 8).unwrap();
        let c = compressed("TRIANGLES", "NONE", 2, indices.len(), triangles.len());
        let decoded: Vec<u32> = bytemuck::cast_slice::<u8, u16>(&c.decode(&triangles).unwrap())
            .iter()
            .map(|&i| i as u32)
            .collect();
        // The codec may rotate a triangle's corners; it keeps the winding.
        let canonical = |t: &[u32]| {
            let k = (0..3).min_by_key(|&k| t[k]).unwrap();
            [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
        };
        let triangles_of = |v: &[u32]| v.chunks(3).map(canonical).collect::<Vec<_>>();
        assert_eq!(triangles_of(&decoded), triangles_of(&indices));
    }

    /// The quaternion and exponential filters (which the pipeline test files
    /// do not use) give back the floats they encoded, within their bits.
    #[test]
    fn quaternion_and_exponential_filters_decode_what_they_encoded() {
        let q = glam::Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0);
        let quats = [q.to_array(), glam::Quat::IDENTITY.to_array()];
        let filtered = meshopt::encode_filter_quat(&quats, 12);
        let packed = meshopt::encode_vertex_buffer(&filtered).unwrap();
        let c = compressed("ATTRIBUTES", "QUATERNION", 8, 2, packed.len());
        let decoded = c.decode(&packed).unwrap();
        for (i, want) in quats.iter().enumerate() {
            let got: Vec<f32> = bytemuck::cast_slice::<u8, i16>(&decoded[i * 8..i * 8 + 8])
                .iter()
                .map(|&x| x as f32 / 32767.0)
                .collect();
            let dot: f32 = got.iter().zip(want).map(|(a, b)| a * b).sum();
            assert!(
                dot.abs() > 0.999,
                "quaternion {i}: {got:?} against {want:?}"
            );
        }
        let values: [[f32; 3]; 2] = [[1.5, -1000.25, 3.0e-3], [0.0, 7.0, -0.5]];
        let filtered = meshopt::encode_filter_exp(&values, 20, meshopt::EncodeExpMode::Separate);
        let packed = meshopt::encode_vertex_buffer(&filtered).unwrap();
        let c = compressed("ATTRIBUTES", "EXPONENTIAL", 12, 2, packed.len());
        let decoded = c.decode(&packed).unwrap();
        let got: &[f32] = bytemuck::cast_slice(&decoded);
        for (g, w) in got.iter().zip(values.iter().flatten()) {
            assert!((g - w).abs() <= w.abs() * 1e-5 + 1e-9, "{g} against {w}");
        }
    }

    #[test]
    fn parameters_outside_the_decoders_contract_are_refused_not_asserted() {
        let refused = [
            json!({"buffer": 0, "byteLength": 4, "byteStride": 6, "count": 1, "mode": "ATTRIBUTES"}),
            json!({"buffer": 0, "byteLength": 4, "byteStride": 4, "count": 4, "mode": "TRIANGLES"}),
            json!({"buffer": 0, "byteLength": 4, "byteStride": 8, "count": 3, "mode": "INDICES"}),
            json!({"buffer": 0, "byteLength": 4, "byteStride": 12, "count": 1, "mode": "ATTRIBUTES", "filter": "OCTAHEDRAL"}),
            json!({"buffer": 0, "byteLength": 4, "byteStride": 4, "count": 1, "mode": "ATTRIBUTES", "filter": "QUATERNION"}),
            json!({"buffer": 0, "byteLength": 4, "byteStride": 4, "count": 3, "mode": "TRIANGLES", "filter": "EXPONENTIAL"}),
            json!({"buffer": 0, "byteLength": 4, "byteStride": 4, "count": 1, "mode": "ZIP"}),
            json!({"byteLength": 4, "byteStride": 4, "count": 1, "mode": "ATTRIBUTES"}),
        ];
        for ext in refused {
            assert!(Compressed::from_json(&ext).is_err(), "{ext} is accepted");
        }
        // Garbage bytes are an error from the decoder, not a crash.
        let c = compressed("ATTRIBUTES", "NONE", 4, 16, 5);
        assert!(c.decode(&[0xff; 5]).is_err());
    }
}
