#define_import_path caustic::bvh

#import caustic::math::F32_MAX
#import caustic::scene::{bvh_nodes, prim_geometry, prim_info, prim_affine, PRIM_TRIANGLE, PRIM_INSTANCE, PRIM_KIND_MASK, SURFACE_ALPHA_TESTED, SURFACE_SINGLE_SIDED, NO_INSTANCE}
#import caustic::coverage::surface_present
#import caustic::geometry::triangle::intersect_triangle
#import caustic::geometry::affine::{Affine, affine_point, affine_vector}
#import caustic::geometry::sphere::intersect_sphere

// Binary BVHs (obvhs PLOC builds, see src/bvh.rs) traversed with a short
// stack, testing both children at their parent and descending into the
// nearer first; or 8-wide compressed BVHs (WIDE_BVH, `traverse_wide` below,
// the default: faster on lavapipe and the H100), at both levels alike. Two
// levels: the top tree's leaves hold world-space triangles and spheres and
// instances of shared meshes, each of which has its own tree in object
// space (src/layout/instances.rs). Shader defs compile in the instance
// walk (INSTANCES) and the alpha tests (ALPHA_TESTS) only for scenes that
// have them: lavapipe ran this loop much slower with them always in
// (docs/benchmarks.md).
const STACK_SIZE: u32 = 64u;
const NO_HIT: u32 = 0xffffffffu;
// A stack entry with this bit set is an instance to enter, not a node.
const INSTANCE_ENTRY: u32 = 0x80000000u;

struct Hit {
    t: f32,
    prim: u32,
    // Barycentrics (b1, b2) of a triangle hit; unused for spheres.
    bary: vec2f,
    // The instance primitive whose mesh `prim` belongs to, or NO_INSTANCE
    // for world-space primitives.
    instance: u32,
}

// Reciprocal direction with zeros replaced by a tiny value, so the slab test
// never computes 0 * inf.
fn safe_inverse(d: vec3f) -> vec3f {
    let tiny = vec3f(1e-30);
    let s = select(vec3f(-1.0), vec3f(1.0), d >= vec3f(0.0));
    return 1.0 / select(d, s * tiny, abs(d) < tiny);
}

// Entry distance of the ray into the box, or F32_MAX if it misses before t_max.
// The exit distance is widened by 2 gamma(3) as in Ize, "Robust BVH Ray
// Traversal", so rounding never culls a box the ray grazes.
fn ray_box(o: vec3f, inv_d: vec3f, bmin: vec3f, bmax: vec3f, t_max: f32) -> f32 {
    let t0 = (bmin - o) * inv_d;
    let t1 = (bmax - o) * inv_d;
    let tn = min(t0, t1);
    let tf = max(t0, t1);
    let t_enter = max(max(tn.x, tn.y), max(tn.z, 0.0));
    let t_exit = min(min(tf.x, tf.y), min(tf.z, t_max)) * 1.0000004;
    return select(F32_MAX, t_enter, t_enter <= t_exit);
}

// Whether the ray being traced is a camera ray, which alone misses
// single-sided surfaces from behind (trace_closest sets it).
var<private> tracing_camera_ray: bool;

// A primitive's PrimInfo.kind for the walk. Where every primitive is a
// plain triangle (TRIANGLES_ONLY: no spheres, instances or alpha tests),
// only a camera ray needs it (single-sided culling): other rays skip a load
// per primitive tested.
fn prim_flags(prim: u32) -> u32 {
#ifdef TRIANGLES_ONLY
    if (!tracing_camera_ray) {
        return PRIM_TRIANGLE;
    }
#endif
    return prim_info[prim].kind;
}

