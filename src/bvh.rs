//! Bounding volume hierarchy over all primitives (triangles and spheres alike,
//! built from their boxes) with obvhs, flattened into the node layout that
//! shaders/bvh.wgsl traverses.
//!
//! Layout choice: obvhs' binary BVH (PLOC + reinsertion + leaf collapse)
//! rather than its 8-wide CWBVH, because its traversal is a plain stack loop
//! that runs unchanged on lavapipe, GL and discrete GPUs, while the CWBVH's
//! compressed nodes need per-lane child ordering and bit unpacking. The BVH2's
//! throughput is in docs/benchmarks.md (3.4 Grays/s on a Cornell box, 0.76 on
//! 1M triangles on an H100); a CWBVH traversal has not been measured against
//! it yet, so this choice is still open.

use crate::gpu::layout::GpuBvhNode;
use anyhow::{Result, bail};
use obvhs::BvhBuildParams;
use obvhs::aabb::Aabb;
use std::time::Duration;

/// The deepest tree the WGSL traversal stack can hold (`STACK_SIZE` there).
pub const MAX_DEPTH: usize = 64;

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
    let params = if boxes.len() > 500_000 {
        BvhBuildParams::fast_build()
    } else {
        BvhBuildParams::medium_build()
    };
    let bvh = obvhs::bvh2::builder::build_bvh2(boxes, params, &mut build_time);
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
}
