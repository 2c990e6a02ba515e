//! Bounding volume hierarchies over all primitives (triangles and spheres
//! alike, built from their boxes) with obvhs, in the node layouts that
//! shaders/bvh.wgsl traverses:
//!
//! - binary (obvhs' BVH2: PLOC + reinsertion + leaf collapse), walked with a
//!   short stack testing both children at their parent;
//! - 8-wide compressed (obvhs' CWBVH, Ylitie et al. 2017: 80-byte nodes with
//!   child boxes quantised to 8 bits, children ordered per ray octant).
//!
//! Either serves both levels of an instanced scene (src/layout/tree.rs).
//! docs/benchmarks.md compares them ("BVH layouts"): the wide tree, the
//! default, traces every kind of ray faster on lavapipe and on the H100.

use anyhow::{Result, bail};
use bytemuck::{Pod, Zeroable};
use obvhs::BvhBuildParams;
use obvhs::aabb::Aabb;
use obvhs::cwbvh::node::CwBvhNode;
use std::time::Duration;

/// The deepest tree the WGSL traversal stack can hold (`STACK_SIZE` there).
pub const MAX_DEPTH: usize = 64;
/// The deepest wide tree its traversal stack can hold (`WIDE_STACK_SIZE`):
/// each level pushes at most one group of children.
pub const MAX_WIDE_DEPTH: usize = 32;
/// obvhs' limit: a leaf's primitive count is stored in 3 unary bits.
const MAX_WIDE_LEAF: u32 = 3;

/// `BvhNode` in shaders/scene.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuBvhNode {
    pub min: [f32; 3],
    pub prim_count: u32,
    pub max: [f32; 3],
    pub first: u32,
}

pub struct Bvh {
    pub nodes: Vec<GpuBvhNode>,
    /// Leaf order: slot i of the GPU primitive arrays holds input primitive order[i].
    pub order: Vec<u32>,
    pub build_time: Duration,
}

pub fn build(boxes: &[Aabb]) -> Result<Bvh> {
    if boxes.is_empty() {
        // An inverted root box that every ray misses.
        let empty = GpuBvhNode {
            min: [f32::INFINITY; 3],
            prim_count: 0,
            max: [f32::NEG_INFINITY; 3],
            first: 0,
        };
        return Ok(Bvh {
            nodes: vec![empty],
            order: Vec::new(),
            build_time: Duration::ZERO,
        });
    }
    let mut build_time = Duration::ZERO;
    let bvh = obvhs::bvh2::builder::build_bvh2(boxes, build_params(boxes.len()), &mut build_time);
    let nodes: Vec<GpuBvhNode> = bvh
        .nodes
        .iter()
        .map(|n| GpuBvhNode {
            min: n.aabb.min.into(),
            prim_count: n.prim_count,
            max: n.aabb.max.into(),
            first: n.first_index,
        })
        .collect();
    let depth = tree_depth(&nodes);
    if depth > MAX_DEPTH {
        bail!("BVH depth {depth} exceeds the traversal stack ({MAX_DEPTH})");
    }
    Ok(Bvh {
        nodes,
        order: bvh.primitive_indices,
        build_time,
    })
}

/// Big scenes trade some tree quality for build time.
fn build_params(primitives: usize) -> BvhBuildParams {
    if primitives > 500_000 {
        BvhBuildParams::fast_build()
    } else {
        BvhBuildParams::medium_build()
    }
}

pub struct WideBvh {
    pub nodes: Vec<CwBvhNode>,
    /// Leaf order: slot i of the GPU primitive arrays holds input primitive order[i].
    pub order: Vec<u32>,
    pub build_time: Duration,
}

pub fn build_wide(boxes: &[Aabb]) -> Result<WideBvh> {
    if boxes.is_empty() {
        // A node without children: every ray misses.
        return Ok(WideBvh {
            nodes: vec![CwBvhNode::default()],
            order: Vec::new(),
            build_time: Duration::ZERO,
        });
    }
    let mut build_time = Duration::ZERO;
    let params = BvhBuildParams {
        max_prims_per_leaf: MAX_WIDE_LEAF,
        ..build_params(boxes.len())
    };
    let bvh = obvhs::cwbvh::builder::build_cwbvh(boxes, params, &mut build_time);
    let depth = wide_tree_depth(&bvh.nodes);
    if depth > MAX_WIDE_DEPTH {
        bail!("wide BVH depth {depth} exceeds the traversal stack ({MAX_WIDE_DEPTH})");
    }
    Ok(WideBvh {
        nodes: bvh.nodes,
        order: bvh.primitive_indices,
        build_time,
    })
}

