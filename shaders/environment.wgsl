#define_import_path caustic::environment

// Radiance arriving from directions that leave the scene. A constant colour for
// now (black = no environment); the HDRI map slots in here.
struct Environment {
    color: vec3f,
    _pad: f32,
}

fn environment_radiance(env: Environment, dir: vec3f) -> vec3f {
    return env.color;
}
