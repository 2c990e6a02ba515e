//! What a loader or a check approximated, left out or could not use: a kind
//! that programs act on and the sentence people read. The CLI prints them
//! (and lists them in its JSON summary); a job's status carries them.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(from = "Recorded")]
pub struct Warning {
    pub kind: WarningKind,
    pub message: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum WarningKind {
    /// A key of the scene file that caustic does not read.
    UnusedKey,
    /// A glTF extension caustic does not implement: the file renders without it.
    UnsupportedExtension,
    /// A feature rendered approximately (an orthographic camera as a
    /// perspective one, a rough mirror as a smooth one).
    Approximated,
    /// Content left out (point and line primitives, a light that cannot
    /// emit, an occlusion texture).
    Skipped,
    /// The file has no camera: one frames the scene's bounds.
    DefaultCamera,
    /// Which lighting the scene got from the loader (glTF: its own or the
    /// studio environment, by measurement), and why.
    DefaultLighting,
    /// The file offers material variants and none was chosen: its
    /// default materials render.
    DefaultVariant,
    /// What the camera sees would render black or empty.
    RendersEmpty,
    /// An uploaded file the scene does not name.
    UnusedUpload,
    /// Recorded by a caustic whose warnings had no kinds yet (a job record
    /// from before them).
    Unclassified,
}

impl Warning {
    pub fn new(kind: WarningKind, message: impl Into<String>) -> Self {
        Warning {
            kind,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// A warning as job records hold it: structured, or the bare sentence that
/// records written before the kinds hold.
#[derive(Deserialize)]
#[serde(untagged)]
enum Recorded {
    Structured { kind: WarningKind, message: String },
    Sentence(String),
}

impl From<Recorded> for Warning {
    fn from(r: Recorded) -> Self {
        match r {
            Recorded::Structured { kind, message } => Warning { kind, message },
            Recorded::Sentence(message) => Warning::new(WarningKind::Unclassified, message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_with_and_without_kinds_read_back() {
        let w = Warning::new(WarningKind::UnusedKey, "Camera.FOO: not used");
        let json = serde_json::to_string(&w).unwrap();
        assert_eq!(
            json,
            r#"{"kind":"unused_key","message":"Camera.FOO: not used"}"#
        );
        assert_eq!(serde_json::from_str::<Warning>(&json).unwrap(), w);
        let old: Warning = serde_json::from_str(r#""the scene has no light""#).unwrap();
        assert_eq!(old.kind, WarningKind::Unclassified);
        assert_eq!(old.message, "the scene has no light");
        assert!(serde_json::from_str::<Warning>(r#"{"kind":"nonsense","message":"x"}"#).is_err());
    }
}
