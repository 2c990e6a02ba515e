#define_import_path caustic::camera

#import caustic::sampling::concentric_disk

// Pinhole or thin-lens camera. `right` and `up` are pre-scaled by the image
// plane's half extents at distance 1, so film coordinates map linearly.
struct Camera {
    origin: vec3f,
    lens_radius: f32,
    right: vec3f,
    focus_distance: f32,
    up: vec3f,
    _pad_a: f32,
    forward: vec3f,
    _pad_b: f32,
}

struct Ray {
    o: vec3f,
    d: vec3f,
}

// `film` in [0,1]^2 from the top-left corner; `lens_u` picks the lens point.
fn camera_ray(cam: Camera, film: vec2f, lens_u: vec2f) -> Ray {
    let ndc = vec2f(2.0 * film.x - 1.0, 1.0 - 2.0 * film.y);
    let d = normalize(cam.forward + ndc.x * cam.right + ndc.y * cam.up);
    if (cam.lens_radius <= 0.0) {
        return Ray(cam.origin, d);
    }
    // Thin lens: every ray through the pixel converges on the plane of focus.
    let focus = cam.origin + d * (cam.focus_distance / dot(d, cam.forward));
    let lens = cam.lens_radius * concentric_disk(lens_u);
    let o = cam.origin + lens.x * normalize(cam.right) + lens.y * normalize(cam.up);
    return Ray(o, normalize(focus - o));
}