/// Number of nodes on the longest root-to-leaf path of a wide tree.
pub fn wide_tree_depth(nodes: &[CwBvhNode]) -> usize {
    let mut deepest = 0;
    let mut stack = vec![(0usize, 1usize)];
    while let Some((i, d)) = stack.pop() {
        deepest = deepest.max(d);
        let n = &nodes[i];
        for child in (0..8).filter(|&c| !n.is_leaf(c)) {
            stack.push((n.child_node_index(child) as usize, d + 1));
        }
    }
    deepest
}

/// Number of nodes on the longest root-to-leaf path.
pub fn tree_depth(nodes: &[GpuBvhNode]) -> usize {
    let mut deepest = 0;
    let mut stack = vec![(0usize, 1usize)];
    while let Some((i, d)) = stack.pop() {
        deepest = deepest.max(d);
        let n = &nodes[i];
        if n.prim_count == 0 && nodes.len() > 1 {
            stack.push((n.first as usize, d + 1));
            stack.push((n.first as usize + 1, d + 1));
        }
    }
    deepest
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3A;

    #[test]
    fn every_primitive_lands_in_exactly_one_leaf_inside_its_parent_boxes() {
        let boxes: Vec<Aabb> = (0..1000)
            .map(|i| {
                let p = Vec3A::new((i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32);
                Aabb::new(p, p + Vec3A::splat(0.5))
            })
            .collect();
        let bvh = build(&boxes).unwrap();
        let mut seen = vec![0u32; boxes.len()];
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let n = bvh.nodes[i];
            if n.prim_count > 0 {
                for slot in n.first..n.first + n.prim_count {
                    let prim = bvh.order[slot as usize] as usize;
                    seen[prim] += 1;
                    let b = boxes[prim];
                    assert!(
                        Vec3A::from(n.min).cmple(b.min).all()
                            && Vec3A::from(n.max).cmpge(b.max).all()
                    );
                }
            } else {
                stack.extend([n.first as usize, n.first as usize + 1]);
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
        assert!(tree_depth(&bvh.nodes) <= MAX_DEPTH);
    }

    /// The wide tree's dequantised child boxes hold their primitives (the
    /// quantisation rounds outwards), and each primitive is in one leaf.
    #[test]
    fn wide_leaves_hold_every_primitive_once_inside_their_quantised_boxes() {
        for count in [1usize, 2, 7, 1000] {
            let boxes: Vec<Aabb> = (0..count)
                .map(|i| {
                    let p = Vec3A::new(
                        (i % 10) as f32,
                        ((i / 10) % 10) as f32,
                        (i / 100) as f32 * 3.7,
                    );
                    Aabb::new(p, p + Vec3A::new(0.5, 0.25, 1.5))
                })
                .collect();
            let bvh = build_wide(&boxes).unwrap();
            let mut seen = vec![0u32; count];
            let mut stack = vec![0usize];
            while let Some(i) = stack.pop() {
                let n = &bvh.nodes[i];
                for child in (0..8).filter(|&c| !n.is_child_empty(c)) {
                    let b = n.child_aabb(child);
                    if !n.is_leaf(child) {
                        let index = n.child_node_index(child) as usize;
                        let inner = bvh.nodes[index].aabb();
                        assert!(b.min.cmple(inner.min + 1e-4).all());
                        stack.push(index);
                        continue;
                    }
                    let (first, prims) = n.child_primitives(child);
                    for slot in first..first + prims {
                        let prim = bvh.order[slot as usize] as usize;
                        seen[prim] += 1;
                        assert!(
                            b.min.cmple(boxes[prim].min).all()
                                && b.max.cmpge(boxes[prim].max).all(),
                            "{count} boxes: child box {b:?} misses primitive {prim} {:?}",
                            boxes[prim]
                        );
                    }
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{count} boxes: {seen:?}");
            assert!(wide_tree_depth(&bvh.nodes) <= MAX_WIDE_DEPTH);
        }
    }
}
