//! Geometry: triangles and spheres as primitives (three vec4 of geometry,
//! a `GpuPrimInfo`, per-vertex attributes), rebased to the camera in f64
//! before conversion to f32, and their arrays in BVH leaf order.

use super::instances::SharedMeshes;
use super::materials::MaterialTable;
use crate::scene::{Mesh, Scene, Shape};
use bytemuck::{Pod, Zeroable};
use glam::{DMat4, DVec3, Vec3, Vec3A};
use obvhs::aabb::Aabb;
use std::sync::Arc;

pub const PRIM_TRIANGLE: u32 = 0;
pub const PRIM_SPHERE: u32 = 1;
/// A placement of a shared mesh: its geometry is the world-to-object map,
/// `attributes` the root of the mesh's BVH and `material` the placement's.
pub const PRIM_INSTANCE: u32 = 2;
/// `PrimInfo.kind` holds the primitive kind in its low byte and, above it,
/// which per-vertex attributes the primitive stores (one vec4 each, in this
/// order, for each of its three vertices).
pub const PRIM_KIND_MASK: u32 = 0xff;
pub const ATTR_NORMAL: u32 = 1 << 8;
pub const ATTR_UV: u32 = 1 << 9;
pub const ATTR_COLOR: u32 = 1 << 10;
pub const ATTR_TANGENT: u32 = 1 << 13;
/// Surface flags, also in `PrimInfo.kind`: the traversal evaluates the
/// material's coverage at a hit, or ignores back-face hits.
pub const SURFACE_ALPHA_TESTED: u32 = 1 << 11;
pub const SURFACE_SINGLE_SIDED: u32 = 1 << 12;
pub const NO_ATTRIBUTES: u32 = u32::MAX;

/// `PrimInfo` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuPrimInfo {
    pub kind: u32,
    pub material: u32,
    /// First vec4 of the primitive's vertex attributes, or NO_ATTRIBUTES.
    pub attributes: u32,
    pub light_pmf: f32,
}

/// One primitive before BVH ordering.
pub(super) struct Prim {
    pub geometry: [[f32; 4]; 3],
    pub info: GpuPrimInfo,
    /// Per-vertex attribute vec4s of the three vertices (empty: none).
    pub attributes: Vec<[f32; 4]>,
    pub bounds: Aabb,
    /// Emitting area times pi times the luminance of the emission (0 = no light).
    pub power: f64,
}

/// A placement of a shared mesh (`SharedMeshes::meshes[mesh]`).
pub(super) struct Placement {
    pub mesh: usize,
    pub object_to_world: DMat4,
    pub material: usize,
}

/// The scene's top-level primitives before BVH ordering: world-space
/// triangles and spheres, and the placements of shared meshes.
pub(super) struct WorldPrimitives {
    pub prims: Vec<Prim>,
    pub placements: Vec<Placement>,
    pub sphere_count: usize,
}

pub(super) fn world_primitives(
    scene: &Scene,
    table: &MaterialTable,
    shared: &SharedMeshes,
    origin: DVec3,
) -> WorldPrimitives {
    let (emitted, flags) = (&table.emitted, &table.surface_flags);
    let mut prims: Vec<Prim> = Vec::with_capacity(scene.triangle_count());
    let mut placements = Vec::new();
    let mut sphere_count = 0;
    for shape in &scene.shapes {
        match shape {
            Shape::Mesh {
                mesh,
                object_to_world,
                material,
            } => match shared.index_of(Arc::as_ptr(mesh), flags[*material]) {
                // An emitting placement is its own light: it stays in world space.
                Some(mesh) if emitted[*material] == 0.0 => placements.push(Placement {
                    mesh,
                    object_to_world: *object_to_world,
                    material: *material,
                }),
                _ => {
                    let world = mesh.transformed(object_to_world);
                    let power = emitted[*material] * std::f64::consts::PI;
                    let surface = (*material, flags[*material]);
                    triangle_prims(&world, surface, origin, power, &mut prims);
                }
            },
            Shape::Sphere {
                object_to_world,
                material,
            } => {
                prims.push(sphere_prim(
                    object_to_world,
                    *material,
                    origin,
                    emitted[*material],
                ));
                sphere_count += 1;
            }
        }
    }
    WorldPrimitives {
        prims,
        placements,
        sphere_count,
    }
}

