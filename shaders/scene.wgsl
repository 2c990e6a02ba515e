#define_import_path caustic::scene

#import caustic::material::{MaterialRecord, MaterialLayers}
#import caustic::geometry::affine::Affine

// Scene buffers laid out by src/layout/. Primitives are stored in BVH leaf
// order, so a leaf's range indexes them directly.
const PRIM_TRIANGLE: u32 = 0u;
const PRIM_SPHERE: u32 = 1u;
// A placement of a shared mesh (PRIM_INSTANCE in src/layout/geometry.rs): its
// geometry is the world-to-object map, `attributes` the root node of the
// mesh's own BVH, `material` the placement's material.
const PRIM_INSTANCE: u32 = 2u;
// PrimInfo.kind: the kind in the low byte, then which vertex attributes the
// primitive stores (one vec4 each, in this order, per vertex).
const PRIM_KIND_MASK: u32 = 0xffu;
const ATTR_NORMAL: u32 = 0x100u;
const ATTR_UV: u32 = 0x200u;
const ATTR_COLOR: u32 = 0x400u;
const ATTR_TANGENT: u32 = 0x2000u;
// Surface flags (SURFACE_* in src/layout/geometry.rs): the traversal evaluates
// the material's coverage at a hit, or ignores back-face hits.
const SURFACE_ALPHA_TESTED: u32 = 0x800u;
const SURFACE_SINGLE_SIDED: u32 = 0x1000u;
const NO_ATTRIBUTES: u32 = 0xffffffffu;
// Hit.instance of a primitive that is not in a shared mesh.
const NO_INSTANCE: u32 = 0xffffffffu;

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
    // First vec4 of the vertex attributes, or NO_ATTRIBUTES.
    attributes: u32,
    // Probability of picking this primitive as a light (0 if it emits nothing).
    light_pmf: f32,
}

struct LightEntry {
    // Inclusive cumulative distribution over lights, by emitted power.
    cdf: f32,
    // An emissive primitive, or PUNCTUAL_LIGHT | index into punctual_lights.
    prim: u32,
}

const PUNCTUAL_LIGHT: u32 = 0x80000000u;
const PUNCTUAL_POINT: u32 = 0u;
const PUNCTUAL_SPOT: u32 = 1u;
const PUNCTUAL_DIRECTIONAL: u32 = 2u;

// A light of zero size (GpuPunctualLight in src/layout/lights.rs).
struct PunctualLight {
    position: vec3f,
    kind: u32,
    // Unit direction the light shines along.
    direction: vec3f,
    // Distance where the falloff window reaches zero; 0 for none.
    range: f32,
    // Radiant intensity (point, spot) or irradiance (directional).
    intensity: vec3f,
    // Probability of picking it from `lights`.
    pmf: f32,
    // Spot falloff saturate(cos * cone_scale + cone_offset)^2.
    cone_scale: f32,
    cone_offset: f32,
}

#ifdef WIDE_BVH
// Five vec4u per 8-wide node (shaders/bvh.wgsl).
@group(0) @binding(0) var<storage, read> bvh_nodes: array<vec4u>;
#else
@group(0) @binding(0) var<storage, read> bvh_nodes: array<BvhNode>;
#endif
// Three vec4 per primitive: triangle vertices, or a sphere's world-to-object rows.
@group(0) @binding(1) var<storage, read> prim_geometry: array<vec4f>;
@group(0) @binding(2) var<storage, read> prim_info: array<PrimInfo>;
@group(0) @binding(3) var<storage, read> vertex_attributes: array<vec4f>;
@group(0) @binding(4) var<storage, read> materials: array<MaterialRecord>;
@group(0) @binding(5) var<storage, read> lights: array<LightEntry>;
// The environment map's texels (rgb) and sampling CDFs (see environment.wgsl).
@group(0) @binding(6) var<storage, read> env_texels: array<vec4f>;
@group(0) @binding(7) var<storage, read> env_cdf: array<f32>;
// All textures' RGBA8 texels (one u32 each) and the material slots using them.
@group(0) @binding(8) var<storage, read> texels: array<u32>;
@group(0) @binding(9) var<storage, read> texture_slots: array<TextureSlot>;
@group(0) @binding(10) var<storage, read> punctual_lights: array<PunctualLight>;
@group(0) @binding(11) var<storage, read> material_layers: array<MaterialLayers>;

// One material slot's texture (GpuTextureSlot in src/layout/textures.rs).
struct TextureSlot {
    offset: u32,
    width: u32,
    height: u32,
    // wrap_s | wrap_t << 2 | tex_coord << 4 | srgb << 5; wrap 0 repeat, 1 clamp, 2 mirror.
    flags: u32,
    // Rows of the UV transform; row_u.w is a normal map's scale.
    row_u: vec4f,
    row_v: vec4f,
}

// The world-to-object map of a sphere or an instance.
fn prim_affine(prim: u32) -> Affine {
    return Affine(prim_geometry[3u * prim], prim_geometry[3u * prim + 1u], prim_geometry[3u * prim + 2u]);
}
