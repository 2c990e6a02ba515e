#define_import_path caustic::scene

#import caustic::material::Material

// Scene buffers laid out by src/gpu/layout.rs. Primitives are stored in BVH leaf
// order, so a leaf's range indexes them directly.
const PRIM_TRIANGLE: u32 = 0u;
const PRIM_SPHERE: u32 = 1u;
const NO_VERTEX_NORMALS: u32 = 0xffffffffu;

struct BvhNode {
    bmin: vec3f,
    // 0 for an inner node; otherwise the number of primitives of the leaf.
    prim_count: u32,
    bmax: vec3f,
    // Inner node: index of the first of two adjacent children. Leaf: first primitive.
    first: u32,
}

struct PrimInfo {
    kind: u32,
    material: u32,
    // Index of the first of three vertex normals, or NO_VERTEX_NORMALS.
    normals: u32,
    // Probability of picking this primitive as a light (0 if it emits nothing).
    light_pmf: f32,
}

struct LightEntry {
    // Inclusive cumulative distribution over lights, by emitted power.
    cdf: f32,
    prim: u32,
}

@group(0) @binding(0) var<storage, read> bvh_nodes: array<BvhNode>;
// Three vec4 per primitive: triangle vertices, or a sphere's world-to-object rows.
@group(0) @binding(1) var<storage, read> prim_geometry: array<vec4f>;
@group(0) @binding(2) var<storage, read> prim_info: array<PrimInfo>;
@group(0) @binding(3) var<storage, read> vertex_normals: array<vec4f>;
@group(0) @binding(4) var<storage, read> materials: array<Material>;
@group(0) @binding(5) var<storage, read> lights: array<LightEntry>;
// The environment map's texels (rgb) and sampling CDFs (see environment.wgsl).
@group(0) @binding(6) var<storage, read> env_texels: array<vec4f>;
@group(0) @binding(7) var<storage, read> env_cdf: array<f32>;
