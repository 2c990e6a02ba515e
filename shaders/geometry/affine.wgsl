#define_import_path caustic::geometry::affine

// A world-to-object affine map as three rows (r.xyz = linear part, r.w =
// translation): how spheres and instances of shared meshes are placed
// (`affine_rows` in src/layout/geometry.rs writes them).
struct Affine {
    row_x: vec4f,
    row_y: vec4f,
    row_z: vec4f,
}

fn affine_point(m: Affine, p: vec3f) -> vec3f {
    return vec3f(dot(m.row_x.xyz, p) + m.row_x.w, dot(m.row_y.xyz, p) + m.row_y.w, dot(m.row_z.xyz, p) + m.row_z.w);
}

fn affine_vector(m: Affine, v: vec3f) -> vec3f {
    return vec3f(dot(m.row_x.xyz, v), dot(m.row_y.xyz, v), dot(m.row_z.xyz, v));
}

// The inverse map of a vector: object -> world, by the adjugate.
fn affine_inverse_vector(m: Affine, v_obj: vec3f) -> vec3f {
    let a = m.row_x.xyz;
    let b = m.row_y.xyz;
    let c = m.row_z.xyz;
    let bc = cross(b, c);
    return (bc * v_obj.x + cross(c, a) * v_obj.y + cross(a, b) * v_obj.z) / dot(a, bc);
}

// The inverse map of a point: object -> world.
fn affine_inverse_point(m: Affine, p_obj: vec3f) -> vec3f {
    return affine_inverse_vector(m, p_obj - vec3f(m.row_x.w, m.row_y.w, m.row_z.w));
}

// An object-space normal in world space (unnormalised): the inverse
// transpose of object -> world is the transpose of world -> object. It keeps
// the front side under mirroring maps too (the glTF winding rule).
fn affine_normal(m: Affine, n_obj: vec3f) -> vec3f {
    return m.row_x.xyz * n_obj.x + m.row_y.xyz * n_obj.y + m.row_z.xyz * n_obj.z;
}