// (t, b1, b2) of the nearest hit in (0, t_max) of a triangle or sphere
// (`flags`: PrimInfo.kind), t < 0 for a miss. A single-sided triangle is
// missed from behind by camera rays: glTF's back-face culling, and in an
// instance's object space too, whose map keeps the front side. Every other
// ray sees both sides, so a one-sided surface still blocks light.
fn intersect_prim(prim: u32, flags: u32, o: vec3f, d: vec3f, t_max: f32) -> vec3f {
    let g0 = prim_geometry[3u * prim];
    let g1 = prim_geometry[3u * prim + 1u];
    let g2 = prim_geometry[3u * prim + 2u];
    let cull_back = tracing_camera_ray && (flags & SURFACE_SINGLE_SIDED) != 0u;
#ifdef TRIANGLES_ONLY
    return intersect_triangle(o, d, g0.xyz, g1.xyz, g2.xyz, t_max, cull_back);
#else
    if ((flags & PRIM_KIND_MASK) == PRIM_TRIANGLE) {
        return intersect_triangle(o, d, g0.xyz, g1.xyz, g2.xyz, t_max, cull_back);
    }
    return vec3f(intersect_sphere(o, d, Affine(g0, g1, g2), t_max), 0.0, 0.0);
#endif
}

// Whether a hit on `prim` counts: an alpha-tested surface may be absent
// there. Compiled in only for scenes with such surfaces.
fn hit_counts(prim: u32, flags: u32, instance: u32, bary: vec2f, o: vec3f, d: vec3f) -> bool {
#ifdef ALPHA_TESTS
    return (flags & SURFACE_ALPHA_TESTED) == 0u || surface_present(prim, instance, bary, o, d);
#else
    return true;
#endif
}

// Records a hit on `prim` nearer than `hit` (in the frame of the tree
// walked: o, d); false when there is none.
fn closer_hit(prim: u32, flags: u32, instance: u32, o: vec3f, d: vec3f, hit: ptr<function, Hit>) -> bool {
    let r = intersect_prim(prim, flags, o, d, (*hit).t);
    if (r.x > 0.0 && hit_counts(prim, flags, instance, r.yz, o, d)) {
        *hit = Hit(r.x, prim, r.yz, instance);
        return true;
    }
    return false;
}

