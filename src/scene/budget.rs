//! How much memory one scene may decode into: texels (glTF images,
//! environment maps) are counted from the images' headers before they are
//! decoded, so an over-budget file is refused without allocating for it.
//! Geometry is bounded by the upload's size (every vertex and index comes
//! from its bytes) and by the server's triangle limit.

use anyhow::Result;
use std::cell::Cell;

/// A scene that would decode more than its budget: the one loader error
/// a server answers as "too large" (413) rather than "invalid" (422).
#[derive(Debug)]
pub struct OverBudget(String);

impl std::fmt::Display for OverBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for OverBudget {}

pub struct Budget {
    max_texel_bytes: u64,
    used: Cell<u64>,
}

impl Budget {
    /// At most `max_texel_bytes` of decoded texels in all.
    pub fn texels(max_texel_bytes: u64) -> Self {
        Budget {
            max_texel_bytes,
            used: Cell::new(0),
        }
    }

    /// No limit (the CLI on the user's own files).
    pub fn unlimited() -> Self {
        Budget::texels(u64::MAX)
    }

    /// Accounts for a `width` x `height` image of `bytes_per_texel`
    /// (`what` names it), or refuses it.
    pub fn take_image(
        &self,
        what: &str,
        width: u32,
        height: u32,
        bytes_per_texel: u64,
    ) -> Result<()> {
        let bytes = width as u64 * height as u64 * bytes_per_texel;
        let total = self.used.get().saturating_add(bytes);
        if total > self.max_texel_bytes {
            return Err(OverBudget(format!(
                "over the texture budget: {what} is {width}x{height} ({} MiB decoded), which brings the scene to {} MiB of the {} MiB a scene may decode",
                bytes >> 20,
                total >> 20,
                self.max_texel_bytes >> 20
            ))
            .into());
        }
        self.used.set(total);
        Ok(())
    }
}

/// The dimensions an encoded image declares in its header (nothing decoded).
pub fn image_dimensions(bytes: &[u8]) -> Result<(u32, u32)> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format()?;
    Ok(reader.into_dimensions()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_are_counted_until_the_budget_is_spent() {
        let budget = Budget::texels(1000);
        budget.take_image("a", 10, 10, 4).unwrap();
        budget.take_image("b", 10, 10, 4).unwrap();
        let err = budget.take_image("c", 10, 16, 4).unwrap_err().to_string();
        assert!(err.contains("over the texture budget: c is 10x16"), "{err}");
        // A refused image takes nothing.
        budget.take_image("d", 10, 5, 4).unwrap();
    }
}
