//! A submission as the cluster stores it: the scene file and the files
//! uploaded beside it in one object, named by the SHA-256 of its bytes, so
//! the same upload is stored once and a worker that has loaded it once
//! knows it by name.

use crate::scene::assets::Uploads;
use anyhow::{Result, ensure};
use std::collections::BTreeMap;

const MAGIC: &[u8; 8] = b"CAUSSCN1";

/// Encodes the scene and its files (in name order, so equal uploads give
/// equal bytes) and returns them with their digest.
pub fn encode(scene: &[u8], files: &Uploads) -> (String, Vec<u8>) {
    let sorted: BTreeMap<&String, &Vec<u8>> = files.0.iter().collect();
    let mut out = Vec::with_capacity(
        16 + scene.len()
            + sorted
                .iter()
                .map(|(k, v)| 12 + k.len() + v.len())
                .sum::<usize>(),
    );
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(scene.len() as u64).to_le_bytes());
    out.extend_from_slice(scene);
    for (name, bytes) in sorted {
        out.extend_from_slice(&(name.len() as u32).to_le_bytes());
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
        out.extend_from_slice(bytes);
    }
    (digest(&out), out)
}

/// The object name of `bytes`.
pub fn digest(bytes: &[u8]) -> String {
    let d = ring::digest::digest(&ring::digest::SHA256, bytes);
    d.as_ref().iter().map(|b| format!("{b:02x}")).collect()
}

/// Decodes a bundle, checking that it is the one `expected` names.
pub fn decode(bytes: &[u8], expected: &str) -> Result<(Vec<u8>, Uploads)> {
    ensure!(
        digest(bytes) == expected,
        "the scene object does not match its digest {expected}"
    );
    let mut rest = bytes;
    ensure!(take(&mut rest, 8)? == MAGIC, "not a scene bundle");
    let len = u64::from_le_bytes(take(&mut rest, 8)?.try_into()?) as usize;
    let scene = take(&mut rest, len)?.to_vec();
    let mut files = std::collections::HashMap::new();
    while !rest.is_empty() {
        let n = u32::from_le_bytes(take(&mut rest, 4)?.try_into()?) as usize;
        let name = String::from_utf8(take(&mut rest, n)?.to_vec())?;
        let len = u64::from_le_bytes(take(&mut rest, 8)?.try_into()?) as usize;
        files.insert(name, take(&mut rest, len)?.to_vec());
    }
    Ok((scene, Uploads::new(files)))
}

/// The next `n` bytes of `rest`.
fn take<'a>(rest: &mut &'a [u8], n: usize) -> Result<&'a [u8]> {
    ensure!(rest.len() >= n, "the scene bundle is truncated");
    let (head, tail) = rest.split_at(n);
    *rest = tail;
    Ok(head)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundles_round_trip_and_name_their_content() {
        let files = Uploads::new(
            [
                ("b.bin".to_string(), vec![1, 2, 3]),
                ("tex/a.png".to_string(), vec![9; 10]),
            ]
            .into_iter()
            .collect(),
        );
        let (digest, bytes) = encode(b"{\"scene\":1}", &files);
        let (digest_again, _) = encode(b"{\"scene\":1}", &files);
        assert_eq!(digest, digest_again, "the same upload, the same name");
        assert_ne!(digest, encode(b"{\"scene\":2}", &files).0);
        let (scene, back) = decode(&bytes, &digest).unwrap();
        assert_eq!(scene, b"{\"scene\":1}");
        assert_eq!(back.0, files.0);
        assert!(decode(&bytes[..bytes.len() - 1], &digest).is_err());
        let truncated = &bytes[..bytes.len() - 1];
        let Err(e) = decode(truncated, &super::digest(truncated)) else {
            panic!("a truncated bundle decoded");
        };
        assert!(e.to_string().contains("truncated"), "{e}");
    }
}