// Walks the trees; with `any_hit` it returns at the first hit (shadow rays).
// Shader def BRUTE_FORCE_TRAVERSAL tests every primitive instead (the
// benchmark's measure of what the BVH buys; its layout has no instances).
fn traverse(o_world: vec3f, d_world: vec3f, t_max: f32, any_hit: bool) -> Hit {
    var hit = Hit(t_max, NO_HIT, vec2f(0.0), NO_INSTANCE);
#ifdef BRUTE_FORCE_TRAVERSAL
    for (var prim = 0u; prim < arrayLength(&prim_info); prim++) {
        let flags = prim_flags(prim);
        let r = intersect_prim(prim, flags, o_world, d_world, hit.t);
        if (r.x > 0.0 && hit_counts(prim, flags, NO_INSTANCE, r.yz, o_world, d_world)) {
            hit = Hit(r.x, prim, r.yz, NO_INSTANCE);
            if (any_hit) {
                return hit;
            }
        }
    }
    return hit;
#else
#ifdef WIDE_BVH
    return traverse_wide(o_world, d_world, t_max, any_hit);
#else
    // The ray in the frame of the tree being walked. An instance maps it
    // without normalising the direction, so t means the same at both levels.
    var o = o_world;
    var d = d_world;
    var inv_d = safe_inverse(d);
    var instance = NO_INSTANCE;
    // Stack depth at which the instance's tree is exhausted.
    var instance_sp = 0u;
    var stack: array<u32, STACK_SIZE>;
    var sp = 0u;
    let root = bvh_nodes[0];
    if (ray_box(o, inv_d, root.bmin, root.bmax, hit.t) == F32_MAX) {
        return hit;
    }
    var node = 0u;
    var n = root;
    loop {
        // Inner nodes until this ray reaches a leaf ("while-while", Aila and
        // Laine 2009): a warp's rays then test their leaves together. The
        // child descended into is kept, not loaded again.
        var reached_leaf = true;
        while (n.prim_count == 0u) {
            let left = n.first;
            let right = n.first + 1u;
            let a = bvh_nodes[left];
            let b = bvh_nodes[right];
            let ta = ray_box(o, inv_d, a.bmin, a.bmax, hit.t);
            let tb = ray_box(o, inv_d, b.bmin, b.bmax, hit.t);
            if (ta == F32_MAX && tb == F32_MAX) {
                reached_leaf = false;
                break;
            }
            let left_first = ta <= tb;
            if (ta != F32_MAX && tb != F32_MAX && sp < STACK_SIZE) {
                // Visit the nearer child now, the other later.
                stack[sp] = select(left, right, left_first);
                sp++;
            }
            if ((ta != F32_MAX && left_first) || tb == F32_MAX) {
                n = a;
            } else {
                n = b;
            }
        }
        if (reached_leaf) {
            for (var i = 0u; i < n.prim_count; i++) {
                let prim = n.first + i;
                let flags = prim_flags(prim);
                let kind = flags & PRIM_KIND_MASK;
#ifdef INSTANCES
                if (kind == PRIM_INSTANCE) {
                    // Entered when popped, after the rest of this leaf.
                    if (sp < STACK_SIZE) {
                        stack[sp] = prim | INSTANCE_ENTRY;
                        sp++;
                    }
                    continue;
                }
#endif
                if (closer_hit(prim, flags, instance, o, d, &hit) && any_hit) {
                    return hit;
                }
            }
        }
#ifdef INSTANCES
        // The next node: leave an exhausted instance, enter a popped one.
        var next = NO_HIT;
        loop {
            if (instance != NO_INSTANCE && sp == instance_sp) {
                o = o_world;
                d = d_world;
                inv_d = safe_inverse(d_world);
                instance = NO_INSTANCE;
            }
            if (sp == 0u) {
                break;
            }
            sp--;
            let entry = stack[sp];
            if ((entry & INSTANCE_ENTRY) == 0u) {
                next = entry;
                break;
            }
            let inst = entry & ~INSTANCE_ENTRY;
            let m = prim_affine(inst);
            let io = affine_point(m, o_world);
            let id = affine_vector(m, d_world);
            let i_inv = safe_inverse(id);
            let tree = prim_info[inst].attributes;
            let r = bvh_nodes[tree];
            if (ray_box(io, i_inv, r.bmin, r.bmax, hit.t) != F32_MAX) {
                o = io;
                d = id;
                inv_d = i_inv;
                instance = inst;
                instance_sp = sp;
                next = tree;
                break;
            }
        }
        if (next == NO_HIT) {
            break;
        }
        node = next;
#else
        if (sp == 0u) {
            break;
        }
        sp--;
        node = stack[sp];
#endif
        n = bvh_nodes[node];
    }
    return hit;
#endif
#endif
}

#ifdef WIDE_BVH
// The 8-wide compressed BVH (Ylitie, Karras, Laine 2017, "Efficient
// Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs") as obvhs
// lays it out: five vec4u per node. x: the node's origin p and the child
// boxes' scale exponents e (w: e bytes 0-2, imask byte 3); y: first child
// node, first primitive, child meta of children 0-3 and 4-7; z, w, then
// x/y/z child planes quantized to 8 bits (min 0-3, min 4-7, max 0-3, max 4-7).
// The stack holds groups of children still to visit: (first node, hit bits),
// and in two-level trees the rest of a leaf whose instance was entered and
// the way back from it.
const WIDE_NODE_VEC4S: u32 = 5u;
const WIDE_STACK_SIZE: u32 = 32u;
// A stack entry that leaves an instance's tree for the top level.
const BACK_TO_TOP_LEVEL: u32 = 0xffffffffu;

// Per byte, the ray octant inverted: XOR-ing it into an internal child's slot
// visits the children in the order the builder sorted them for that octant.
fn octant_inv4(d: vec3f) -> u32 {
    return select(0x04040404u, 0u, d.x < 0.0) | select(0x02020202u, 0u, d.y < 0.0) | select(0x01010101u, 0u, d.z < 0.0);
}

