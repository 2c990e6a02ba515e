//! Instances: meshes placed several times, stored once in object space
//! under a bottom-level BVH of their own when that is worth it, and one
//! top-level primitive per placement.

use super::geometry::GpuPrimInfo;
use super::geometry::{
    PRIM_INSTANCE, Placement, Prim, affine_rows, transformed_box, triangle_prims,
};
use super::materials::MaterialTable;
use crate::scene::{Mesh, Scene, Shape};
use glam::{DMat4, DVec3};
use obvhs::aabb::Aabb;
use std::collections::HashMap;
use std::sync::Arc;

/// Which meshes placed several times are stored once, under a two-level
/// BVH, rather than as a world-space copy per placement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Instancing {
    /// Those whose copies would hold at least `MIN_TRIANGLES_SAVED`
    /// triangles, and only when together they save at least
    /// `MIN_SHARE_SAVED` of the scene's triangles: the second level costs
    /// speed, so only a large saving of memory pays for it
    /// (docs/benchmarks.md, "Instancing").
    #[default]
    WhenWorthwhile,
    Always,
    Never,
}

pub const MIN_TRIANGLES_SAVED: usize = 4096;
pub const MIN_SHARE_SAVED: f64 = 0.75;

/// The meshes stored once, each with the surface flags of its placements'
/// material (one bottom-level BVH per pair), in first-use order.
pub(super) struct SharedMeshes<'a> {
    pub meshes: Vec<(&'a Mesh, u32)>,
    index: HashMap<(*const Mesh, u32), usize>,
}

impl<'a> SharedMeshes<'a> {
    pub fn choose(scene: &'a Scene, table: &MaterialTable, instancing: Instancing) -> Self {
        let meshes = instanced_meshes(scene, &table.emitted, &table.surface_flags, instancing);
        let index = meshes
            .iter()
            .enumerate()
            .map(|(i, &(m, f))| ((std::ptr::from_ref(m), f), i))
            .collect();
        SharedMeshes { meshes, index }
    }

    /// Which shared mesh `mesh` under surface flags `flags` is, if shared.
    pub fn index_of(&self, mesh: *const Mesh, flags: u32) -> Option<usize> {
        self.index.get(&(mesh, flags)).copied()
    }
}

/// A shared mesh's primitives in its object space, and their box.
pub(super) struct BottomLevel {
    pub prims: Vec<Prim>,
    pub bounds: Aabb,
}

pub(super) fn bottom_levels(shared: &SharedMeshes) -> Vec<BottomLevel> {
    shared
        .meshes
        .iter()
        .map(|&(mesh, surface_flags)| {
            let mut prims = Vec::new();
            triangle_prims(mesh, (0, surface_flags), DVec3::ZERO, 0.0, &mut prims);
            let bounds = prims.iter().fold(Aabb::empty(), |b, p| b.union(&p.bounds));
            BottomLevel { prims, bounds }
        })
        .collect()
}

/// One top-level primitive per placement of a non-empty shared mesh: its
/// geometry is the world-to-object map, `attributes` the mesh's index
/// (the root node of its tree once the trees are built).
pub(super) fn placement_prims(
    placements: &[Placement],
    bottom: &[BottomLevel],
    origin: DVec3,
) -> Vec<Prim> {
    placements
        .iter()
        .filter(|p| !bottom[p.mesh].prims.is_empty())
        .map(|p| {
            let bounds = &bottom[p.mesh].bounds;
            let m = DMat4::from_translation(-origin) * p.object_to_world;
            Prim {
                geometry: affine_rows(&m.inverse()),
                info: GpuPrimInfo {
                    kind: PRIM_INSTANCE,
                    material: p.material as u32,
                    attributes: p.mesh as u32,
                    light_pmf: 0.0,
                },
                attributes: Vec::new(),
                bounds: transformed_box(&m, bounds.min.into(), bounds.max.into()),
                power: 0.0,
            }
        })
        .collect()
}

/// Meshes placed more than once without emission (an emitting placement is
/// its own light and stays in world space), with the surface flags of the
/// placements' materials (one bottom-level BVH per pair), in first-use
/// order, as `instancing` chooses them. Everything else is flattened.
fn instanced_meshes<'a>(
    scene: &'a Scene,
    emitted: &[f64],
    flags: &[u32],
    instancing: Instancing,
) -> Vec<(&'a Mesh, u32)> {
    let mut uses: HashMap<(*const Mesh, u32), usize> = HashMap::new();
    let mut order = Vec::new();
    for shape in &scene.shapes {
        if let Shape::Mesh { mesh, material, .. } = shape
            && emitted[*material] == 0.0
        {
            let n = uses
                .entry((Arc::as_ptr(mesh), flags[*material]))
                .or_insert(0);
            if *n == 0 {
                order.push((mesh.as_ref(), flags[*material]));
            }
            *n += 1;
        }
    }
    let saved =
        |&(m, f): &(&Mesh, u32)| (uses[&(std::ptr::from_ref(m), f)] - 1) * m.triangles.len();
    match instancing {
        Instancing::Never => order.clear(),
        Instancing::Always => order.retain(|c| saved(c) > 0),
        Instancing::WhenWorthwhile => {
            order.retain(|c| saved(c) >= MIN_TRIANGLES_SAVED);
            let total: usize = order.iter().map(saved).sum();
            if (total as f64) < MIN_SHARE_SAVED * scene.triangle_count() as f64 {
                order.clear();
            }
        }
    }
    order
}