/// A sphere (the unit sphere under `object_to_world`); its geometry is the
/// world-to-object map.
fn sphere_prim(object_to_world: &DMat4, material: usize, origin: DVec3, emitted: f64) -> Prim {
    let m = DMat4::from_translation(-origin) * *object_to_world;
    let (lo, hi) = crate::scene::sphere_bounds(&m);
    // Round the box outwards so f32 conversion never shrinks it.
    let lo = lo.as_vec3() - lo.abs().as_vec3() * 1e-6;
    let hi = hi.as_vec3() + hi.abs().as_vec3() * 1e-6;
    Prim {
        geometry: affine_rows(&m.inverse()),
        info: GpuPrimInfo {
            kind: PRIM_SPHERE,
            material: material as u32,
            attributes: NO_ATTRIBUTES,
            light_pmf: 0.0,
        },
        attributes: Vec::new(),
        bounds: Aabb::new(Vec3A::from(lo), Vec3A::from(hi)),
        power: emitted * ellipsoid_area(&m) * std::f64::consts::PI,
    }
}

/// The primitive arrays the GPU reads, in BVH leaf order.
pub(super) struct LeafArrays {
    /// Three vec4 per primitive.
    pub geometry: Vec<[f32; 4]>,
    pub info: Vec<GpuPrimInfo>,
    pub attributes: Vec<[f32; 4]>,
    /// Each primitive's emitted power (0: not a light).
    pub power: Vec<f64>,
    /// Some primitive is alpha-tested.
    pub alpha_tests: bool,
}

/// The arrays of `ordered`, an instance's `attributes` pointing at its
/// mesh's root node (`blas_roots`); padded with one unused primitive when
/// empty, as wgpu rejects empty buffers.
pub(super) fn in_leaf_order(ordered: &[&Prim], blas_roots: &[u32]) -> LeafArrays {
    let mut geometry = Vec::with_capacity(3 * ordered.len().max(1));
    let mut info = Vec::with_capacity(ordered.len().max(1));
    let mut attributes = Vec::new();
    let mut power = Vec::with_capacity(ordered.len());
    for p in ordered {
        geometry.extend_from_slice(&p.geometry);
        let mut pi = p.info;
        if pi.kind == PRIM_INSTANCE {
            pi.attributes = blas_roots[pi.attributes as usize];
        } else if !p.attributes.is_empty() {
            pi.attributes = attributes.len() as u32;
            attributes.extend_from_slice(&p.attributes);
        }
        info.push(pi);
        power.push(p.power);
    }
    let alpha_tests = info.iter().any(|p| p.kind & SURFACE_ALPHA_TESTED != 0);
    if geometry.is_empty() {
        geometry.resize(3, [0.0; 4]);
        info.push(GpuPrimInfo::zeroed());
    }
    if attributes.is_empty() {
        attributes.push([0.0; 4]);
    }
    LeafArrays {
        geometry,
        info,
        attributes,
        power,
        alpha_tests,
    }
}

/// The triangles of `mesh` (positions relative to `origin`) in a material
/// with its surface flags, skipping degenerate ones; `power_per_area` is pi
/// times the emitted luminance.
pub(super) fn triangle_prims(
    mesh: &Mesh,
    (material, surface_flags): (usize, u32),
    origin: DVec3,
    power_per_area: f64,
    out: &mut Vec<Prim>,
) {
    let rebased: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| (*p - origin).as_vec3())
        .collect();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| rebased[i as usize]);
        // Area from the f64 positions: the f32 ones may have collapsed.
        let [pa, pb, pc] = t.map(|i| mesh.positions[i as usize]);
        let area = 0.5 * (pb - pa).cross(pc - pa).length();
        if !(area > 0.0) || (b - a).cross(c - a) == Vec3::ZERO {
            continue;
        }
        let v4 = |v: Vec3| [v.x, v.y, v.z, 0.0];
        let (flags, attributes) = vertex_attributes(mesh, t);
        out.push(Prim {
            geometry: [v4(a), v4(b), v4(c)],
            info: GpuPrimInfo {
                kind: PRIM_TRIANGLE | flags | surface_flags,
                material: material as u32,
                attributes: NO_ATTRIBUTES,
                light_pmf: 0.0,
            },
            attributes,
            bounds: Aabb::new(Vec3A::from(a.min(b).min(c)), Vec3A::from(a.max(b).max(c))),
            power: power_per_area * area,
        });
    }
}