// The children of a node the ray enters before t_max, as the walk's two
// groups: internal children (first child node; bits 24 + their visiting
// slot, and the node's imask below) and leaves' primitives (first
// primitive; bits 0-23).
struct WideNodeHits {
    nodes: vec2u,
    prims: vec2u,
}

fn intersect_wide_node(node: u32, o: vec3f, inv_d: vec3f, t_max: f32, oct_inv4: u32) -> WideNodeHits {
    let base = node * WIDE_NODE_VEC4S;
    let head = bvh_nodes[base];
    let links = bvh_nodes[base + 1u];
    let planes_x = bvh_nodes[base + 2u];
    let planes_y = bvh_nodes[base + 3u];
    let planes_z = bvh_nodes[base + 4u];
    // Child plane q lies at p + q 2^(e - 127): the ray is moved into that grid.
    let scale = bitcast<vec3f>(vec3u(extractBits(head.w, 0u, 8u), extractBits(head.w, 8u, 8u), extractBits(head.w, 16u, 8u)) << vec3u(23u));
    let ray = GridRay(scale * inv_d, (bitcast<vec3f>(head.xyz) - o) * inv_d, inv_d < vec3f(0.0), t_max, oct_inv4);
    let low = four_children(ray, links.z, vec3u(planes_x.x, planes_y.x, planes_z.x), vec3u(planes_x.z, planes_y.z, planes_z.z));
    let high = four_children(ray, links.w, vec3u(planes_x.y, planes_y.y, planes_z.y), vec3u(planes_x.w, planes_y.w, planes_z.w));
    let hits = low | high;
    return WideNodeHits(
        vec2u(links.x, (hits & 0xff000000u) | extractBits(head.w, 24u, 8u)),
        vec2u(links.y, hits & 0x00ffffffu),
    );
}

// The ray in a node's quantisation grid: t = q inv_d + o per axis.
struct GridRay {
    inv_d: vec3f,
    o: vec3f,
    negative: vec3<bool>,
    t_max: f32,
    // octant_inv4 of the ray's direction.
    octant_order: u32,
}

// The hit bits of four children: their meta bytes, and per axis their four
// min and four max planes packed in a u32 (a byte each).
fn four_children(ray: GridRay, meta4: u32, lo: vec3u, hi: vec3u) -> u32 {
    // Internal children have meta 001xxxxx (slot + 24): both bits 3 and 4.
    let inner4 = (meta4 & (meta4 << 1u)) & 0x10101010u;
    let bit_index4 = (meta4 ^ (ray.octant_order & ((inner4 >> 4u) * 0xffu))) & 0x1f1f1f1fu;
    let child_bits4 = (meta4 >> 5u) & 0x07070707u;
    let near4 = select(lo, hi, ray.negative);
    let far4 = select(hi, lo, ray.negative);
    let tn_x = vec4f(unpack4xU8(near4.x)) * ray.inv_d.x + ray.o.x;
    let tn_y = vec4f(unpack4xU8(near4.y)) * ray.inv_d.y + ray.o.y;
    let tn_z = vec4f(unpack4xU8(near4.z)) * ray.inv_d.z + ray.o.z;
    let tf_x = vec4f(unpack4xU8(far4.x)) * ray.inv_d.x + ray.o.x;
    let tf_y = vec4f(unpack4xU8(far4.y)) * ray.inv_d.y + ray.o.y;
    let tf_z = vec4f(unpack4xU8(far4.z)) * ray.inv_d.z + ray.o.z;
    let t_enter = max(max(tn_x, tn_y), max(tn_z, vec4f(0.0)));
    let t_exit = min(min(tf_x, tf_y), min(tf_z, vec4f(ray.t_max))) * 1.0000004;
    let bits = select(vec4u(0u), unpack4xU8(child_bits4) << unpack4xU8(bit_index4), t_enter <= t_exit);
    return bits.x | bits.y | bits.z | bits.w;
}

