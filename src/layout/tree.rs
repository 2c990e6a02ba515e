//! The two-level tree: a top-level BVH over the world-space primitives and
//! the placements of shared meshes, each shared mesh's tree after it in the
//! same node array, in either node layout (src/bvh.rs builds them).

use super::BvhWidth;
use super::geometry::Prim;
use super::instances::BottomLevel;
use crate::bvh::{self, GpuBvhNode};
use anyhow::{Result, bail};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::node::CwBvhNode;
use std::time::Duration;

/// The nodes of the scene's BVH (binding 0), in the layout the kernels are
/// specialised for (shader def WIDE_BVH).
pub enum BvhNodes {
    Binary(Vec<GpuBvhNode>),
    Wide(Vec<CwBvhNode>),
}

impl BvhNodes {
    pub fn bytes(&self) -> &[u8] {
        match self {
            BvhNodes::Binary(nodes) => bytemuck::cast_slice(nodes),
            BvhNodes::Wide(nodes) => bytemuck::cast_slice(nodes),
        }
    }

    pub fn is_wide(&self) -> bool {
        matches!(self, BvhNodes::Wide(_))
    }
}

/// The built trees and the primitives in their leaf order.
pub(super) struct Trees<'a> {
    pub nodes: BvhNodes,
    pub ordered: Vec<&'a Prim>,
    /// The root node of each shared mesh's tree.
    pub blas_roots: Vec<u32>,
    pub build_time: Duration,
}

/// The trees in the layout `width` asks for; a wide tree too deep for its
/// traversal's stack (degenerate geometry) falls back to the binary one,
/// which holds twice as many levels.
pub(super) fn build<'a>(
    prims: &'a [Prim],
    bottom: &'a [BottomLevel],
    width: BvhWidth,
) -> Result<Trees<'a>> {
    let blases: Vec<&[Prim]> = bottom.iter().map(|b| b.prims.as_slice()).collect();
    let mut build_time = Duration::ZERO;
    if width == BvhWidth::Wide {
        match two_level_wide(prims, &blases, &mut build_time) {
            Ok((nodes, ordered, blas_roots)) => {
                return Ok(Trees {
                    nodes: BvhNodes::Wide(nodes),
                    ordered,
                    blas_roots,
                    build_time,
                });
            }
            Err(e) => tracing::warn!("{e:#}: falling back to the binary BVH"),
        }
    }
    let (nodes, ordered, blas_roots) = two_level_bvh(prims, &blases, &mut build_time)?;
    Ok(Trees {
        nodes: BvhNodes::Binary(nodes),
        ordered,
        blas_roots,
        build_time,
    })
}

/// The binary BVH over the world-space primitives and instances, followed
/// by each instanced mesh's tree (node and primitive indices offset to
/// their place in the shared arrays); the primitives in leaf order; and
/// each instanced mesh's root node.
fn two_level_bvh<'a>(
    prims: &'a [Prim],
    blases: &[&'a [Prim]],
    build_time: &mut Duration,
) -> Result<(Vec<GpuBvhNode>, Vec<&'a Prim>, Vec<u32>)> {
    let boxes: Vec<Aabb> = prims.iter().map(|p| p.bounds).collect();
    let top = bvh::build(&boxes)?;
    *build_time += top.build_time;
    let mut nodes = top.nodes.clone();
    let mut ordered: Vec<&Prim> = top.order.iter().map(|&i| &prims[i as usize]).collect();
    let mut blas_roots = Vec::with_capacity(blases.len());
    let mut deepest_blas = 0;
    for local in blases {
        let boxes: Vec<Aabb> = local.iter().map(|p| p.bounds).collect();
        let tree = bvh::build(&boxes)?;
        *build_time += tree.build_time;
        let (node_base, prim_base) = (nodes.len() as u32, ordered.len() as u32);
        blas_roots.push(node_base);
        deepest_blas = deepest_blas.max(bvh::tree_depth(&tree.nodes));
        nodes.extend(tree.nodes.iter().map(|n| GpuBvhNode {
            first: n.first
                + if n.prim_count > 0 {
                    prim_base
                } else {
                    node_base
                },
            ..*n
        }));
        ordered.extend(tree.order.iter().map(|&i| &local[i as usize]));
    }
    // Traversal holds the top-level path, a leaf's instances and one BLAS path.
    let widest_leaf = top.nodes.iter().map(|n| n.prim_count).max().unwrap_or(0) as usize;
    let stack_need = bvh::tree_depth(&top.nodes) + widest_leaf + deepest_blas;
    if !blases.is_empty() && stack_need > bvh::MAX_DEPTH {
        bail!(
            "the two-level BVH needs {stack_need} stack entries, more than the traversal's {}",
            bvh::MAX_DEPTH
        );
    }
    Ok((nodes, ordered, blas_roots))
}

/// The same two levels as wide trees: the top tree, then each instanced
/// mesh's tree with its child and primitive bases offset.
fn two_level_wide<'a>(
    prims: &'a [Prim],
    blases: &[&'a [Prim]],
    build_time: &mut Duration,
) -> Result<(Vec<CwBvhNode>, Vec<&'a Prim>, Vec<u32>)> {
    let boxes: Vec<Aabb> = prims.iter().map(|p| p.bounds).collect();
    let top = bvh::build_wide(&boxes)?;
    *build_time += top.build_time;
    let mut ordered: Vec<&Prim> = top.order.iter().map(|&i| &prims[i as usize]).collect();
    let top_depth = bvh::wide_tree_depth(&top.nodes);
    let mut nodes = top.nodes;
    let mut blas_roots = Vec::with_capacity(blases.len());
    let mut deepest_blas = 0;
    for local in blases {
        let boxes: Vec<Aabb> = local.iter().map(|p| p.bounds).collect();
        let tree = bvh::build_wide(&boxes)?;
        *build_time += tree.build_time;
        let (node_base, prim_base) = (nodes.len() as u32, ordered.len() as u32);
        blas_roots.push(node_base);
        deepest_blas = deepest_blas.max(bvh::wide_tree_depth(&tree.nodes));
        nodes.extend(tree.nodes.iter().map(|n| CwBvhNode {
            child_base_idx: n.child_base_idx + node_base,
            primitive_base_idx: n.primitive_base_idx + prim_base,
            ..*n
        }));
        ordered.extend(tree.order.iter().map(|&i| &local[i as usize]));
    }
    // Entering an instance pushes the rest of its leaf, the rest of the
    // node group and the way back to the top level.
    let stack_need = top_depth + 3 + deepest_blas;
    if !blases.is_empty() && stack_need > bvh::MAX_WIDE_DEPTH {
        bail!(
            "the two-level wide BVH needs {stack_need} stack entries, more than the traversal's {}",
            bvh::MAX_WIDE_DEPTH
        );
    }
    Ok((nodes, ordered, blas_roots))
}
