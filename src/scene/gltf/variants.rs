//! KHR_materials_variants: named sets of materials a file offers for its
//! primitives (a shoe in three colours). The loader keeps every variant as
//! the material each of its shapes takes (`Scene::variants`);
//! `Scene::select_variant` applies one. The indices the gltf crate leaves
//! unchecked are checked here: a mapping naming a material or a variant
//! the file lacks is an error naming it, not the default material.

use super::super::MaterialVariant;
use anyhow::{Result, bail};

/// The file's variant names, in order (each with no shapes yet).
pub fn declared(document: &gltf::Document) -> Vec<MaterialVariant> {
    document
        .variants()
        .into_iter()
        .flatten()
        .map(|v| MaterialVariant {
            name: v.name().to_owned(),
            materials: Vec::new(),
        })
        .collect()
}

/// The primitive's (variant, material) pairs, checked against the file.
pub fn mappings(
    primitive: &gltf::Primitive,
    mesh: &gltf::Mesh,
    variants: usize,
) -> Result<Vec<(usize, usize)>> {
    let mut out = Vec::new();
    for (k, mapping) in primitive.mappings().enumerate() {
        let at = || {
            format!(
                "meshes[{}].primitives[{}].extensions.KHR_materials_variants.mappings[{k}]",
                mesh.index(),
                primitive.index()
            )
        };
        // The crate hands out the default material for an index past the end.
        let Some(material) = mapping.material().index() else {
            bail!("{}.material names a material the file does not have", at());
        };
        for &variant in mapping.variants() {
            if variant as usize >= variants {
                bail!(
                    "{}.variants names variant {variant}, but the file declares {variants}",
                    at()
                );
            }
            out.push((variant as usize, material));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use crate::scene::assets::Uploads;
    use crate::scene::budget::Budget;

    /// A triangle in two primitives: material 0 by default, variant `red`
    /// gives the first material 1, `blue` gives both material 2.
    fn file(mappings: &str) -> String {
        format!(
            r#"{{"asset": {{"version": "2.0"}}, "extensionsUsed": ["KHR_materials_variants"],
            "extensions": {{"KHR_materials_variants": {{"variants": [{{"name": "red"}}, {{"name": "blue"}}]}}}},
            "buffers": [{{"byteLength": 36, "uri": "data:application/octet-stream;base64,AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAA"}}],
            "bufferViews": [{{"buffer": 0, "byteLength": 36}}],
            "accessors": [{{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]}}],
            "materials": [{{"name": "grey"}}, {{"name": "red"}}, {{"name": "blue"}}],
            "meshes": [{{"primitives": [
                {{"attributes": {{"POSITION": 0}}, "material": 0, "extensions": {{"KHR_materials_variants": {{"mappings": {mappings}}}}}}},
                {{"attributes": {{"POSITION": 0}}, "material": 0, "extensions": {{"KHR_materials_variants": {{"mappings": [{{"material": 2, "variants": [1]}}]}}}}}}]}}],
            "nodes": [{{"mesh": 0}}], "scenes": [{{"nodes": [0]}}], "scene": 0}}"#
        )
    }

    fn load(json: &str) -> anyhow::Result<crate::scene::Scene> {
        super::super::parse(json.as_bytes(), &Uploads::default(), &Budget::unlimited())
    }

    fn names(scene: &crate::scene::Scene) -> Vec<&str> {
        scene
            .shapes
            .iter()
            .map(|s| scene.materials[s.material()].name.as_str())
            .collect()
    }

    #[test]
    fn a_variant_gives_its_shapes_their_materials() {
        let scene = load(&file(
            r#"[{"material": 1, "variants": [0]}, {"material": 2, "variants": [1]}]"#,
        ))
        .unwrap();
        assert_eq!(scene.variant_names(), ["red", "blue"]);
        assert_eq!(
            names(&scene),
            ["grey", "grey"],
            "the default is the primitives' own"
        );
        let mut red = scene.clone();
        red.select_variant("red").unwrap();
        assert_eq!(names(&red), ["red", "grey"]);
        let mut blue = scene.clone();
        blue.select_variant("blue").unwrap();
        assert_eq!(names(&blue), ["blue", "blue"]);
        let e = format!("{:#}", scene.clone().select_variant("green").unwrap_err());
        assert!(e.contains("`green`") && e.contains("red, blue"), "{e}");
    }

    #[test]
    fn mappings_naming_what_the_file_lacks_are_refused() {
        let e = format!(
            "{:#}",
            load(&file(r#"[{"material": 7, "variants": [0]}]"#)).unwrap_err()
        );
        assert!(e.contains("mappings[0].material"), "{e}");
        let e = format!(
            "{:#}",
            load(&file(r#"[{"material": 1, "variants": [5]}]"#)).unwrap_err()
        );
        assert!(e.contains("variant 5") && e.contains("declares 2"), "{e}");
    }
}