/// The attribute flags and vec4s (three vertices) of triangle `t`.
fn vertex_attributes(mesh: &Mesh, t: &[u32; 3]) -> (u32, Vec<[f32; 4]>) {
    let mut flags = 0;
    if mesh.normals.is_some() {
        flags |= ATTR_NORMAL;
    }
    if mesh.uvs[0].is_some() || mesh.uvs[1].is_some() {
        flags |= ATTR_UV;
    }
    if mesh.colors.is_some() {
        flags |= ATTR_COLOR;
    }
    if mesh.tangents.is_some() {
        flags |= ATTR_TANGENT;
    }
    let mut out = Vec::new();
    if flags == 0 {
        return (0, out);
    }
    for &i in t {
        let i = i as usize;
        if let Some(n) = &mesh.normals {
            let n = n[i].as_vec3();
            out.push([n.x, n.y, n.z, 0.0]);
        }
        if flags & ATTR_UV != 0 {
            let uv = |set: usize| mesh.uvs[set].as_ref().map_or(glam::Vec2::ZERO, |u| u[i]);
            let (a, b) = (uv(0), uv(1));
            out.push([a.x, a.y, b.x, b.y]);
        }
        if let Some(c) = &mesh.colors {
            out.push(c[i].to_array());
        }
        if let Some(t) = &mesh.tangents {
            out.push(t[i].to_array());
        }
    }
    (flags, out)
}

/// The three rows (linear part | translation) of an affine map, as
/// `Affine` in shaders/geometry/affine.wgsl stores them.
pub(super) fn affine_rows(m: &DMat4) -> [[f32; 4]; 3] {
    let row = |i: usize| {
        [
            m.x_axis[i] as f32,
            m.y_axis[i] as f32,
            m.z_axis[i] as f32,
            m.w_axis[i] as f32,
        ]
    };
    [row(0), row(1), row(2)]
}

/// World bounds of an object-space box under `m`: the box of its eight
/// corners, rounded outwards so f32 conversion never shrinks it.
pub(super) fn transformed_box(m: &DMat4, lo: [f32; 3], hi: [f32; 3]) -> Aabb {
    let mut out_lo = DVec3::INFINITY;
    let mut out_hi = DVec3::NEG_INFINITY;
    for i in 0..8 {
        let pick = |axis: usize| {
            if i & (1 << axis) != 0 {
                hi[axis]
            } else {
                lo[axis]
            }
        };
        let p = m.transform_point3(DVec3::new(pick(0) as f64, pick(1) as f64, pick(2) as f64));
        out_lo = out_lo.min(p);
        out_hi = out_hi.max(p);
    }
    let pad = |v: DVec3| v.abs() * 1e-6 + 1e-30;
    let (a, b) = (out_lo - pad(out_lo), out_hi + pad(out_hi));
    Aabb::new(Vec3A::from(a.as_vec3()), Vec3A::from(b.as_vec3()))
}

/// Surface area of the unit sphere under `m`, by Knud Thomsen's formula on the
/// semi-axes (exact for spheres, within 1.1% for ellipsoids). Only used to pick
/// lights by power, where an approximation costs variance, not bias.
fn ellipsoid_area(m: &DMat4) -> f64 {
    let a = m.x_axis.truncate().length();
    let b = m.y_axis.truncate().length();
    let c = m.z_axis.truncate().length();
    let p = 1.6075;
    let mean = ((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0;
    4.0 * std::f64::consts::PI * mean.powf(1.0 / p)
}
