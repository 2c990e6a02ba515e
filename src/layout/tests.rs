//! The layout's structs and constants against their WGSL twins, read from
//! the composed shaders (src/gpu/reflect.rs).

use super::*;
use crate::bvh::{self, GpuBvhNode};
use crate::gpu::reflect::Reflected;
use crate::gpu::shaders::ShaderDef;
use crate::{rust_constants, rust_layout};

/// Each module that declares twins, composed on its own.
fn module(path: &str) -> Reflected {
    Reflected::module(path, &[ShaderDef::Flag("WIDE_BVH")])
}

#[test]
fn structs_match_their_wgsl_twins() {
    let twins = [
        (
            "scene.wgsl",
            "BvhNode",
            rust_layout!(GpuBvhNode { min = "bmin", prim_count, max = "bmax", first }),
        ),
        (
            "scene.wgsl",
            "PrimInfo",
            rust_layout!(GpuPrimInfo {
                kind,
                material,
                attributes,
                light_pmf
            }),
        ),
        (
            "material.wgsl",
            "MaterialRecord",
            rust_layout!(GpuMaterial {
                base,
                kind,
                emission,
                ior,
                specular_color,
                specular,
                metallic,
                alpha,
                opacity,
                alpha_cutoff,
                transmission,
                transmission_texture,
                flags,
                textures,
                absorption,
                volume,
            }),
        ),
        (
            "material.wgsl",
            "MaterialLayers",
            rust_layout!(GpuMaterialLayers {
                clearcoat,
                clearcoat_alpha,
                clearcoat_texture,
                clearcoat_roughness_texture,
                clearcoat_normal_texture,
                specular_texture,
                specular_color_texture,
            }),
        ),
        (
            "material.wgsl",
            "Material",
            rust_layout!(GpuShadedMaterial {
                base,
                kind,
                emission,
                ior,
                specular_color,
                specular,
                metallic,
                alpha,
                transmission,
                clearcoat,
                absorption,
                volume,
                coat_normal,
                clearcoat_alpha,
            }),
        ),
        (
            "scene.wgsl",
            "TextureSlot",
            rust_layout!(GpuTextureSlot {
                offset,
                width,
                height,
                flags,
                row_u,
                row_v
            }),
        ),
        (
            "scene.wgsl",
            "LightEntry",
            rust_layout!(GpuLight { cdf, prim }),
        ),
        (
            "scene.wgsl",
            "PunctualLight",
            rust_layout!(GpuPunctualLight {
                position,
                kind,
                direction,
                range,
                intensity,
                pmf,
                cone_scale,
                cone_offset,
            }),
        ),
        (
            "camera.wgsl",
            "Camera",
            rust_layout!(GpuCamera {
                origin,
                lens_radius,
                right,
                focus_distance,
                up,
                forward
            }),
        ),
        (
            "environment.wgsl",
            "Environment",
            rust_layout!(GpuEnvironment {
                color,
                kind,
                rotation,
                width,
                height,
                sampled
            }),
        ),
        (
            "integrator/frame.wgsl",
            "FrameParams",
            rust_layout!(GpuFrameParams {
                camera,
                environment,
                width,
                height,
                band_start,
                band_rows,
                sample_offset,
                samples_per_pass,
                seed,
                max_depth,
                light_count,
                rr_start,
                active_pixels,
                sample_lanes,
            }),
        ),
    ];
    for (path, name, rust) in twins {
        assert_eq!(
            module(path).struct_layout(None, name),
            rust,
            "{path}: {name}: WGSL (left) and Rust (right) differ"
        );
    }
}

#[test]
fn constants_match_their_wgsl_twins() {
    module("scene.wgsl").assert_constants(
        None,
        &rust_constants![
            PRIM_TRIANGLE,
            PRIM_SPHERE,
            PRIM_INSTANCE,
            PRIM_KIND_MASK,
            ATTR_NORMAL,
            ATTR_UV,
            ATTR_COLOR,
            ATTR_TANGENT,
            SURFACE_ALPHA_TESTED,
            SURFACE_SINGLE_SIDED,
            NO_ATTRIBUTES,
            PUNCTUAL_LIGHT,
            PUNCTUAL_POINT,
            PUNCTUAL_SPOT,
            PUNCTUAL_DIRECTIONAL,
        ],
    );
    module("material.wgsl").assert_constants(
        None,
        &rust_constants![
            MAT_DIFFUSE,
            MAT_MIRROR,
            MAT_MIRROR_SCHLICK,
            MAT_DIELECTRIC,
            MAT_GLTF_PBR,
            MATERIAL_EMISSION_VERTEX_COLORED,
            NO_TEXTURE,
        ],
    );
    module("environment.wgsl").assert_constants(None, &rust_constants![ENV_CONSTANT, ENV_MAP]);
    // The traversal's stacks hold the depths the builders check against,
    // and a wide node is the CWBVH node obvhs writes.
    let wide_node = std::mem::size_of::<obvhs::cwbvh::node::CwBvhNode>() as u64;
    module("bvh.wgsl").assert_constants(
        None,
        &[
            ("STACK_SIZE", bvh::MAX_DEPTH as u64),
            ("WIDE_STACK_SIZE", bvh::MAX_WIDE_DEPTH as u64),
            ("WIDE_NODE_VEC4S", wide_node / 16),
        ],
    );
}

/// The comparison sees a difference: a Rust struct with its fields in
/// another order than its twin's fails it.
#[test]
fn a_reordered_struct_does_not_match() {
    #[repr(C)]
    struct Swapped {
        material: u32,
        kind: u32,
        attributes: u32,
        light_pmf: f32,
    }
    let swapped = rust_layout!(Swapped {
        material,
        kind,
        attributes,
        light_pmf
    });
    assert_ne!(
        module("scene.wgsl").struct_layout(None, "PrimInfo"),
        swapped
    );
}

/// A buffer over the device's storage binding is named in the error the
/// server answers at submission (422) and the upload would raise.
#[test]
fn a_buffer_over_the_storage_binding_is_named() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell_box.json");
    let (scene, _) = crate::scene::load_scene(std::path::Path::new(path)).unwrap();
    let layout = super::build(&scene).unwrap();
    let largest = layout
        .storage_buffers()
        .iter()
        .map(|(_, bytes)| bytes.len() as u64)
        .max()
        .unwrap();
    assert!(layout.check_binding(largest, "a device").is_ok());
    let refused = format!(
        "{:#}",
        layout.check_binding(largest - 1, "a device").unwrap_err()
    );
    assert!(
        refused.contains("one storage binding of a device holds"),
        "{refused}"
    );
}