fn traverse_wide(o_world: vec3f, d_world: vec3f, t_max: f32, any_hit: bool) -> Hit {
    var hit = Hit(t_max, NO_HIT, vec2f(0.0), NO_INSTANCE);
    // The ray in the frame of the tree being walked (as in `traverse`).
    var o = o_world;
    var d = d_world;
    var inv_d = safe_inverse(d);
    var oct_inv4 = octant_inv4(d);
    var instance = NO_INSTANCE;
    var stack: array<vec2u, WIDE_STACK_SIZE>;
    var sp = 0u;
    // The root as the only internal child of a virtual parent.
    var nodes = vec2u(0u, 0x80000000u);
    var prims = vec2u(0u);
    loop {
        while (prims.y != 0u) {
            let local = firstLeadingBit(prims.y);
            prims.y &= ~(1u << local);
            let prim = prims.x + local;
            let flags = prim_flags(prim);
#ifdef INSTANCES
            if ((flags & PRIM_KIND_MASK) == PRIM_INSTANCE) {
                // Enter the instance's tree now; the rest of this leaf and
                // of the node group wait on the stack below the way back.
                if (sp + 3u <= WIDE_STACK_SIZE) {
                    if ((nodes.y & 0xff000000u) != 0u) {
                        stack[sp] = nodes;
                        sp++;
                    }
                    if (prims.y != 0u) {
                        stack[sp] = prims;
                        sp++;
                    }
                    stack[sp] = vec2u(BACK_TO_TOP_LEVEL, 0u);
                    sp++;
                    let m = prim_affine(prim);
                    o = affine_point(m, o_world);
                    d = affine_vector(m, d_world);
                    inv_d = safe_inverse(d);
                    oct_inv4 = octant_inv4(d);
                    instance = prim;
                    nodes = vec2u(prim_info[prim].attributes, 0x80000000u);
                    prims.y = 0u;
                }
                break;
            }
#endif
            if (closer_hit(prim, flags, instance, o, d, &hit) && any_hit) {
                return hit;
            }
        }
        if ((nodes.y & 0xff000000u) != 0u) {
            // The next child in visiting order; the rest of its group waits.
            let bit = firstLeadingBit(nodes.y);
            let group = nodes;
            nodes.y &= ~(1u << bit);
            if ((nodes.y & 0xff000000u) != 0u && sp < WIDE_STACK_SIZE) {
                stack[sp] = nodes;
                sp++;
            }
            // Children are stored in slot order: count the internal ones before it.
            let slot = (bit - 24u) ^ (oct_inv4 & 0xffu);
            let child = group.x + countOneBits(group.y & ~(0xffffffffu << slot));
            let entered = intersect_wide_node(child, o, inv_d, hit.t, oct_inv4);
            nodes = entered.nodes;
            prims = entered.prims;
        }
        if (prims.y == 0u && (nodes.y & 0xff000000u) == 0u) {
            if (sp == 0u) {
                break;
            }
            sp--;
            let group = stack[sp];
#ifdef INSTANCES
            if (group.x == BACK_TO_TOP_LEVEL) {
                o = o_world;
                d = d_world;
                inv_d = safe_inverse(d);
                oct_inv4 = octant_inv4(d);
                instance = NO_INSTANCE;
                continue;
            }
            // A popped group without node bits is the rest of a leaf.
            if ((group.y & 0xff000000u) == 0u) {
                prims = group;
                continue;
            }
#endif
            nodes = group;
        }
    }
    return hit;
}
#endif

// The nearest hit; `from_camera`: the ray leaves the camera (depth 0).
fn trace_closest(o: vec3f, d: vec3f, t_max: f32, from_camera: bool) -> Hit {
    tracing_camera_ray = from_camera;
    return traverse(o, d, t_max, false);
}

fn trace_occluded(o: vec3f, d: vec3f, t_max: f32) -> bool {
    tracing_camera_ray = false;
    return traverse(o, d, t_max, true).prim != NO_HIT;
}
