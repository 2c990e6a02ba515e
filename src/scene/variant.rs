//! Material variants (glTF's KHR_materials_variants): a file offers named
//! sets of materials for its shapes, and a job renders one of them
//! (`settings.variant`, `render --variant`); without a choice the shapes
//! keep their default materials, as glTF viewers open a file.

use super::{Scene, WarningKind};
use anyhow::{Result, bail};

#[derive(Clone, Debug, PartialEq)]
pub struct MaterialVariant {
    pub name: String,
    /// (shape, material): what the variant changes; other shapes keep theirs.
    pub materials: Vec<(usize, usize)>,
}

impl Scene {
    /// The variants' names, in the file's order.
    pub fn variant_names(&self) -> Vec<&str> {
        self.variants.iter().map(|v| v.name.as_str()).collect()
    }

    /// Gives the shapes the materials of the variant named `name`. Where
    /// the loader chose the lighting, it chooses again: a variant may make
    /// surfaces emissive, or dark ones of emissive.
    pub fn select_variant(&mut self, name: &str) -> Result<()> {
        let Some(variant) = self.variants.iter().find(|v| v.name == name) else {
            if self.variants.is_empty() {
                bail!("variant `{name}`: the scene defines no material variants");
            }
            bail!(
                "variant `{name}`: no such variant (the scene has {})",
                self.variant_names().join(", ")
            );
        };
        let materials = variant.materials.clone();
        self.forget_warnings(WarningKind::DefaultVariant);
        for (shape, material) in materials {
            self.shapes[shape].set_material(material);
        }
        let loader_chose = self
            .warnings
            .iter()
            .any(|w| w.kind == WarningKind::DefaultLighting);
        if loader_chose {
            self.choose_lighting();
        }
        Ok(())
    }
}
